"""``hyperstable validate``: fmpy's validation plus the project's own checks.

The project's checks, for FMUs that hyperstable exported (they carry
``resources/hyperstable_fmu.json``): the variables of ``modelDescription.xml``
match the interface table rebuilt from the export settings (names and order,
types, causality, variability, start values, units), ``DefaultExperiment``
``stepSize`` equals ``Ts``, every output declares ``dependencies=""``, the
binary for this platform is present, and every unit used is defined.

FMI 3.0 FMUs that hyperstable exported (the native backend's ``--fmi 3``; they carry
``resources/hyperstable_fmi3.txt``) get the checks that apply to them
(:func:`fmi3_problems`): the linux binary under ``binaries/x86_64-linux``, every
array's ``Dimension`` equal to its number of start values, ``fixedInternalStepSize``
equal to the ``DefaultExperiment`` step size and to ``Ts``, and for the clocked
variant a constant input clock of interval ``Ts`` that every input and output is
clocked by and every output depends on (with the inputs of its tick); the unclocked
FMU's outputs declare ``dependencies=""``.  Of any other FMI 3.0 FMU only fmpy's checks,
the linux binary's presence and the units are checked.

On Linux it also runs the FMU as a non-Python host would: a small C program
(``controller_fmu/fmu/hyperstable_probe.c``; FMI 3.0: ``hyperstable_probe3.c``) in a clean subprocess (``env -i``,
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
from xml.etree import ElementTree

from controller_fmu.commands import add_command
from controller_fmu.fmu.build import probe3_program, probe_program
from controller_fmu.interface import table_for
from controller_fmu.native.fmi3 import FMI3_FILE

__all__ = ["validate_fmu", "fmi3_problems", "add_parser"]


def _same(a, b) -> bool:
    if isinstance(a, bool) or isinstance(b, bool):
        return bool(a) == bool(b)
    try:
        return math.isclose(float(a), float(b), rel_tol=1e-15, abs_tol=0.0) or float(a) == float(b)
    except (TypeError, ValueError):
        return str(a) == str(b)


def _unit_problems(md) -> list[str]:
    defined = {u.name for u in md.unitDefinitions}
    return [f"{v.name}: unit {v.unit!r} is not in UnitDefinitions" for v in md.modelVariables
            if v.unit and v.unit not in defined]


def _probe_command(md, tmp: Path, step) -> list[str] | None:
    """The probe and its arguments for the FMU extracted into ``tmp`` (FMI 2.0 or 3.0), or None."""
    cs = md.coSimulation
    if str(md.fmiVersion).startswith("3"):
        probe, lib = probe3_program(), tmp / "binaries" / "x86_64-linux" / f"{cs.modelIdentifier}.so"
        clocks = [v for v in md.modelVariables if v.type == "Clock" and v.causality == "input"]
        clock = clocks[0].valueReference if cs.hasEventMode and len(clocks) == 1 else 0
        args = [str(tmp / "resources") + "/", md.instantiationToken, str(step), str(clock)]
    else:
        probe, lib = probe_program(), tmp / "binaries" / "linux64" / f"{cs.modelIdentifier}.so"
        args = [(tmp / "resources").as_uri(), md.guid, str(step)]
    if probe is None or not lib.is_file():
        return None
    return [str(probe), str(lib)] + args


def clean_host_problems(path, md) -> list[str]:
    """Instantiate and step the FMU in a clean subprocess, as a plain C host does (FMI 3.0: the
    clocked FMU through one tick of its clock in Event Mode first)."""
    cs = md.coSimulation
    if not sys.platform.startswith("linux") or cs is None:
        return []
    step = md.defaultExperiment.stepSize if md.defaultExperiment and md.defaultExperiment.stepSize else "1.0"
    with tempfile.TemporaryDirectory(prefix="hyperstable_validate_") as tmp:
        with zipfile.ZipFile(path) as z:
            z.extractall(tmp)
        cmd = _probe_command(md, Path(tmp), step)
        if cmd is None:
            return []
        try:
            proc = subprocess.run(["env", "-i", "PATH=/usr/bin:/bin"] + cmd, capture_output=True, text=True,
                                  timeout=120, cwd=tmp)
        except subprocess.TimeoutExpired:
            return ["in a clean process (a plain C host, empty environment) the FMU did not finish "
                    "instantiate, initialise and one doStep within 120 s"]
    if proc.returncode == 0:
        return []
    lines = [l for l in proc.stdout.splitlines() if l.strip()]
    what = "; ".join(lines[-4:]) or f"exit status {proc.returncode}"
    return [f"in a clean process (a plain C host, empty environment) the FMU fails: {what}"]


def _fmi3_variable_problems(root, ts, clock) -> list[str]:
    """Arrays, the clock and the clocked variables of an FMI 3.0 ``modelDescription.xml`` (``root``)."""
    problems = []
    for el in root.find("ModelVariables"):
        name, dims = el.get("name"), el.findall("Dimension")
        if dims:
            starts = (el.get("start") or "").split()
            if len(dims) != 1 or dims[0].get("start") is None or int(dims[0].get("start")) != len(starts):
                problems.append(f"{name}: Dimension start must equal its {len(starts)} start values")
        if clock is not None and el.get("causality") in ("input", "output") and el.tag != "Clock" \
                and el.get("clocks") != clock.get("valueReference"):
            problems.append(f"{name}: an {el.get('causality')} of the clocked FMU must be clocked by "
                            f"{clock.get('name')} (clocks=\"{clock.get('valueReference')}\")")
    if clock is not None and (clock.get("causality"), clock.get("intervalVariability")) != ("input", "constant"):
        problems.append(f"{clock.get('name')}: must be an input clock of constant interval")
    if clock is not None and (ts is None or not _same(clock.get("intervalDecimal"), ts)):
        problems.append(f"{clock.get('name')}: intervalDecimal must equal Ts = {ts!r}")
    return problems


def fmi3_problems(path, md, names) -> list[str]:
    """The project's checks of an FMI 3.0 FMU (see the module docstring); of an FMU hyperstable
    did not export (no ``resources/hyperstable_fmi3.txt``), only the binary's presence."""
    cs = md.coSimulation
    problems = []
    if f"binaries/x86_64-linux/{cs.modelIdentifier}.so" not in names:
        problems.append(f"binaries/x86_64-linux/{cs.modelIdentifier}.so is missing")
    if f"resources/{FMI3_FILE}" not in names:
        return problems
    with zipfile.ZipFile(path) as z:
        root = ElementTree.fromstring(z.read("modelDescription.xml"))
    ts_el = [el for el in root.find("ModelVariables") if el.get("name") == "Ts"]
    ts = ts_el[0].get("start") if ts_el else None
    clocks = root.find("ModelVariables").findall("Clock")
    clock = clocks[0] if cs.hasEventMode and len(clocks) == 1 else None
    if cs.hasEventMode and clock is None:
        problems.append("hasEventMode is true but the FMU has not exactly one Clock")
    problems += _fmi3_variable_problems(root, ts, clock)
    step = md.defaultExperiment.stepSize if md.defaultExperiment else None
    if cs.fixedInternalStepSize is not None and not (_same(cs.fixedInternalStepSize, step) and _same(step, ts)):
        problems.append(f"fixedInternalStepSize {cs.fixedInternalStepSize!r} must equal the DefaultExperiment "
                        f"stepSize {step!r} and Ts = {ts!r}")
    inputs = {v.name for v in md.modelVariables if v.causality == "input" and v.type != "Clock"}
    want = set() if clock is None else inputs | {clock.get("name")}
    for u in md.outputs:
        got = {d.name for d in u.dependencies or []}
        if u.dependencies is None or got != want:
            what = " ".join(sorted(want)) if want else '"" (outputs change only in doStep)'
            problems.append(f"output {u.variable.name}: dependencies must be {what}")
    return problems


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
        if md.fmiVersion.startswith("3"):
            return problems + fmi3_problems(path, md, names) + _unit_problems(md) + clean_host_problems(path, md)
        if f"binaries/linux64/{cs.modelIdentifier}.so" not in names:
            problems.append(f"binaries/linux64/{cs.modelIdentifier}.so is missing")
        settings = json.loads(z.read("resources/hyperstable_fmu.json")) \
            if "resources/hyperstable_fmu.json" in names else None
    problems += clean_host_problems(path, md)
    problems += _unit_problems(md)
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
