"""Scenario files: TOML declarations of a plant, a controller, references and metrics.

A scenario file (``scenarios/<name>.toml``)::

    name = "paper"                  # required
    description = "..."
    Ts = 1.0                        # sample period [s], required
    samples = 5000                  # required
    window = [2500, 5000]           # evaluation rows [first, end); default: second half
    master = "gauss-seidel"         # or "jacobi"
    data_dir = "data"               # optional: the folder CSV references are read from

    [plant]                         # required: a plant of the registry ...
    name = "paper"
    params = { b1 = 0.5 }           # optional parameter overrides

    [plant]                         # ... or a plant FMU (scenarios.cosim.user_plant)
    fmu = "models/MyTank.fmu"       # relative to the scenario file
    inputs = ["pump1", "pump2"]     # driven by u[1], u[2]; n = len(inputs)
    outputs = ["h1", "h2"]          # fed back as y[1], y[2]
    start = { A1 = 28.0 }           # optional parameter (or input) start values
    step = 0.1                      # optional plant communication step; Ts / step whole
    isolation = "process"           # optional: "process" (default: a child process) or "none"
    timeout = 60                    # optional: seconds one FMI call of the plant may take

    [controller]
    preset = "default"              # or "paper"
    overrides = { }                 # ControllerConfig fields (none in the shipped scenarios)

    [baseline]                      # optional: the PI's gains of `--pi scenario` (default: tuned)
    kp = [0.6, 0.6]
    ki = [0.35, 0.35]

    [[reference]]                   # one table per channel
    kind = "square"                 # constant, step, square, sine, random_steps, ramp, csv
    high = 1.0
    low = 0.5
    period = 100

    [[reference]]                   # a column of a CSV file: header row, one row per sample
    kind = "csv"
    file = "steps.csv"              # relative to data_dir
    column = "r1"

Every error names the file, the key and the value.

Bounds
------
``name`` is a plain file name (:data:`NAME_PATTERN`: letters, digits, ``.``,
``_`` and ``-``, not starting with ``.``, at most 100 characters): it names the
output folder ``out/<name>``, so it can neither leave ``out`` (no ``/``, no
``..``) nor carry terminal escape codes.

``samples`` is at most :data:`MAX_SAMPLES` (10^7: the references are held in
memory, 8 bytes per sample and channel; the master streams its rows to disk).
Every reference is computed in O(``samples``) memory whatever its settings
(:mod:`scenarios.scenario.reference`); its whole-number keys (``at``, ``period``,
``hold``, ``rise``) are at most :data:`MAX_REFERENCE_INDEX`.  A plant FMU's
``step`` asks for at most :data:`MAX_SUBSTEPS` plant steps per sample and
:data:`MAX_PLANT_STEPS` in the whole run (``samples * Ts / step``).

A ``csv`` reference is read only from inside ``data_dir``: the scenario file's
own folder, or a folder inside it that the file names (``data_dir``, relative
to the scenario file; it must resolve, symbolic links followed, inside the
scenario file's folder: no ``..``, no absolute path out of it).  Its ``file``
must resolve, symbolic links followed, to a regular file inside that folder
(no ``/etc/passwd``, no ``../../``) of at most
:data:`scenarios.scenario.reference.MAX_CSV_BYTES` bytes; it is checked when the
scenario is loaded, with one-line errors that name the file, the row and the
column but never repeat the file's content.
"""
from __future__ import annotations

import math
import re
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

import plants
from controller_fmu.core import PRESETS, ControllerConfig

from ..analysis.metrics import plant_events
from ..cosim.master import MODES
from ..cosim.user_plant import PlantFMU, PlantFMUError, check_plant_fmu
from . import reference as refs

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["Scenario", "ReferenceSpec", "ScenarioError", "load", "read_toml", "find", "names", "SCENARIO_DIR", "MAX_SAMPLES",
           "NAME_PATTERN", "MAX_SUBSTEPS", "MAX_PLANT_STEPS", "MAX_REFERENCE_INDEX"]

