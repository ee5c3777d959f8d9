"""A plant the user brings as an FMU: checking it against a scenario, and ``hyperstable inspect``.

A scenario's ``[plant]`` table may name an FMU file instead of a plant of the
registry::

    [plant]
    fmu = "models/MyTank.fmu"        # relative to the scenario file
    inputs = ["pump1", "pump2"]      # the plant's inputs driven by u[1], u[2]
    outputs = ["h1", "h2"]           # the plant's outputs fed back as y[1], y[2]
    start = { A1 = 28.0 }            # optional start values of parameters (or inputs)
    step = 0.1                       # optional plant communication step; Ts / step whole
    isolation = "process"            # optional: "process" (default) or "none" (in the master's process)
    timeout = 60                     # optional: seconds one FMI call may take (isolation "process")

:func:`check_plant_fmu` reads the FMU's ``modelDescription.xml`` (fmpy's
``read_model_description``) and refuses, with one line naming
the scenario file, the key and the value and listing the FMU's actual inputs and
outputs, anything the master could not co-simulate: a missing file, an FMI 1.0
FMU, a model-exchange-only FMU, an FMU without a binary for this platform, a
variable it does not have or of the wrong causality or type, a start value for
a variable that cannot be set, or a ``step`` that does not divide ``Ts``.
It also refuses an archive with an entry outside its folder (an absolute path
or ``..``) and value references shared by two variables that both take a start
value (FMI 2.0 lets aliases share one, but only one of them may have a start
value), and then (:func:`~scenarios.cosim.plant_probe.probe_fmu`) loads the binary and
instantiates the FMU once in a child process (:mod:`scenarios.cosim.isolation`), so
that a library that does not load, lacks an FMI function, crashes or refuses
the GUID is one line at load time and cannot take the caller down.

The master runs such a plant in a child process of its own by default
(``isolation = "process"``; each FMI call within ``timeout`` seconds): a
crash, an exit or a hang there is one error line, not the end of the master.

FMI 2.0 and FMI 3.0 co-simulation FMUs are accepted.  In an FMI 3.0 FMU
``inputs`` and ``outputs`` may name Float64 scalars, elements of Float64
arrays (``"u[2]"``) or whole arrays (``"u"``: every element, one channel each,
row-major), and ``start`` takes a TOML array for an array variable (nested for
a matrix) or one value for an element (``"A[1,2]" = 0.5``); see
:mod:`scenarios.cosim.variables`.  Structural parameters (array sizes) cannot be set.

The master steps such a plant ``m = Ts / step`` times per controller sample,
with communication step ``Ts / m``; the controller samples ``y`` and holds ``u``
over the ``m`` steps (the zero-order hold of eq. 2).
"""
from __future__ import annotations

import math
import os
import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from xml.etree import ElementTree

from fmpy import platform, platform_tuple, read_model_description, sharedLibraryExtension

from controller_fmu.commands import add_command

from .files import atomic_write
from .isolation import DEFAULT_ISOLATION, DEFAULT_TIMEOUT, SUPPORTED
from .plant_probe import archive_problem, probe_fmu, shared_references
from .variables import display_name, element_names, kind, resolve, shape, start_values, value_problem

__all__ = ["PlantFMU", "PlantFMUError", "FMUInterface", "read_interface", "check_fmu", "check_plant_fmu",
           "substeps", "inspect_text", "scenario_skeleton", "add_inspect_parser", "STEP_TOLERANCE",
           "DEFAULT_ISOLATION", "DEFAULT_TIMEOUT", "ISOLATION"]

#: Relative tolerance of "``step`` divides ``Ts``": ``|m step - Ts| <= 1e-9 Ts``.
STEP_TOLERANCE = 1e-9
#: Names listed in an error message before "... (N in all)".
_LIST_LIMIT = 20
_SETTABLE = ("parameter", "input")
#: ``[plant] isolation``: in the master's process, or in a child process of its own (the master's names).
ISOLATION = ("none", "process")
#: the FMI versions the master co-simulates (major version)
_VERSIONS = ("2", "3")
#: the channel types: FMI 2.0 Real, FMI 3.0 Float64
_CHANNEL_TYPES = ("Real", "Float64")


