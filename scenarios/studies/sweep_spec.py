"""Sweep files: TOML declarations of a set of runs (scenarios x controllers x seeds x grid).

A sweep file (``scenarios/sweeps/<name>.toml``, or anywhere)::

    scenarios = ["paper", "narendra"]    # required: shipped names or scenario files
    controllers = ["default", "no-network"]   # default: ["default"]
    seeds = [0, 1, 2]                    # or {start = 0, stop = 100} (stop excluded); default [0]
    samples = 600                        # optional: shortens (or lengthens) every scenario
    timeout = 600.0                      # optional: seconds one run may take (default 3600)
    backend = "auto"                     # or "fmu", "native", "inprocess" (default "auto": the fastest
                                         # exact one, native for a registry plant, fmu for a plant FMU)

    [grid]                               # optional: ControllerConfig settings, each a list
    eta = [0.1, 0.15]

    [plant_grid]                         # optional: plant parameters, each a list
    b1 = [0.4, 0.5]

The runs are the product of every list.  A scenario file given by path is
resolved relative to the sweep file.  Every error names the file, the key and
the value, as scenario files do (:mod:`scenarios.scenario.spec`).

Each run has a stable id, the hash of its scenario (name and definition), its
controller, seed, grid values and sample count: the results folder keeps one
row per id, so a sweep started again runs only the ids it lacks.  The id does
not hold the backend: ``fmu`` and ``native`` give the same rows (tested); each
row's ``backend`` column says which one ran it.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import plants
from controller_fmu.core import ControllerConfig

from ..scenario.runner import VARIANTS
from ..scenario.spec import NAME_PATTERN, Scenario, ScenarioError, find, read_toml

__all__ = ["SweepError", "SweepSpec", "RunSpec", "load_sweep", "make_sweep", "run_id",
           "DEFAULT_TIMEOUT", "BACKENDS", "PLANT_PREFIX", "resolve_backend", "check_backend"]

#: Seconds one run may take unless the sweep file says otherwise.
DEFAULT_TIMEOUT = 3600.0
#: ``auto``: per scenario, the fastest backend whose rows equal ``fmu``'s (:func:`resolve_backend`)
BACKENDS = ("auto", "fmu", "native", "inprocess")
#: Column prefix of plant-parameter grid settings in the results (``plant.b1``).
PLANT_PREFIX = "plant."
_TOP_KEYS = ("name", "description", "scenarios", "controllers", "seeds", "samples", "timeout",
             "backend", "grid", "plant_grid")
#: ControllerConfig fields a grid may not set: ``n`` follows the plant, ``seed`` is the sweep's seeds.
_NOT_GRID = ("n", "seed")


class SweepError(ScenarioError):
    """A sweep file with an unknown key, a missing field or a value out of range."""


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: everything a worker needs, and its stable id.

    ``scenario`` is already shortened and carries the grid's controller
    overrides and plant parameters, so ``run_scenario(scenario, controller,
    seed, backend)`` is the whole run.
    """

    run_id: str
    scenario: Scenario
    controller: str
    seed: int
    grid: dict
    backend: str = "fmu"
    timeout: float = DEFAULT_TIMEOUT

    def key_columns(self) -> dict:
        """The identifying columns of the run's row (and the backend that runs it)."""
        return {"run_id": self.run_id, "scenario": self.scenario.name, "controller": self.controller,
                "seed": self.seed, "samples": self.scenario.samples, "backend": self.backend, **self.grid}


@dataclass(frozen=True)
class SweepSpec:
    """A parsed, validated sweep."""

    name: str
    scenarios: tuple
    controllers: tuple
    seeds: tuple
    samples: int | None = None
    timeout: float = DEFAULT_TIMEOUT
    backend: str = "auto"
    grid: dict = field(default_factory=dict)
    plant_grid: dict = field(default_factory=dict)
    path: Path = Path(".")

    @property
    def grid_columns(self) -> list[str]:
        """Result columns of the swept settings, in file order."""
        return list(self.grid) + [PLANT_PREFIX + k for k in self.plant_grid]

    def runs(self) -> list[RunSpec]:
        """The product of scenarios, controllers, seeds and grid values."""
        keys = list(self.grid) + [PLANT_PREFIX + k for k in self.plant_grid]
        values = list(self.grid.values()) + list(self.plant_grid.values())
        out = []
        for sc in self.scenarios:
            base = sc if self.samples is None else sc.shortened(self.samples)
            for combo in itertools.product(*values):
                point = dict(zip(keys, combo))
                sc_run = _apply(base, point)
                for controller in self.controllers:
                    for seed in self.seeds:
                        out.append(RunSpec(run_id(sc_run, controller, seed, point), sc_run, controller,
                                           seed, point, resolve_backend(sc_run, self.backend), self.timeout))
        return out