SCENARIO_DIR = Path(__file__).resolve().parents[1]   # the scenarios package, where the scenario files are
#: Largest ``samples`` of a scenario (and of ``--samples``).
MAX_SAMPLES = 10 ** 7
#: Largest scenario file read, in bytes.
MAX_SCENARIO_BYTES = 2 ** 20
#: A scenario's ``name``: a plain file name (it names the output folder ``out/<name>``).
NAME_PATTERN = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9._-]{0,99}")
#: Largest number of plant steps per sample a plant FMU's ``step`` may ask for (``Ts / step``).
MAX_SUBSTEPS = 10 ** 4
#: Largest number of plant steps in one run (``samples * Ts / step``): 10^9 calls of fmi2DoStep.
MAX_PLANT_STEPS = 10 ** 9
#: Largest value of a reference's whole-number key (``at``, ``period``, ``hold``, ``rise``).
MAX_REFERENCE_INDEX = 10 ** 15

# kind -> {key: (type, required, check)}
_POS = (lambda v: v > 0, "> 0")
_INT1 = (lambda v: 1 <= v <= MAX_REFERENCE_INDEX, "[1, 10^15] (MAX_REFERENCE_INDEX)")
_INT0 = (lambda v: 0 <= v <= MAX_REFERENCE_INDEX, "[0, 10^15] (MAX_REFERENCE_INDEX)")
_ANY = (lambda v: True, "any finite number")
_REF_KEYS = {
    "constant": {"value": (float, True, _ANY)},
    "step": {"before": (float, True, _ANY), "after": (float, True, _ANY), "at": (int, True, _INT0)},
    "square": {"high": (float, True, _ANY), "low": (float, True, _ANY), "period": (int, True, _INT1)},
    "sine": {"offset": (float, True, _ANY), "amplitude": (float, True, _ANY), "period": (float, True, _POS),
             "phase": (float, False, _ANY)},
    "random_steps": {"low": (float, True, _ANY), "high": (float, True, _ANY), "hold": (int, True, _INT1),
                     "seed": (int, False, (lambda v: v >= 0, ">= 0"))},
    "ramp": {"levels": (list, True, (lambda v: len(v) >= 2 and all(
                 isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v),
                 "a list of at least 2 finite numbers")),
             "rise": (int, True, _INT1), "hold": (int, True, _INT0)},
    "csv": {"file": (str, True, None), "column": (str, True, None)},
}
STEP_LIKE = ("step", "square", "random_steps")


class ScenarioError(ValueError):
    """A scenario file with an unknown key, a missing field or a value out of range."""


@dataclass(frozen=True)
class ReferenceSpec:
    """One channel's reference: its kind and settings."""

    kind: str
    params: dict

    def generate(self, samples: int, seed: int, base: Path) -> np.ndarray:
        """The reference for ``samples`` samples; random steps are offset by ``seed``.

        ``base`` is the folder a ``csv`` reference's ``file`` is relative to.
        """
        p = self.params
        if self.kind == "constant":
            return refs.constant(samples, p["value"])
        if self.kind == "step":
            return refs.step(samples, p["before"], p["after"], p["at"])
        if self.kind == "square":
            return refs.square(samples, p["high"], p["low"], p["period"])
        if self.kind == "sine":
            return refs.sine(samples, p["offset"], p["amplitude"], p["period"], p.get("phase", 0.0))
        if self.kind == "random_steps":
            return refs.random_steps(samples, p["low"], p["high"], p["hold"], p.get("seed", 0) + seed)
        if self.kind == "ramp":
            return refs.ramp(samples, p["levels"], p["rise"], p["hold"])
        return refs.from_csv(base / p["file"], p["column"], samples)


