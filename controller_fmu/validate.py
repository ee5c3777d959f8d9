"""``hyperstable validate``: fmpy's validation plus the project's own checks.

The project's checks, for FMUs that hyperstable exported (they carry
``resources/hyperstable_fmu.json``): the variables of ``modelDescription.xml``
match the interface table rebuilt from the export settings (names and order,
types, causality, variability, start values, units), ``DefaultExperiment``
``stepSize`` equals ``Ts``, every output declares ``dependencies=""``, the
binary for this platform is present, and every unit used is defined.

On Linux it also runs the FMU as a non-Python host would: a small C program
(``controller_fmu/fmu/hyperstable_probe.c``) in a clean subprocess (``env -i``,
nothing but ``PATH``) loads the binary, instantiates, initialises and makes one
``doStep`` of the default step size; what it needs that is missing there (a
libpython, a Python home, a package) comes back as a problem line with the
FMU's own message.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

from fmpy import read_model_description
from fmpy.validation import validate_fmu as fmpy_validate

from controller_fmu.commands import add_command
from controller_fmu.fmu.build import probe_program
from controller_fmu.interface import table_for

__all__ = ["validate_fmu", "add_parser"]


def _same(a, b) -> bool:
    if isinstance(a, bool) or isinstance(b, bool):
        return bool(a) == bool(b)
    try:
        return math.isclose(float(a), float(b), rel_tol=1e-15, abs_tol=0.0) or float(a) == float(b)
    except (TypeError, ValueError):
        return str(a) == str(b)


def clean_host_problems(path, md) -> list[str]:
    """Instantiate and step the FMU in a clean subprocess, as a plain C host does."""
    cs = md.coSimulation
    probe = probe_program() if sys.platform.startswith("linux") else None
    if probe is None or cs is None:
        return []
    step = md.defaultExperiment.stepSize if md.defaultExperiment and md.defaultExperiment.stepSize else "1.0"
    with tempfile.TemporaryDirectory(prefix="hyperstable_validate_") as tmp:
        with zipfile.ZipFile(path) as z:
            z.extractall(tmp)
        lib = Path(tmp) / "binaries" / "linux64" / f"{cs.modelIdentifier}.so"
        if not lib.is_file():
            return []
        try:
            proc = subprocess.run(["env", "-i", "PATH=/usr/bin:/bin", str(probe), str(lib),
                                   (Path(tmp) / "resources").as_uri(), md.guid, str(step)],
                                  capture_output=True, text=True, timeout=120, cwd=tmp)
        except subprocess.TimeoutExpired:
            return ["in a clean process (a plain C host, empty environment) the FMU did not finish "
                    "instantiate, initialise and one doStep within 120 s"]
    if proc.returncode == 0:
        return []
    lines = [l for l in proc.stdout.splitlines() if l.strip()]
    what = "; ".join(lines[-4:]) or f"exit status {proc.returncode}"
    return [f"in a clean process (a plain C host, empty environment) the FMU fails: {what}"]


def validate_fmu(path) -> list[str]:
    """Problems found in the FMU at ``path`` (an empty list when there are none)."""
    path = Path(path)
    if not path.is_file():
        return [f"{path}: no such file"]
    problems = [f"fmpy: {p}" for p in fmpy_validate(str(path))]
    try:
        md = read_model_description(str(path), validate=False)
    except Exception as exc:  # noqa: BLE001 - report any parse failure as a problem
        return problems + [f"modelDescription.xml cannot be read: {exc}"]
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
        cs = md.coSimulation
        if cs is None:
            return problems + ["not a co-simulation FMU"]
        linux = "x86_64-linux" if str(md.fmiVersion).startswith("3") else "linux64"   # FMI 3.0 names platforms so
        if f"binaries/{linux}/{cs.modelIdentifier}.so" not in names:
            problems.append(f"binaries/{linux}/{cs.modelIdentifier}.so is missing")
        settings = json.loads(z.read("resources/hyperstable_fmu.json")) \
            if "resources/hyperstable_fmu.json" in names else None
    problems += clean_host_problems(path, md)
    defined = {u.name for u in md.unitDefinitions}
    for v in md.modelVariables:
        if v.unit and v.unit not in defined:
            problems.append(f"{v.name}: unit {v.unit!r} is not in UnitDefinitions")
    for u in md.outputs:
        if u.dependencies is None or len(u.dependencies) != 0:
            problems.append(f"output {u.variable.name}: dependencies must be \"\" (outputs change only in doStep)")
    if settings is None:
        return problems
    table = table_for(settings)
    mvs = list(md.modelVariables)
    if [v.name for v in mvs] != [t.name for t in table]:
        extra = sorted({v.name for v in mvs} ^ {t.name for t in table})
        problems.append(f"variables differ from the interface table (order or names): {extra[:10]}")
    by_name = {v.name: v for v in mvs}
    for t in table:
        v = by_name.get(t.name)
        if v is None:
            continue
        for attr, want in (("type", t.type), ("causality", t.causality), ("variability", t.variability),
                           ("unit", t.unit or None)):
            got = getattr(v, attr)
            if (got or None) != (want or None):
                problems.append(f"{t.name}: {attr} is {got!r}, the interface table says {want!r}")
        start = v.start
        if start is None:
            problems.append(f"{t.name}: no start value")
        else:
            value = {"true": True, "false": False}.get(start, start) if t.type == "Boolean" else start
            if not _same(value, t.start):
                problems.append(f"{t.name}: start is {start!r}, the interface table says {t.start!r}")
    de = md.defaultExperiment
    if de is None or de.stepSize is None or not _same(de.stepSize, settings["Ts"]):
        problems.append(f"DefaultExperiment stepSize must equal Ts = {settings['Ts']!r}")
    return problems


def add_parser(sub) -> None:
    p = add_command(sub, "validate", execute, "validate FMUs (fmpy's checks plus the project's own)")
    p.add_argument("fmus", nargs="+", metavar="FMU")


def execute(args) -> int:
    """Check each FMU with fmpy's validation and, for FMUs hyperstable exported, the project's own
    checks (the variables against the interface table, the default experiment, the outputs'
    dependencies, this platform's binary, the units; on Linux one run in a clean process);
    print its problems or "no problems found"; exit 1 when any FMU has a problem."""
    bad = 0
    for f in args.fmus:
        try:
            problems = validate_fmu(f)
        except zipfile.BadZipFile:
            problems = ["not an FMU (an FMU is a zip archive)"]
        if problems:
            bad += 1
            print(f"{f}: {len(problems)} problem(s)")
            for pr in problems:
                print(f"  - {pr}")
        else:
            print(f"{f}: no problems found")
    return 1 if bad else 0