def resolve_backend(sc: Scenario, backend: str) -> str:
    """The backend that runs ``sc``: ``auto`` is ``native`` for a registry plant (the compiled loop,
    the rows of ``fmu``), ``fmu`` for a plant FMU (the master is the only engine that runs it)."""
    if backend != "auto":
        return backend
    return "fmu" if sc.plant_fmu is not None else "native"


def check_backend(path, backend, scenarios, key: str = "backend") -> str:
    """``backend`` if it is one of :data:`BACKENDS` and runs every scenario, else a SweepError naming
    ``path`` and ``key`` (the sweep file's ``backend``, or the command's ``--backend``)."""
    if backend not in BACKENDS:
        raise _err(path, key, backend, f"allowed: {', '.join(BACKENDS)}")
    fmu_plants = [sc.name for sc in scenarios if sc.plant_fmu is not None]
    if backend in ("native", "inprocess") and fmu_plants:
        raise _err(path, key, backend, f"scenario {fmu_plants[0]!r} has a plant FMU, which runs with "
                                       f"backend fmu only; allowed: auto, fmu")
    return backend


def _apply(sc: Scenario, point: dict) -> Scenario:
    ctrl = {k: v for k, v in point.items() if not k.startswith(PLANT_PREFIX)}
    plant = {k[len(PLANT_PREFIX):]: v for k, v in point.items() if k.startswith(PLANT_PREFIX)}
    if not point:
        return sc
    return replace(sc, overrides={**sc.overrides, **ctrl}, plant_params={**sc.plant_params, **plant})


def _scenario_digest(sc: Scenario) -> str:
    data = {f.name: getattr(sc, f.name) for f in fields(sc) if f.name != "path"}
    data["references"] = [asdict(r) for r in sc.references]
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=repr).encode()).hexdigest()


def run_id(sc: Scenario, controller: str, seed: int, grid: dict) -> str:
    """Stable id of a run: hash of the scenario (name and definition, samples included),
    the controller, the seed and the grid values."""
    key = json.dumps({"scenario": sc.name, "definition": _scenario_digest(sc), "samples": sc.samples,
                      "controller": controller, "seed": seed, "grid": grid}, sort_keys=True, default=repr)
    return hashlib.sha256(key.encode()).hexdigest()[:16]


# ---------------------------------------------------------------------- parsing
def _err(path, key, value, problem) -> SweepError:
    return SweepError(f"{path}: {key} = {value!r}: {problem}")


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _string_list(path, key, value, allowed=None) -> tuple:
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise _err(path, key, value, "must be a non-empty array of strings")
    for v in value:
        if allowed is not None and v not in allowed:
            raise _err(path, key, v, f"unknown; allowed: {', '.join(allowed)}")
    if len(set(value)) != len(value):
        raise _err(path, key, value, "lists a value twice")
    return tuple(value)


def _seeds(path, value) -> tuple:
    if isinstance(value, dict):
        unknown = sorted(set(value) - {"start", "stop"})
        if unknown:
            raise _err(path, f"seeds.{unknown[0]}", value[unknown[0]], "unknown key; allowed: start, stop")
        for k in ("start", "stop"):
            if k not in value:
                raise SweepError(f"{path}: seeds.{k} is missing (required in a seed range)")
            if not _is_int(value[k]) or value[k] < 0:
                raise _err(path, f"seeds.{k}", value[k], "must be a whole number >= 0")
        if value["stop"] <= value["start"]:
            raise _err(path, "seeds.stop", value["stop"], f"must be > seeds.start = {value['start']} "
                                                          "(the range excludes stop)")
        return tuple(range(value["start"], value["stop"]))
    if not isinstance(value, list) or not value:
        raise _err(path, "seeds", value, "must be a non-empty array of whole numbers or {start, stop}")
    for s in value:
        if not _is_int(s) or s < 0:
            raise _err(path, "seeds", s, "must be a whole number >= 0")
    if len(set(value)) != len(value):
        raise _err(path, "seeds", value, "lists a seed twice")
    return tuple(value)


def _grid_values(path, label, values) -> list:
    if not isinstance(values, list) or not values:
        raise _err(path, label, values, "must be a non-empty array of values to sweep")
    if all(_is_number(v) for v in values):   # 0 and 0.1 in one list: both floats (one column type)
        values = [float(v) for v in values] if any(isinstance(v, float) for v in values) else values
    if len({json.dumps(v) for v in values}) != len(values):
        raise _err(path, label, values, "lists a value twice")
    return values