@dataclass(frozen=True)
class Scenario:
    """A parsed, validated scenario."""

    name: str
    description: str
    Ts: float
    samples: int
    window: tuple
    master: str
    plant: str
    plant_params: dict
    preset: str
    overrides: dict
    references: tuple
    baseline: dict
    path: Path = field(default=Path("."), compare=False)
    #: the checked plant FMU when ``[plant]`` names one (``plant`` is then its ``fmu`` string)
    plant_fmu: PlantFMU | None = None
    #: the folder ``csv`` references are read from (None: the scenario file's folder)
    data_dir: Path | None = None
    #: ``(samples, window)`` of the scenario file when :meth:`shortened` changed them, else None
    shortened_from: tuple | None = None
    #: the ``NAME: value`` settings applied by ``--set`` (:func:`scenarios.scenario.settings.apply_settings`), in order
    settings: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.references)

    @property
    def plant_inputs(self) -> tuple:
        """The plant FMU's variables driven by ``u[1..n]``."""
        if self.plant_fmu is not None:
            return self.plant_fmu.inputs
        return tuple(f"u[{i}]" for i in range(1, self.n + 1))

    @property
    def plant_outputs(self) -> tuple:
        """The plant FMU's variables fed back as ``y[1..n]``."""
        if self.plant_fmu is not None:
            return self.plant_fmu.outputs
        return tuple(f"y[{i}]" for i in range(1, self.n + 1))

    @property
    def step_like(self) -> bool:
        """Every channel's reference steps (the floor metric is meaningful)."""
        return all(r.kind in STEP_LIKE for r in self.references)

    @property
    def data_folder(self) -> Path:
        """The folder ``csv`` references are read from (and must lie in)."""
        return self.data_dir if self.data_dir is not None else self.path.parent

    @property
    def events(self) -> list:
        """The plant's known events within the run: ``[{"sample": k, "label": text}, ...]``.

        From the plant class's ``EVENTS`` attribute (:func:`scenarios.analysis.metrics.plant_events`:
        a sample or the name of the parameter that holds it, and a label); a
        plant FMU has none.
        """
        if self.plant_fmu is not None:
            return []
        return [ev for ev in plant_events(plants.get(self.plant), self.plant_params)
                if 0 <= ev["sample"] < self.samples]

    @property
    def window_moved(self) -> bool:
        """``--samples`` moved the evaluation window away from the scenario file's."""
        return self.shortened_from is not None and tuple(self.shortened_from[1]) != tuple(self.window)

    @property
    def window_note(self) -> str:
        """One line on the evaluation window, for the command line and ``metrics.json``."""
        first, end = self.window
        text = f"evaluation window: samples [{first}, {end}) of {self.samples}"
        if self.shortened_from is None:
            return text + " (as in the scenario file)"
        samples, (f0, e0) = self.shortened_from
        if not self.window_moved:
            return text + (" (as in the scenario file)" if samples == self.samples else
                           f" (as in the scenario file, which runs {samples} samples)")
        return text + (f" (moved by --samples {self.samples}: the scenario file's window is [{f0}, {e0}) "
                       f"of {samples} samples, scaled alike)")

    def shortened(self, samples: int) -> "Scenario":
        """The same scenario over ``samples`` samples, the window scaled alike.

        :attr:`shortened_from` keeps the scenario file's samples and window, and
        :attr:`window_note` says whether the window moved.
        """
        if isinstance(samples, bool) or not isinstance(samples, int) or not 2 <= samples <= MAX_SAMPLES:
            raise ScenarioError(f"samples = {samples!r}: allowed: a whole number in [2, {MAX_SAMPLES}] "
                                f"(MAX_SAMPLES)")
        if self.plant_fmu is not None:
            _check_plant_steps(self.path, samples, self.plant_fmu.substeps, "--samples")
        base = self.shortened_from or (self.samples, self.window)
        full, (first, end) = base
        scale = samples / full
        first = min(int(first * scale), samples - 1)
        end = samples if end >= full else max(first + 1, min(int(end * scale), samples))
        return replace(self, samples=samples, window=(first, end), shortened_from=(full, tuple(base[1])))

    def reference(self, seed: int = 0, samples: int | None = None) -> np.ndarray:
        """``(samples, n)`` array of the references."""
        samples = self.samples if samples is None else samples
        return np.stack([r.generate(samples, seed, self.data_folder) for r in self.references], axis=1)