class PlantFMUError(ValueError):
    """A plant FMU that a scenario cannot use; the message is one line."""


@dataclass(frozen=True)
class FMUInterface:
    """What ``modelDescription.xml`` says about a co-simulation FMU.

    Attributes
    ----------
    path : Path
    model_description : fmpy.model_description.ModelDescription
    inputs, outputs, parameters : tuple of fmpy ModelVariable
        In the order of the model description.
    """

    path: Path
    model_description: object = field(repr=False)
    inputs: tuple = ()
    outputs: tuple = ()
    parameters: tuple = ()

    @property
    def variables(self) -> dict:
        return {v.name: v for v in self.model_description.modelVariables}

    def ports(self) -> str:
        """``its inputs: a, b; its outputs: c, d`` for an error message."""
        return (f"its inputs: {_names(self.inputs)}; its outputs: {_names(self.outputs)}")


@dataclass(frozen=True)
class PlantFMU:
    """A checked plant FMU of a scenario.

    Attributes
    ----------
    path : Path
        Absolute path of the ``.fmu`` file.
    inputs, outputs : tuple of str
        The FMU's variables driven by ``u[1..n]`` and fed back as ``y[1..n]``.
    start : dict
        ``{variable: value}`` set in initialisation mode.
    step : float or None
        The plant communication step asked for (None: ``Ts``).
    substeps : int
        ``m``: plant steps of ``Ts / m`` per controller sample.
    model_identifier : str
    isolation : str
        ``process`` (a child process of its own) or ``none``.
    timeout : float
        Seconds one FMI call may take (with ``isolation = "process"``).
    """

    path: Path
    inputs: tuple
    outputs: tuple
    start: dict
    step: float | None
    substeps: int
    model_identifier: str
    isolation: str = DEFAULT_ISOLATION
    timeout: float = DEFAULT_TIMEOUT

    @property
    def n(self) -> int:
        return len(self.inputs)


def _names(variables, limit: int = _LIST_LIMIT) -> str:
    names = [v if isinstance(v, str) else display_name(v) for v in variables]
    if not names:
        return "(none)"
    shown = ", ".join(names[:limit])
    return shown if len(names) <= limit else f"{shown}, ... ({len(names)} in all)"


def _a(word: str) -> str:
    return f"{'an' if word[0] in 'aeiou' else 'a'} {word}"


def _one_line(text) -> str:
    return re.sub(r"\s+", " ", str(text)).strip()


def read_interface(path, where: str = "", key: str = "fmu", value=None) -> FMUInterface:
    """Read and check the model description of a plant FMU (nothing is run).

    Parameters
    ----------
    path : path
        The ``.fmu`` file.
    where, key, value : str
        Prefix of error messages: ``{where}: {key} = {value!r}: ...`` (by default
        the path itself).

    Returns
    -------
    FMUInterface

    Raises
    ------
    PlantFMUError
        The file is missing or not an FMU; the FMU is not FMI 2.0 or 3.0, not
        co-simulation, its model description does not validate, or it has no
        binary for this platform.
    """
    path = Path(path)
    value = str(path) if value is None else value
    head = f"{where}: {key} = {value!r}" if where else f"{key} = {value!r}"

    def fail(problem):
        return PlantFMUError(f"{head}: {problem}")
    if not path.is_file():
        raise fail(f"no such file ({path.resolve()})")
    try:
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
            root = ElementTree.fromstring(z.read("modelDescription.xml"))
    except zipfile.BadZipFile:
        raise fail("not an FMU (not a zip archive)") from None
    except KeyError:
        raise fail("not an FMU (no modelDescription.xml in the archive)") from None
    except ElementTree.ParseError as exc:
        raise fail(f"modelDescription.xml is not well-formed XML ({exc})") from None
    problem = archive_problem(names)
    if problem:
        raise fail(problem)
    version = root.get("fmiVersion", "?")
    if version.split(".")[0] not in _VERSIONS:
        raise fail(f"an FMI {version} FMU; hyperstable co-simulates FMI 2.0 and FMI 3.0 co-simulation FMUs only "
                   f"(export the plant as FMI 2.0 or 3.0 co-simulation)")
    cs = root.find("CoSimulation")
    if cs is None:
        kinds = "model exchange" if root.find("ModelExchange") is not None else "no interface"
        raise fail(f"a {kinds} FMU (no <CoSimulation> element); hyperstable co-simulates FMI 2.0 and 3.0 "
                   f"co-simulation FMUs only (export the plant for co-simulation)")
    try:
        md = read_model_description(str(path), validate=True)
    except Exception as exc:  # noqa: BLE001 - fmpy raises plain exceptions with multi-line messages
        raise fail(f"modelDescription.xml is not valid FMI {version}: {_one_line(exc)}") from None
    ident = md.coSimulation.modelIdentifier
    folder = platform_tuple if version.startswith("3") else platform     # x86_64-linux, linux64
    binary = f"binaries/{folder}/{ident}{sharedLibraryExtension}"
    if binary not in names:
        have = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2})
        hint = "; it has C sources: compile them with `fmpy compile`" if any(
            n.startswith("sources/") for n in names) else ""
        raise fail(f"no binary for this platform ({binary} missing; binaries for: "
                   f"{', '.join(have) or 'none'}){hint}")
    problem = shared_references(md.modelVariables)
    if problem:
        raise fail(problem)
    variables = md.modelVariables
    return FMUInterface(
        path=path, model_description=md,
        inputs=tuple(v for v in variables if v.causality == "input"),
        outputs=tuple(v for v in variables if v.causality == "output"),
        parameters=tuple(v for v in variables if v.causality in ("parameter", "structuralParameter")))


