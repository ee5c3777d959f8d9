"""One runner for every scenario: export (cached), co-simulate, measure, write.

``run_scenario`` co-simulates the controller FMU with the plant FMU in the
master of :mod:`scenarios.master` (``backend="fmu"``, what users run) or runs the
same loop in-process on the core (``backend="inprocess"``, for quick studies).
Controller variants (``hyperstable compare``):

``default``, ``paper``
    The hyperstable controller with that preset (plus the scenario's overrides).
``no-network``
    The default preset with the network switched off: zero weights and zero
    learning rates, so ``f0_hat = 0`` at every sample.
``pi``
    The discrete PI baseline with the gains in ``sc.baseline`` (those of
    :func:`scenarios.pi_tuning.pi_baseline`: tuned, or the file's ``[baseline]``).

A scenario whose plant is an FMU file (:mod:`scenarios.user_plant`) runs with
``backend="fmu"`` only: the user's FMU is wired by its own variable names and
stepped ``plant_fmu.substeps`` times per sample; the result table is the
controller's (``r[i]``, ``y[i]``, ``u[i]`` and the diagnostics) as for a
registry plant.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import plants
from controller_fmu.core import ControllerConfig, HyperstableController
from controller_fmu.core.pi import DiscretePI
from controller_fmu.export import BACKENDS as FMU_BACKENDS
from controller_fmu.export import cached_fmu, controller_settings, pi_settings, plant_identifier, plant_settings

from .files import atomic_write
from .loop import CSVTable, ResultTable, run_loop
from .master import Connection, FMUSpec, Master, MasterError
from .metrics import table_metrics
from .plots import plot_run
from .recorder import CSVRecorder, temporary_recorder
from .spec import Scenario

__all__ = ["VARIANTS", "run_scenario", "scenario_metrics", "write_outputs", "ScenarioRun", "controller_config",
           "loop_connections", "plant_spec", "MEMORY_ROWS"]

VARIANTS = ("default", "paper", "no-network", "pi")
NO_NETWORK = {"weight_init": 0.0, "eta": 0.0, "rho": 0.0}
#: Runs of more samples stream their rows to a temporary CSV file (memory flat with the samples) when
#: no ``result`` file is given; shorter ones keep them in memory.
MEMORY_ROWS = 20_000


class ScenarioRun:
    """A finished run: the result table, its metrics and how it ended.

    ``table`` is a :class:`~scenarios.loop.CSVTable` (columns read from the file
    on use) when the run streamed its rows to disk; ``write_outputs`` then moves
    or copies that file instead of writing it again.
    """

    def __init__(self, scenario: Scenario, variant: str, seed: int, table: ResultTable,
                 diverged: bool, message: str = ""):
        self.scenario, self.variant, self.seed = scenario, variant, seed
        self.table, self.diverged, self.message = table, diverged, message
        self.metrics = scenario_metrics(self)


def controller_config(sc: Scenario, variant: str, seed: int):
    """The ``ControllerConfig`` of controller ``variant`` on scenario ``sc`` with ``seed``.

    ``pi`` takes the default preset's (for its output limits).  Under a Jacobi
    master ``input_delay`` defaults to 2 (see :mod:`scenarios.system`).
    """
    preset = "paper" if variant == "paper" else ("default" if variant in ("default", "no-network") else sc.preset)
    overrides = dict(sc.overrides, seed=seed)
    if sc.master == "jacobi":
        # a Jacobi master gives the plant u(t-1): two samples from u to y (see scenarios.system)
        overrides.setdefault("input_delay", 2)
    if variant == "no-network":
        overrides.update(NO_NETWORK)
    return ControllerConfig.preset(preset, sc.n, **overrides)


def _fmus(sc: Scenario, variant: str, seed: int, fmu_backend: str):
    if variant == "pi":
        cfg = controller_config(sc, "default", seed)
        ctrl = cached_fmu("pi", pi_settings(sc.n, sc.baseline["kp"], sc.baseline["ki"], list(cfg.u_min),
                                            list(cfg.u_max), sc.Ts), "DiscretePI", fmu_backend)
    else:
        cfg = controller_config(sc, variant, seed)
        settings = controller_settings(sc.n, "default", sc.Ts)
        settings["config"] = cfg.to_dict()
        settings["preset"] = variant
        ctrl = cached_fmu("controller", settings, "HyperstableController", fmu_backend)
    if sc.plant_fmu is not None:
        return ctrl, sc.plant_fmu.path
    plant = cached_fmu("plant", plant_settings(sc.plant, sc.Ts, sc.plant_params), plant_identifier(sc.plant),
                       fmu_backend)
    return ctrl, plant


def plant_spec(sc: Scenario, path) -> FMUSpec:
    """The plant of ``sc`` as instance ``plant`` of the master: a user FMU's start values and sub-steps."""
    if sc.plant_fmu is None:
        return FMUSpec("plant", path)
    return FMUSpec("plant", path, dict(sc.plant_fmu.start), sc.plant_fmu.substeps)