def _err(path, key, value, problem) -> ScenarioError:
    return ScenarioError(f"{path}: {key} = {value!r}: {problem}")


def _take(path, table: dict, prefix: str, allowed: dict) -> dict:
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        k = unknown[0]
        return_err = _err(path, f"{prefix}{k}", table[k], f"unknown key; allowed: {', '.join(allowed)}")
        raise return_err
    out = {}
    for key, (typ, required, check) in allowed.items():
        label = f"{prefix}{key}"
        if key not in table:
            if required:
                raise ScenarioError(f"{path}: {label} is missing (required)")
            continue
        v = table[key]
        if typ is float:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise _err(path, label, v, "must be a finite number")
            v = float(v)
        elif typ is int:
            if isinstance(v, bool) or not isinstance(v, int):
                raise _err(path, label, v, "must be a whole number")
        elif typ is str:
            if not isinstance(v, str):
                raise _err(path, label, v, "must be a string")
        elif typ is dict:
            if not isinstance(v, dict):
                raise _err(path, label, v, "must be a table")
        elif typ is list:
            if not isinstance(v, list):
                raise _err(path, label, v, "must be an array")
        if check is not None and typ in (float, int, list):
            ok, text = check
            if not ok(v):
                raise _err(path, label, v, f"out of range; allowed: {text}")
        out[key] = v
    return out


def read_toml(path, what: str = "scenario", error: type[ScenarioError] = ScenarioError) -> dict:
    """The table of the TOML file ``path`` (a scenario or a sweep file: ``what``).

    Raises
    ------
    ScenarioError
        (``error``) One line naming the file: missing, not a regular file, over
        :data:`MAX_SCENARIO_BYTES`, unreadable, not UTF-8 text or not valid TOML.
    """
    path = Path(path)
    try:
        if not path.exists():
            raise error(f"{path}: cannot be read (no such file)")
        if not path.is_file():
            raise error(f"{path}: not a regular file; allowed: a {what} .toml file")
        size = path.stat().st_size
        if size > MAX_SCENARIO_BYTES:
            raise error(f"{path}: {size} bytes; allowed: at most {MAX_SCENARIO_BYTES} bytes for a "
                        f"{what} file (MAX_SCENARIO_BYTES)")
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise error(f"{path}: cannot be read ({exc.strerror or type(exc).__name__})") from None
    except UnicodeDecodeError:
        raise error(f"{path}: not UTF-8 text; allowed: a {what} .toml file") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML: {exc}") from None