def _controller_grid(path, grid, scenarios, controllers) -> dict:
    allowed = [f.name for f in fields(ControllerConfig) if f.name not in _NOT_GRID]
    out = {}
    for key, values in grid.items():
        if key not in allowed:
            raise _err(path, f"grid.{key}", values, f"unknown ControllerConfig setting; allowed: {', '.join(allowed)}")
        out[key] = _grid_values(path, f"grid.{key}", values)
    presets = sorted({"paper" if c == "paper" else "default" for c in controllers if c != "pi"})
    for sc in scenarios:
        for preset in presets or ["default"]:
            for combo in itertools.product(*out.values()):
                point = dict(zip(out, combo))
                try:
                    ControllerConfig.preset(preset, sc.n, **{**sc.overrides, **point})
                except (ValueError, TypeError) as exc:
                    shown = ", ".join(f"grid.{k} = {v!r}" for k, v in point.items())
                    raise SweepError(f"{path}: {shown} (scenario {sc.name}, preset {preset}): {exc}") from None
    return out


def _plant_grid(path, grid, scenarios) -> dict:
    out = {}
    for key, values in grid.items():
        label = f"plant_grid.{key}"
        out[key] = _grid_values(path, label, values)
        for sc in scenarios:
            if sc.plant not in plants.REGISTRY:
                raise _err(path, label, values, f"scenario {sc.name}: plant {sc.plant!r} is not a registered "
                                                f"plant with a parameter table; allowed plants: {', '.join(plants.names())}")
            names = [f.name for f in fields(plants.get(sc.plant).Params)]
            if key not in names:
                raise _err(path, label, values, f"not a parameter of plant {sc.plant!r} (scenario {sc.name}); "
                                                f"allowed: {', '.join(names)}")
            for v in out[key]:
                try:
                    plants.create(sc.plant, **{**sc.plant_params, key: v})
                except (ValueError, TypeError) as exc:
                    raise _err(path, label, v, f"scenario {sc.name}: {exc}") from None
    return out


def make_sweep(data: dict, path: Path | str = "<sweep>") -> SweepSpec:
    """Validate a sweep given as the parsed TOML table ``data``.

    Parameters
    ----------
    data : dict
        The keys of a sweep file.
    path : Path or str
        The file the table came from: named in errors, base of relative scenario paths.

    Raises
    ------
    SweepError
        Naming the file, the key and the value.
    """
    path = Path(path)
    unknown = sorted(set(data) - set(_TOP_KEYS))
    if unknown:
        raise _err(path, unknown[0], data[unknown[0]], f"unknown key; allowed: {', '.join(_TOP_KEYS)}")
    if "scenarios" not in data:
        raise SweepError(f"{path}: scenarios is missing (required)")
    scenarios = []
    for name in _string_list(path, "scenarios", data["scenarios"]):
        candidate = path.parent / name
        try:
            scenarios.append(find(str(candidate) if name.endswith(".toml") and candidate.exists() else name))
        except ScenarioError as exc:
            raise _err(path, "scenarios", name, str(exc)) from None
    if len({sc.name for sc in scenarios}) != len(scenarios):
        raise _err(path, "scenarios", data["scenarios"], "two scenarios share a name")
    controllers = _string_list(path, "controllers", data.get("controllers", ["default"]), VARIANTS)
    seeds = _seeds(path, data.get("seeds", [0]))
    samples = data.get("samples")
    if samples is not None and (not _is_int(samples) or samples < 2):
        raise _err(path, "samples", samples, "must be a whole number >= 2")
    timeout = data.get("timeout", DEFAULT_TIMEOUT)
    if not _is_number(timeout) or timeout <= 0:
        raise _err(path, "timeout", timeout, "must be a number of seconds > 0")
    backend = check_backend(path, data.get("backend", "auto"), scenarios)
    name = data.get("name", path.stem)
    for key in ("name", "description"):
        if key in data and not isinstance(data[key], str):
            raise _err(path, key, data[key], "must be a string")
    if "name" in data and not NAME_PATTERN.fullmatch(name):     # it names the results folder out/sweep-<name>
        raise _err(path, "name", name, "not a plain file name; allowed: 1 to 100 letters, digits, '.', '_' and "
                                       "'-', not starting with '.' (it names the folder out/sweep-<name>)")
    tables = {}
    for key in ("grid", "plant_grid"):
        tables[key] = data.get(key, {})
        if not isinstance(tables[key], dict):
            raise _err(path, key, tables[key], "must be a table of arrays")
    grid = _controller_grid(path, tables["grid"], scenarios, controllers)
    plant_grid = _plant_grid(path, tables["plant_grid"], scenarios)
    return SweepSpec(name=name, scenarios=tuple(scenarios), controllers=controllers, seeds=seeds,
                     samples=samples, timeout=float(timeout), backend=backend, grid=grid,
                     plant_grid=plant_grid, path=path)


def load_sweep(path) -> SweepSpec:
    """Parse and validate a sweep file (see the module docstring).

    The file is read as a scenario file is (:func:`scenarios.scenario.spec.read_toml`: the
    same size limit and the same errors, as SweepError); :func:`make_sweep`
    checks its keys.

    Raises
    ------
    SweepError
        Naming the file, the key and the value.
    """
    return make_sweep(read_toml(path, "sweep", SweepError), path)