def _check_start(iface: FMUInterface, fname: str, name: str, value, fail) -> None:
    """Refuse a ``plant.start`` entry that the FMU cannot take (see :func:`check_plant_fmu`)."""
    got = resolve(iface.variables, name)
    params = f"its parameters: {_names(iface.parameters)}; {iface.ports()}"
    key = f"start.{name}"
    if got is None:
        raise fail(key, value, f"{fname} has no variable {name!r}; {params}")
    v, index = got
    if v.causality == "structuralParameter":
        raise fail(key, value, f"{name!r} of {fname} is a structural parameter (it sizes arrays); hyperstable "
                               f"runs the FMU with the sizes it declares")
    if v.causality not in _SETTABLE:
        raise fail(key, value, f"{name!r} of {fname} is {_a(v.causality)}; only parameters "
                               f"and inputs take start values; {params}")
    if v.variability == "constant":
        raise fail(key, value, f"{name!r} of {fname} is a constant; it cannot be set")
    problem = value_problem(v, value, element=index is not None)
    if problem:
        raise fail(key, value, f"{name!r} of {fname} is {problem}")


def check_fmu(path, where: str = "", key: str = "fmu", value=None, timeout: float = DEFAULT_TIMEOUT) -> FMUInterface:
    """:func:`read_interface`, then :func:`~scenarios.cosim.plant_probe.probe_fmu`: the binary loads, exports
    every FMI function and instantiates (in a child process).

    Raises
    ------
    PlantFMUError
        One line, prefixed as by :func:`read_interface`.
    """
    iface = read_interface(path, where, key, value)
    problem = probe_fmu(Path(path), iface.model_description, timeout)
    if problem:
        value = str(path) if value is None else value
        raise PlantFMUError(f"{where + ': ' if where else ''}{key} = {value!r}: {problem}")
    return iface


def substeps(Ts: float, step: float) -> int | None:
    """``m = Ts / step`` if it is a whole number within :data:`STEP_TOLERANCE`, else None."""
    m = round(Ts / step)
    if m < 1 or abs(m * step - Ts) > STEP_TOLERANCE * Ts:
        return None
    return int(m)


def _divisors_hint(Ts: float) -> str:
    return ", ".join(f"{Ts / m:g}" for m in (1, 2, 4, 5, 10))


