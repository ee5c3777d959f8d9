"""Scenario files: TOML declarations of a plant, a controller, references and metrics.

A scenario file (``scenarios/<name>.toml``)::

    name = "paper"                  # required
    description = "..."
    Ts = 1.0                        # sample period [s], required
    samples = 5000                  # required
    window = [2500, 5000]           # evaluation rows [first, end); default: second half
    master = "gauss-seidel"         # or "jacobi"

    [plant]                         # required: a plant of the registry ...
    name = "paper"
    params = { b1 = 0.5 }           # optional parameter overrides

    [plant]                         # ... or a plant FMU (scenarios.user_plant)
    fmu = "plants/MyTank.fmu"       # relative to the scenario file
    inputs = ["pump1", "pump2"]     # driven by u[1], u[2]; n = len(inputs)
    outputs = ["h1", "h2"]          # fed back as y[1], y[2]
    start = { A1 = 28.0 }           # optional parameter (or input) start values
    step = 0.1                      # optional plant communication step; Ts / step whole

    [controller]
    preset = "default"              # or "paper"
    overrides = { }                 # ControllerConfig fields (none in the shipped scenarios)

    [baseline]                      # discrete PI of `hyperstable compare`
    kp = [0.6, 0.6]
    ki = [0.35, 0.35]

    [[reference]]                   # one table per channel
    kind = "square"                 # constant, step, square, sine, random_steps, csv
    high = 1.0
    low = 0.5
    period = 100

Every error names the file, the key and the value.
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import reference as refs
from .user_plant import PlantFMU, PlantFMUError, check_plant_fmu

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["Scenario", "ReferenceSpec", "ScenarioError", "load", "find", "names", "SCENARIO_DIR"]

SCENARIO_DIR = Path(__file__).resolve().parent
MASTER_MODES = ("gauss-seidel", "jacobi")

# kind -> {key: (type, required, check)}
_POS = (lambda v: v > 0, "> 0")
_INT1 = (lambda v: v >= 1, ">= 1")
_ANY = (lambda v: True, "any finite number")
_REF_KEYS = {
    "constant": {"value": (float, True, _ANY)},
    "step": {"before": (float, True, _ANY), "after": (float, True, _ANY), "at": (int, True, (lambda v: v >= 0, ">= 0"))},
    "square": {"high": (float, True, _ANY), "low": (float, True, _ANY), "period": (int, True, _INT1)},
    "sine": {"offset": (float, True, _ANY), "amplitude": (float, True, _ANY), "period": (float, True, _POS),
             "phase": (float, False, _ANY)},
    "random_steps": {"low": (float, True, _ANY), "high": (float, True, _ANY), "hold": (int, True, _INT1),
                     "seed": (int, False, (lambda v: v >= 0, ">= 0"))},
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
        """The reference for ``samples`` samples; random steps are offset by ``seed``."""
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

    def shortened(self, samples: int) -> "Scenario":
        """The same scenario over ``samples`` samples, the window scaled alike."""
        if samples < 2:
            raise ScenarioError(f"samples = {samples}: allowed: >= 2")
        first, end = self.window
        scale = samples / self.samples
        first = min(int(first * scale), samples - 1)
        end = samples if end >= self.samples else max(first + 1, min(int(end * scale), samples))
        from dataclasses import replace
        return replace(self, samples=samples, window=(first, end))

    def reference(self, seed: int = 0, samples: int | None = None) -> np.ndarray:
        """``(samples, n)`` array of the references."""
        samples = self.samples if samples is None else samples
        return np.stack([r.generate(samples, seed, self.path.parent) for r in self.references], axis=1)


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
        if check is not None and typ in (float, int):
            ok, text = check
            if not ok(v):
                raise _err(path, label, v, f"out of range; allowed: {text}")
        out[key] = v
    return out


def load(path) -> Scenario:
    """Parse and validate a scenario file.

    Raises
    ------
    ScenarioError
        Naming the file, the key and the value.
    """
    from controller_fmu.core import PRESETS, ControllerConfig

    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot be read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    top = _take(path, data, "", {
        "name": (str, True, None), "description": (str, False, None), "Ts": (float, True, _POS),
        "samples": (int, True, (lambda v: v >= 2, ">= 2")), "window": (list, False, None),
        "master": (str, False, None), "plant": (dict, True, None), "controller": (dict, False, None),
        "baseline": (dict, False, None), "reference": (list, True, None),
    })
    samples = top["samples"]
    master = top.get("master", "gauss-seidel")
    if master not in MASTER_MODES:
        raise _err(path, "master", master, f"allowed: {', '.join(MASTER_MODES)}")
    window = top.get("window", [samples // 2, samples])
    if (len(window) != 2 or not all(isinstance(w, int) and not isinstance(w, bool) for w in window)
            or not 0 <= window[0] < window[1] <= samples):
        raise _err(path, "window", window, f"must be [first, end) rows with 0 <= first < end <= samples = {samples}")
    plant_fmu, plant_name, params, n = _plant(path, top["plant"], top["Ts"])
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
        if kind == "csv" and not (path.parent / p["file"]).is_file():
            raise _err(path, f"{prefix}file", p["file"], "no such file (relative to the scenario file)")
        references.append(ReferenceSpec(kind, p))
    base = _take(path, top.get("baseline", {}), "baseline.",
                 {"kp": (list, False, None), "ki": (list, False, None)})
    baseline = {}
    for key, default in (("kp", 0.5), ("ki", 0.3)):
        values = base.get(key, [default] * n)
        if len(values) != n or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                        and math.isfinite(v) for v in values):
            raise _err(path, f"baseline.{key}", values, f"must be {n} finite numbers")
        baseline[key] = [float(v) for v in values]
    return Scenario(name=top["name"], description=top.get("description", ""), Ts=top["Ts"],
                    samples=samples, window=tuple(window), master=master, plant=plant_name,
                    plant_params=dict(params), preset=preset, overrides=dict(overrides),
                    references=tuple(references), baseline=baseline, path=path, plant_fmu=plant_fmu)


def _plant(path, table: dict, Ts: float):
    """``[plant]``: a registry plant (``name``, ``params``) or an FMU (``fmu``, ...).

    Returns ``(plant_fmu or None, plant name, params, n)``.
    """
    import plants
    if "fmu" in table and "name" in table:
        raise _err(path, "plant.name", table["name"], "give plant.name (a plant of the registry) or "
                   "plant.fmu (an FMU file), not both")
    if "fmu" in table:
        p = _take(path, table, "plant.", {"fmu": (str, True, None), "inputs": (list, True, None),
                                          "outputs": (list, True, None), "start": (dict, False, None),
                                          "step": (float, False, _POS)})
        try:
            fmu = check_plant_fmu(str(path), p["fmu"], path.parent, p["inputs"], p["outputs"], p.get("start"),
                                  p.get("step"), Ts)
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