def loop_connections(sc: Scenario) -> list:
    """``plant.<output i> -> controller.y[i]`` and ``controller.u[i] -> plant.<input i>``."""
    out = [Connection("plant", name, "controller", f"y[{i}]") for i, name in enumerate(sc.plant_outputs, 1)]
    out += [Connection("controller", f"u[{i}]", "plant", name) for i, name in enumerate(sc.plant_inputs, 1)]
    return out


def _progress(label: str):
    if not sys.stderr.isatty():
        return None
    width = 30

    def show(k: int, steps: int) -> None:
        done = int(width * k / steps)
        sys.stderr.write(f"\r{label} [{'#' * done}{'.' * (width - done)}] {k}/{steps}")
        if k == steps:
            sys.stderr.write("\n")
        sys.stderr.flush()
    return show


def run_scenario(sc: Scenario, variant: str = "default", seed: int = 0, backend: str = "fmu",
                 progress: bool = False, result=None, fmu_backend: str = "native") -> ScenarioRun:
    """Run one scenario with one controller variant.

    Parameters
    ----------
    sc : Scenario
        Possibly :meth:`~Scenario.shortened`.
    variant : str
        One of :data:`VARIANTS`.
    seed : int
        Seed of the controller's network and offset of random references.
    backend : str
        ``fmu`` (co-simulation of exported FMUs) or ``inprocess``.
    progress : bool
        Show a progress bar on a terminal.
    fmu_backend : str
        With ``backend="fmu"``: the FMUs' backend, ``native`` (default) or ``python``
        (see :mod:`controller_fmu.export`).
    result : path, optional
        Stream the rows into this CSV file (``backend="fmu"``; published
        atomically when the run ends, also when it diverged).  Without it a run
        of more than :data:`MEMORY_ROWS` samples streams into a temporary file
        that goes with the run (moved into place by :func:`write_outputs`).

    Returns
    -------
    ScenarioRun
        ``diverged`` is True when the plant left its domain or an FMU refused a
        step; the table then holds the rows up to that point.
    """
    if variant not in VARIANTS:
        raise ValueError(f"controller = {variant!r}; allowed: {', '.join(VARIANTS)}")
    if variant == "pi" and not sc.baseline:
        raise ValueError(f"controller = 'pi': scenario {sc.name!r} carries no PI gains; take them from "
                         f"scenarios.pi_tuning.pi_baseline (tuned, or the file's [baseline] table)")
    R = sc.reference(seed)
    if backend == "inprocess":
        if sc.plant_fmu is not None:
            raise ValueError(f"backend = 'inprocess': the plant of scenario {sc.name!r} is an FMU "
                             f"(plant.fmu = {sc.plant!r}); it runs with backend 'fmu' only")
        if variant == "pi":
            cfg = controller_config(sc, "default", seed)
            ctrl = DiscretePI(sc.baseline["kp"], sc.baseline["ki"], cfg.u_min, cfg.u_max)
        else:
            ctrl = HyperstableController(controller_config(sc, variant, seed))
        table = run_loop(ctrl, plants.create(sc.plant, **sc.plant_params), R, Ts=sc.Ts)
        if result is not None:
            table.to_csv(result)
            table = CSVTable(result, table.diverged, table.message)
        return ScenarioRun(sc, variant, seed, table, table.diverged, table.message)
    if backend != "fmu":
        raise ValueError(f"backend = {backend!r}; allowed: fmu, inprocess")
    if fmu_backend not in FMU_BACKENDS:
        raise ValueError(f"fmu_backend = {fmu_backend!r}; allowed: {', '.join(FMU_BACKENDS)}")
    ctrl_path, plant_path = _fmus(sc, variant, seed, fmu_backend)
    master = Master([FMUSpec("controller", ctrl_path), plant_spec(sc, plant_path)], loop_connections(sc),
                    sc.Ts, sc.master)
    inputs = {("controller", f"r[{i + 1}]"): R[:, i] for i in range(sc.n)}
    cb = _progress(f"{sc.name}/{variant}") if progress else None
    recorder = (CSVRecorder(result) if result is not None
                else temporary_recorder() if sc.samples > MEMORY_ROWS else None)
    try:
        table = master.run(sc.samples, inputs, record="controller", progress=cb, recorder=recorder)
        return ScenarioRun(sc, variant, seed, table, False)
    except MasterError as exc:
        exc.partial.diverged, exc.partial.message = True, str(exc)
        return ScenarioRun(sc, variant, seed, exc.partial, True, str(exc))