def check_plant_fmu(where: str, fmu: str, base: Path, inputs, outputs, start: dict | None,
                    step: float | None, Ts: float, isolation: str | None = None,
                    timeout: float | None = None) -> PlantFMU:
    """Check a scenario's ``[plant]`` table that names an FMU.

    Parameters
    ----------
    where : str
        The scenario file (first word of every message).
    fmu : str
        ``plant.fmu`` as written; relative paths are relative to ``base``.
    base : Path
        The scenario file's folder.
    inputs, outputs : list of str
        ``plant.inputs`` and ``plant.outputs``: as many inputs as outputs.
    start : dict or None
        ``plant.start``: values of parameters (or inputs) set at initialisation.
    step : float or None
        ``plant.step``; ``Ts / step`` must be a whole number.
    Ts : float
        The controller's sample period.

    isolation, timeout : str, float, optional
        ``plant.isolation`` (:data:`ISOLATION`, default :data:`DEFAULT_ISOLATION`)
        and ``plant.timeout`` (seconds > 0, default :data:`DEFAULT_TIMEOUT`).

    Returns
    -------
    PlantFMU

    Raises
    ------
    PlantFMUError
        One line: ``{where}: plant.{key} = {value!r}: {problem}``, listing the
        FMU's inputs and outputs where a variable is concerned.
    """
    def fail(key, value, problem):
        return PlantFMUError(f"{where}: plant.{key} = {value!r}: {problem}")
    isolation = DEFAULT_ISOLATION if isolation is None else isolation
    if isolation not in ISOLATION:
        raise fail("isolation", isolation, f"allowed: {', '.join(map(repr, ISOLATION))} (a child process of its "
                                           f"own, or the master's process)")
    if isolation == "process" and not SUPPORTED:
        raise fail("isolation", isolation, f"a child process needs POSIX pipes and process groups, which "
                                           f"{os.name!r} lacks; allowed here: 'none'")
    timeout = DEFAULT_TIMEOUT if timeout is None else timeout
    if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not 0 < timeout < math.inf:
        raise fail("timeout", timeout, "allowed: a number of seconds > 0 (each FMI call's limit)")
    path = Path(fmu) if Path(fmu).is_absolute() else Path(base) / fmu
    iface = check_fmu(path, where, "plant.fmu", fmu, float(timeout))
    fname = path.name
    table = iface.variables
    channels = {}
    for key, names, causality in (("inputs", inputs, "input"), ("outputs", outputs, "output")):
        if not isinstance(names, list) or not names or not all(isinstance(x, str) for x in names):
            raise fail(key, names, f"must be a non-empty array of variable names of {fname}; {iface.ports()}")
        scalars = []
        for name in names:
            got = resolve(table, name)
            if got is None:
                raise fail(key, name, f"{fname} has no variable {name!r}; {iface.ports()}")
            v, index = got
            if v.causality != causality:
                raise fail(key, name, f"{name!r} of {fname} is {_a(v.causality)}, not {_a(causality)}; "
                                      f"{iface.ports()}")
            if v.type not in _CHANNEL_TYPES:
                raise fail(key, name, f"{name!r} of {fname} is of type {v.type}; channels must be Real (FMI 2.0) "
                                      f"or Float64 (FMI 3.0); {iface.ports()}")
            scalars += [name] if index is not None else element_names(v)   # a whole array: its elements
        dup = sorted({x for x in scalars if scalars.count(x) > 1})
        if dup:
            raise fail(key, dup[0], f"named twice; each {causality} of {fname} drives one channel")
        # FMI 2.0 aliases (one value reference, two names) would make two channels of one variable
        vrs = [table[x].valueReference if x in table else (x,) for x in scalars]
        alias = next((x for i, x in enumerate(scalars) if vrs[i] in vrs[:i]), None)
        if alias is not None:
            other = scalars[vrs.index(table[alias].valueReference)]
            raise fail(key, alias, f"{alias!r} of {fname} is an alias of {other!r} (value reference "
                                   f"{table[alias].valueReference}); each channel needs a variable of its own")
        channels[key] = tuple(scalars)
    ins, outs = channels["inputs"], channels["outputs"]
    if len(ins) != len(outs):
        raise fail("inputs", inputs, f"{len(ins)} input(s) but {len(outs)} output(s) in plant.outputs; "
                                     f"allowed: as many inputs as outputs (one per channel); {iface.ports()}")
    start = dict(start or {})
    for name, value in start.items():
        _check_start(iface, fname, name, value, fail)
    m = 1
    if step is not None:
        m = substeps(Ts, step)
        if m is None:
            raise fail("step", step, f"does not divide Ts = {Ts:g} (Ts / step = {Ts / step:.6g}); allowed: "
                                     f"Ts / m for a whole number m >= 1, e.g. {_divisors_hint(Ts)}")
    return PlantFMU(path=path.resolve(), inputs=ins, outputs=outs, start=start,
                    step=step, substeps=m, model_identifier=iface.model_description.coSimulation.modelIdentifier,
                    isolation=isolation, timeout=float(timeout))