def load(path) -> Scenario:
    """Parse and validate a scenario file.

    Raises
    ------
    ScenarioError
        Naming the file, the key and the value.
    """
    path = Path(path)
    data = read_toml(path)
    top = _take(path, data, "", {
        "name": (str, True, None), "description": (str, False, None), "Ts": (float, True, _POS),
        "samples": (int, True, (lambda v: 2 <= v <= MAX_SAMPLES, f"[2, {MAX_SAMPLES}] (MAX_SAMPLES)")),
        "window": (list, False, None), "master": (str, False, None), "data_dir": (str, False, None),
        "plant": (dict, True, None), "controller": (dict, False, None),
        "baseline": (dict, False, None), "reference": (list, True, None),
    })
    _check_name(path, top["name"])
    samples = top["samples"]
    master = top.get("master", "gauss-seidel")
    if master not in MODES:
        raise _err(path, "master", master, f"allowed: {', '.join(MODES)}")
    data_dir = _data_dir(path, top["data_dir"]) if "data_dir" in top else None
    window = top.get("window", [samples // 2, samples])
    if (len(window) != 2 or not all(isinstance(w, int) and not isinstance(w, bool) for w in window)
            or not 0 <= window[0] < window[1] <= samples):
        raise _err(path, "window", window, f"must be [first, end) rows with 0 <= first < end <= samples = {samples}")
    plant_fmu, plant_name, params, n = _plant(path, top["plant"], top["Ts"])
    if plant_fmu is not None:
        _check_plant_steps(path, samples, plant_fmu.substeps)
    ctrl = _take(path, top.get("controller", {}), "controller.",
                 {"preset": (str, False, None), "overrides": (dict, False, None)})
    preset = ctrl.get("preset", "default")
    if preset not in PRESETS:
        raise _err(path, "controller.preset", preset, f"allowed: {', '.join(PRESETS)}")
    overrides = ctrl.get("overrides", {})
    try:
        ControllerConfig.preset(preset, n, **overrides)
    except (ValueError, TypeError) as exc:
        raise ScenarioError(f"{path}: controller.overrides: {exc}") from None
    if len(top["reference"]) != n:
        what = (f"plant FMU {plant_fmu.path.name} has {n} channel(s) (plant.outputs)" if plant_fmu is not None
                else f"plant {plant_name!r} has {n} output(s)")
        raise _err(path, "reference", f"{len(top['reference'])} tables", f"{what}: one [[reference]] per channel")
    references = []
    for i, table in enumerate(top["reference"]):
        prefix = f"reference[{i + 1}]."
        if not isinstance(table, dict) or "kind" not in table:
            raise ScenarioError(f"{path}: {prefix}kind is missing (required)")
        kind = table["kind"]
        if kind not in _REF_KEYS:
            raise _err(path, f"{prefix}kind", kind, f"allowed: {', '.join(_REF_KEYS)}")
        p = _take(path, {k: v for k, v in table.items() if k != "kind"}, prefix, _REF_KEYS[kind])
        if kind == "csv":
            _check_csv(path, prefix, p, data_dir, samples)
        references.append(ReferenceSpec(kind, p))
    base = _take(path, top.get("baseline", {}), "baseline.",
                 {"kp": (list, False, None), "ki": (list, False, None)})
    baseline = {}      # no table: no gains (the PI is then tuned, scenarios.studies.pi_tuning.pi_baseline)
    for key in ("kp", "ki") if "baseline" in top else ():
        values = base.get(key)
        if not isinstance(values, list) or len(values) != n or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values):
            raise _err(path, f"baseline.{key}", values, f"must be {n} finite numbers")
        baseline[key] = [float(v) for v in values]
    return Scenario(name=top["name"], description=top.get("description", ""), Ts=top["Ts"],
                    samples=samples, window=tuple(window), master=master, plant=plant_name,
                    plant_params=dict(params), preset=preset, overrides=dict(overrides),
                    references=tuple(references), baseline=baseline, path=path, plant_fmu=plant_fmu,
                    data_dir=data_dir)


def _check_name(path: Path, name: str) -> None:
    """``name`` names the output folder ``out/<name>``: a plain file name, nothing that leaves ``out``."""
    if not NAME_PATTERN.fullmatch(name):
        raise _err(path, "name", name, "not a plain file name; allowed: 1 to 100 letters, digits, '.', '_' "
                                       "and '-', not starting with '.' (it names the output folder out/<name>)")


def _data_dir(path: Path, value: str) -> Path:
    """``data_dir``: a folder inside the scenario file's folder (symbolic links followed)."""
    home = path.parent.resolve()
    folder = (home / value).resolve()
    if not folder.is_relative_to(home):
        raise _err(path, "data_dir", value, f"resolves to {folder}, outside the scenario file's folder ({home}); "
                                            f"allowed: a folder inside it")
    if not folder.is_dir():
        raise _err(path, "data_dir", value, "no such folder (relative to the scenario file)")
    return folder


def _check_plant_steps(path: Path, samples: int, substeps: int, key: str = "plant.step") -> None:
    """The plant steps a run asks for: at most MAX_SUBSTEPS a sample and MAX_PLANT_STEPS in all."""
    if substeps > MAX_SUBSTEPS:
        raise ScenarioError(f"{path}: {key}: Ts / step = {substeps} plant steps per sample; allowed: at most "
                            f"{MAX_SUBSTEPS} (MAX_SUBSTEPS)")
    if samples * substeps > MAX_PLANT_STEPS:
        raise ScenarioError(f"{path}: {key}: samples * Ts / step = {samples} * {substeps} = "
                            f"{samples * substeps} plant steps; allowed: at most {MAX_PLANT_STEPS:.0e} "
                            f"(MAX_PLANT_STEPS)")


def _check_csv(path: Path, prefix: str, p: dict, data_dir: Path | None, samples: int) -> None:
    """A ``csv`` reference: a regular file inside the data folder whose column reads cleanly."""
    folder = (data_dir or path.parent).resolve()
    where = "data_dir" if data_dir is not None else "the scenario file's folder"
    target = (folder / p["file"]).resolve()
    if not target.is_relative_to(folder):
        raise _err(path, f"{prefix}file", p["file"], f"outside {where} ({folder}); allowed: a CSV file "
                                                     f"inside it (or name another folder with data_dir)")
    if not target.is_file():
        raise _err(path, f"{prefix}file", p["file"], f"no such file in {where} ({folder})")
    try:
        refs.from_csv(target, p["column"], samples)
    except ValueError as exc:
        raise ScenarioError(f"{path}: {prefix}file = {p['file']!r}: {exc}") from None


def _plant(path, table: dict, Ts: float):
    """``[plant]``: a registry plant (``name``, ``params``) or an FMU (``fmu``, ...).

    Returns ``(plant_fmu or None, plant name, params, n)``.
    """
    if "fmu" in table and "name" in table:
        raise _err(path, "plant.name", table["name"], "give plant.name (a plant of the registry) or "
                   "plant.fmu (an FMU file), not both")
    if "fmu" in table:
        p = _take(path, table, "plant.", {"fmu": (str, True, None), "inputs": (list, True, None),
                                          "outputs": (list, True, None), "start": (dict, False, None),
                                          "step": (float, False, _POS), "isolation": (str, False, None),
                                          "timeout": (float, False, _POS)})
        if "step" in p and Ts / p["step"] > MAX_SUBSTEPS + 0.5:   # before Ts / step is rounded (it may be inf)
            raise _err(path, "plant.step", p["step"], f"Ts / step = {Ts / p['step']:.6g} plant steps per sample; "
                                                      f"allowed: at most {MAX_SUBSTEPS} (MAX_SUBSTEPS)")
        try:
            fmu = check_plant_fmu(str(path), p["fmu"], path.parent, p["inputs"], p["outputs"], p.get("start"),
                                  p.get("step"), Ts, p.get("isolation"), p.get("timeout"))
        except PlantFMUError as exc:
            raise ScenarioError(str(exc)) from None
        return fmu, p["fmu"], {}, fmu.n
    if "name" not in table:
        raise ScenarioError(f"{path}: plant.name is missing (required: plant.name, a plant of the registry, "
                            f"or plant.fmu, an FMU file)")
    plant = _take(path, table, "plant.", {"name": (str, True, None), "params": (dict, False, None)})
    if plant["name"] not in plants.names():
        raise _err(path, "plant.name", plant["name"], f"unknown plant; allowed: {', '.join(plants.names())}")
    cls = plants.get(plant["name"])
    params = plant.get("params", {})
    try:
        cls(**params)
    except ValueError as exc:
        raise ScenarioError(f"{path}: plant.params: {exc}") from None
    return None, plant["name"], params, cls.n_y


def names() -> list[str]:
    """Names of the scenario files shipped in ``scenarios/``."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def find(name_or_path: str) -> Scenario:
    """A shipped scenario by name, or a scenario file by path."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return load(p)
    candidate = SCENARIO_DIR / f"{name_or_path}.toml"
    if not candidate.exists():
        raise ScenarioError(f"scenario {name_or_path!r} not found; shipped: {', '.join(names())}")
    return load(candidate)