def output_limits(sc: Scenario, variant: str) -> tuple:
    """``(u_min, u_max)`` per channel of controller ``variant`` (the PI baseline has the default preset's)."""
    cfg = controller_config(sc, "default" if variant == "pi" else variant, 0)
    return list(cfg.u_min), list(cfg.u_max)


def scenario_metrics(run: ScenarioRun) -> dict:
    """The ``metrics.json`` content of a run.

    Besides the metrics per channel it holds what the figures draw from the
    files alone: the scenario's description, the evaluation window and whether
    ``--samples`` moved it (``window_note``, ``window_moved``), the output limits
    ``u_min``/``u_max`` per channel, the plant's known events and the ``--set``
    settings applied.
    """
    sc, table = run.scenario, run.table
    first, end = sc.window
    u_min, u_max = output_limits(sc, run.variant)
    out = {"scenario": sc.name, "description": sc.description, "controller": run.variant, "seed": run.seed,
           "samples": sc.samples, "Ts": sc.Ts, "window": [first, end], "window_note": sc.window_note,
           "window_moved": sc.window_moved, "diverged": bool(run.diverged), "message": run.message,
           "step_like": sc.step_like, "u_min": u_min, "u_max": u_max, "events": sc.events,
           "settings": dict(sc.settings), "channels": []}
    if run.diverged or table is None or len(table) < end:
        return out
    if isinstance(table, CSVTable):   # one pass over the file for every column the metrics read
        table.load([c for c in table.names if c.split("[")[0] in ("r", "y", "u")])
    out["channels"] = table_metrics(table, (first, end), (u_min, u_max), bedding_in=first)
    if isinstance(table, CSVTable):
        table.drop_cache()
    return out


def write_outputs(run: ScenarioRun, out: Path, fmt: str = "png") -> dict:
    """Write ``result.csv``, ``metrics.json`` and the figures into ``out``, each file atomically.

    A streamed table's file is moved into place (a temporary one) or copied
    (from the snapshot the table holds open), never parsed again; the figures
    then read ``result.csv`` and ``metrics.json`` as any later reader would.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    result = out / "result.csv"
    table = run.table
    if isinstance(table, CSVTable):
        if table.owned:
            table.adopt(result)
        elif table.path.resolve() != result.resolve():
            table.copy_to(result)
    elif table is not None:
        table.to_csv(result)
    with atomic_write(out / "metrics.json") as fh:
        fh.write(json.dumps(run.metrics, indent=2) + "\n")
    figures = plot_run(result, out, fmt=fmt) if table is not None and len(table) else []
    return {"result": result, "metrics": out / "metrics.json", "figures": figures}