# ------------------------------------------------------------------ inspect
def _row(v) -> str:
    unit = v.unit or (v.declaredType.unit if v.declaredType is not None and hasattr(v.declaredType, "unit")
                      else None)
    values = start_values(v)
    start = "" if not values else f" = {values[0]}" if not shape(v) else f" = [{', '.join(values)}]"
    parts = [f"  {display_name(v)}{start}", v.type, f"[{unit}]" if unit else "",
             "structural" if v.causality == "structuralParameter" else v.variability or "", f"- {v.description}" if v.description else ""]
    return "  ".join(p for p in parts if p)


def inspect_text(path) -> str:
    """What ``hyperstable inspect`` prints before the skeleton: the FMU's interface."""
    iface = read_interface(path, key="fmu")
    md = iface.model_description
    de = md.defaultExperiment
    lines = [f"{Path(path).name}: FMI {md.fmiVersion} co-simulation, model identifier "
             f"{md.coSimulation.modelIdentifier}" + (f", made by {md.generationTool}" if md.generationTool else "")]
    if md.description:
        lines.append(f"  {md.description}")
    for title, group in (("inputs", iface.inputs), ("outputs", iface.outputs), ("parameters", iface.parameters)):
        lines.append(f"{title} ({len(group)}):")
        lines += [_row(v) for v in group] or ["  (none)"]
    if de is None:
        lines.append("default experiment: (none)")
    else:
        got = [f"{k} {getattr(de, k)}" for k in ("startTime", "stopTime", "stepSize", "tolerance")
               if getattr(de, k) is not None]
        lines.append(f"default experiment: {', '.join(got) or '(empty)'}")
    return "\n".join(lines)


def _c(code: str, comment: str) -> str:
    """A TOML line with a comment in column 33."""
    return f"{code:<32} # {comment}"


def _toml_str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _toml_value(v) -> str:
    """The start value of ``v`` as TOML (an array of the elements for an FMI 3.0 array)."""
    k = kind(v.type)

    def one(text: str) -> str:
        if k == "bool":
            return "true" if text.lower() in ("true", "1") else "false"
        if k == "str":
            return _toml_str(text)
        return str(int(text)) if k == "int" else repr(float(text))
    values = [one(x) for x in start_values(v)]
    return values[0] if not shape(v) else f"[{', '.join(values)}]"


def _channels(group) -> list:
    """``(name, start or None)`` of every Real/Float64 scalar of ``group``, array elements expanded."""
    out = []
    for v in group:
        if v.type not in _CHANNEL_TYPES:
            continue
        names, values = element_names(v), start_values(v)
        starts = values if len(values) == len(names) else [None] * len(names)
        out += [(n, None if x is None else float(x)) for n, x in zip(names, starts)]
    return out


def scenario_skeleton(path, fmu_ref: str | None = None) -> str:
    """A scenario for the FMU at ``path`` that parses and runs as it is.

    Channel ``i`` pairs the FMU's ``i``-th input with its ``i``-th output (for
    as many channels as the smaller of the two counts; an FMI 3.0 array counts
    as its elements, named ``u[1]``, ``u[2]``, ...); each reference is a
    unit step from the output's start value.  ``Ts`` is 1 s (the default
    experiment's ``stepSize`` when that is larger), ``step`` the default
    experiment's ``stepSize`` when it divides ``Ts``, and ``samples`` covers the
    default experiment's ``stopTime`` (else 500).

    Parameters
    ----------
    path : path
        The FMU.
    fmu_ref : str, optional
        What to write as ``plant.fmu`` (default: the file name, for a scenario
        saved next to the FMU).
    """
    iface = read_interface(path, key="fmu")
    md = iface.model_description
    real_in, real_out = _channels(iface.inputs), _channels(iface.outputs)
    n = min(len(real_in), len(real_out))
    if n == 0:
        raise PlantFMUError(f"fmu = {str(path)!r}: no Real/Float64 input/output pair to control; {iface.ports()}")
    de = md.defaultExperiment
    h = float(de.stepSize) if de is not None and de.stepSize is not None else None
    Ts = h if h is not None and h > 1.0 else 1.0
    step = h if h is not None and h < Ts and substeps(Ts, h) is not None else None
    stop = float(de.stopTime) if de is not None and de.stopTime is not None else None
    samples = max(20, int(round((stop - float(de.startTime or 0.0)) / Ts))) if stop is not None else 500
    name = re.sub(r"[^A-Za-z0-9_-]", "_", Path(path).stem)
    lines = [f"# Scenario skeleton written by `hyperstable inspect {Path(path).name}`.",
             "# It runs as it is (`hyperstable simulate THIS_FILE`); edit Ts, samples, the",
             "# channel pairs and the references for your plant.",
             f"name = {_toml_str(name)}",
             f"description = {_toml_str(md.description or 'plant FMU ' + Path(path).name)}",
             _c(f"Ts = {Ts!r}", "controller sample period [s]"),
             f"samples = {samples}",
             _c('master = "gauss-seidel"', 'or "jacobi"'),
             "",
             "[plant]",
             f"fmu = {_toml_str(fmu_ref or Path(path).name)}",
             _c(f"inputs = [{', '.join(_toml_str(name) for name, _ in real_in[:n])}]", f"driven by u[1..{n}]"),
             _c(f"outputs = [{', '.join(_toml_str(name) for name, _ in real_out[:n])}]", f"fed back as y[1..{n}]"),
             _c(f"step = {step!r}" if step is not None else "# step = 0.1",
                "plant communication step; Ts / step whole")]
    settable = [v for v in iface.parameters if v.start is not None and v.variability != "constant"
                and v.causality == "parameter" and kind(v.type) != "other"]
    if settable:
        shown = ", ".join(f"{v.name if re.fullmatch(r'[A-Za-z0-9_-]+', v.name) else _toml_str(v.name)} = "
                          f"{_toml_value(v)}" for v in settable[:8])
        lines.append(_c(f"# start = {{ {shown} }}", "the FMU's own start values"))
    lines += ["", "[controller]", 'preset = "default"', ""]
    at = max(1, (3 * samples) // 4)      # inside the default window (the second half): the metrics see the step
    for name, start in real_out[:n]:
        before = start if start is not None else 0.0
        lines += [_c("[[reference]]", name), 'kind = "step"', f"before = {before!r}",
                  f"after = {before + 1.0!r}", f"at = {at}", ""]
    return "\n".join(lines)


def add_inspect_parser(sub) -> None:
    """Register ``hyperstable inspect PLANT.fmu``."""
    p = add_command(sub, "inspect", _inspect,
                    "a plant FMU's inputs, outputs, parameters and a scenario skeleton for it")
    p.add_argument("fmu", help="an FMI 2.0 or FMI 3.0 co-simulation FMU")
    p.add_argument("--scenario", default=None,
                   help="write the skeleton to this .toml file (plant.fmu relative to it) instead of printing it")


def _inspect(args) -> int:
    """Check a plant FMU (its archive, its model description, and its binary, loaded and
    instantiated once in a child process), print its inputs, outputs, parameters (start, unit)
    and default experiment, then a scenario TOML skeleton that runs it under the controller."""
    fmu = Path(args.fmu)
    check_fmu(fmu)
    print(inspect_text(fmu))
    if args.scenario is None:
        print("\n# ---- scenario skeleton (save as a .toml file next to the FMU) ----")
        print(scenario_skeleton(fmu))
        return 0
    out = Path(args.scenario)
    if out.suffix != ".toml":
        raise ValueError(f"--scenario = {str(out)!r}: the scenario file name must end in .toml")
    ref = Path(os.path.relpath(fmu.resolve(), out.resolve().parent)).as_posix()
    with atomic_write(out) as fh:
        fh.write(scenario_skeleton(fmu, ref) + "\n")
    print(f"wrote {out}")
    return 0
