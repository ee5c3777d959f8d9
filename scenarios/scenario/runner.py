"""One runner for every scenario: export (cached), co-simulate, measure, write.

``run_scenario`` co-simulates the controller FMU with the plant FMU in the
master of :mod:`scenarios.cosim.master` (``backend="fmu"``, what users run), runs the
native FMUs' C controller and plant in one compiled loop with the master's rows
(``backend="native"``, :mod:`controller_fmu.native.loop`: sweeps and studies) or
runs the same loop in-process on the core (``backend="inprocess"``).
Controller variants (``hyperstable compare``):

``default``, ``paper``
    The hyperstable controller with that preset (plus the scenario's overrides).
``no-network``
    The default preset with the network switched off: zero weights and zero
    learning rates, so ``f0_hat = 0`` at every sample.
``pi``
    The discrete PI baseline with the gains in ``sc.baseline`` (those of
    :func:`scenarios.studies.pi_tuning.pi_baseline`: tuned, or the file's ``[baseline]``).

A scenario whose plant is an FMU file (:mod:`scenarios.cosim.user_plant`) runs with
``backend="fmu"`` only (the others refuse it in one line): the user's FMU is wired by its own variable names and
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
from controller_fmu.native.loop import NativeLoop

from ..analysis.metrics import table_metrics
from ..analysis.plots import plot_run
from ..cosim.files import STATUS_FILE, atomic_write, run_folder
from ..cosim.loop import CSVTable, ResultTable, run_loop
from ..cosim.master import Connection, FMUSpec, Master, MasterError
from ..cosim.recorder import CSVRecorder, MemoryRecorder, temporary_recorder
from .spec import Scenario

__all__ = ["VARIANTS", "BACKENDS", "run_scenario", "scenario_metrics", "write_outputs", "write_files",
           "folder_record", "ScenarioRun", "controller_config", "loop_connections", "plant_spec", "MEMORY_ROWS"]

VARIANTS = ("default", "paper", "no-network", "pi")
#: ``fmu``: the exported FMUs in the master; ``native``: the same native C controller and plant in one
#: compiled loop (registry plants; the same rows); ``inprocess``: the Python core and plant model
BACKENDS = ("fmu", "native", "inprocess")
NO_NETWORK = {"weight_init": 0.0, "eta": 0.0, "rho": 0.0}
#: Runs of more samples stream their rows to a temporary CSV file (memory flat with the samples) when
#: no ``result`` file is given; shorter ones keep them in memory.
MEMORY_ROWS = 20_000


class ScenarioRun:
    """A finished run: the result table, its metrics and how it ended.

    ``table`` is a :class:`~scenarios.cosim.loop.CSVTable` (columns read from the file
    on use) when the run streamed its rows to disk; ``write_outputs`` then moves
    or copies that file instead of writing it again.

    ``error`` is the one-line message of a failure of the run itself (an
    isolated plant FMU's process crashed, exited or timed out, an FMU could not
    be set up, or teardown failed; :attr:`scenarios.cosim.master.MasterError.fatal`),
    "" otherwise: the table then holds the rows up to the failure (all of them
    when teardown failed), and the caller reports the error.
    """

    def __init__(self, scenario: Scenario, variant: str, seed: int, table: ResultTable,
                 diverged: bool, message: str = "", error: str = ""):
        self.scenario, self.variant, self.seed = scenario, variant, seed
        self.table, self.diverged, self.message, self.error = table, diverged, message, error
        self.metrics = scenario_metrics(self)


def controller_config(sc: Scenario, variant: str, seed: int):
    """The ``ControllerConfig`` of controller ``variant`` on scenario ``sc`` with ``seed``.

    ``pi`` takes the default preset's (for its output limits).  Under a Jacobi
    master ``input_delay`` defaults to 2 (see :mod:`scenarios.scenario.system`).
    """
    preset = "paper" if variant == "paper" else ("default" if variant in ("default", "no-network") else sc.preset)
    overrides = dict(sc.overrides, seed=seed)
    if sc.master == "jacobi":
        # a Jacobi master gives the plant u(t-1): two samples from u to y (see scenarios.scenario.system)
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
    p = sc.plant_fmu
    return FMUSpec("plant", path, dict(p.start), p.substeps, isolation=p.isolation, timeout=p.timeout)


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
        ``fmu`` (co-simulation of exported FMUs), ``native`` (the native FMUs' C
        controller and plant in one compiled loop, :mod:`controller_fmu.native.loop`:
        the rows of ``fmu`` with ``fmu_backend="native"``, for a registry plant) or
        ``inprocess``.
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
                         f"scenarios.studies.pi_tuning.pi_baseline (tuned, or the file's [baseline] table)")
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
    if backend == "native":
        return _run_native(sc, variant, seed, R, _recorder(sc, result), _progress(sc.name + "/" + variant)
                           if progress else None)
    if backend != "fmu":
        raise ValueError(f"backend = {backend!r}; allowed: {', '.join(BACKENDS)}")
    if fmu_backend not in FMU_BACKENDS:
        raise ValueError(f"fmu_backend = {fmu_backend!r}; allowed: {', '.join(FMU_BACKENDS)}")
    ctrl_path, plant_path = _fmus(sc, variant, seed, fmu_backend)
    master = Master([FMUSpec("controller", ctrl_path), plant_spec(sc, plant_path)], loop_connections(sc),
                    sc.Ts, sc.master)
    inputs = {("controller", f"r[{i + 1}]"): R[:, i] for i in range(sc.n)}
    cb = _progress(f"{sc.name}/{variant}") if progress else None
    recorder = _recorder(sc, result)
    try:
        table = master.run(sc.samples, inputs, record="controller", progress=cb, recorder=recorder)
        return ScenarioRun(sc, variant, seed, table, False)
    except MasterError as exc:
        diverged = not exc.complete
        exc.partial.diverged, exc.partial.message = diverged, str(exc) if diverged else ""
        return ScenarioRun(sc, variant, seed, exc.partial, diverged, exc.partial.message,
                           str(exc) if exc.fatal else "")


def _recorder(sc: Scenario, result):
    """``result`` streamed to, or a temporary file for a long run, or memory."""
    return (CSVRecorder(result) if result is not None
            else temporary_recorder() if sc.samples > MEMORY_ROWS else MemoryRecorder())


def _run_native(sc: Scenario, variant: str, seed: int, R, recorder, progress) -> ScenarioRun:
    """``backend="native"``: the compiled loop, recording what the master records."""
    if sc.plant_fmu is not None:
        raise ValueError(f"backend = 'native': the plant of scenario {sc.name!r} is an FMU "
                         f"(plant.fmu = {sc.plant!r}); it runs with backend 'fmu' only")
    if variant == "pi":
        cfg = controller_config(sc, "default", seed)
        ctrl = pi_settings(sc.n, sc.baseline["kp"], sc.baseline["ki"], list(cfg.u_min), list(cfg.u_max), sc.Ts)["pi"]
    else:
        ctrl = controller_config(sc, variant, seed)
    loop = NativeLoop(ctrl, sc.plant, plant_settings(sc.plant, sc.Ts, sc.plant_params)["params"], sc.Ts, sc.master)
    recorder.start(loop.columns)
    try:
        stop = loop.run(R[:sc.samples], recorder.record_block, progress=progress)
    except BaseException:
        recorder.abort()
        raise
    table = recorder.finish()
    table.diverged, table.message = stop is not None, stop.message if stop is not None else ""
    return ScenarioRun(sc, variant, seed, table, table.diverged, table.message)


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
    settings applied.  ``complete`` says whether the result holds every sample
    of the run, ``error`` the message of a failure of the run itself
    (:attr:`ScenarioRun.error`: a crashed, exited or hung plant FMU, a failed
    teardown), "" when there was none.
    """
    sc, table = run.scenario, run.table
    first, end = sc.window
    u_min, u_max = output_limits(sc, run.variant)
    out = {"scenario": sc.name, "description": sc.description, "controller": run.variant, "seed": run.seed,
           "samples": sc.samples, "Ts": sc.Ts, "window": [first, end], "window_note": sc.window_note,
           "window_moved": sc.window_moved, "diverged": bool(run.diverged), "message": run.message,
           "step_like": sc.step_like, "u_min": u_min, "u_max": u_max, "events": sc.events,
           "settings": dict(sc.settings), "complete": table is not None and len(table) == sc.samples,
           "error": run.error, "channels": []}
    if run.diverged or table is None or len(table) < end:
        return out
    if isinstance(table, CSVTable):   # one pass over the file for every column the metrics read
        table.load([c for c in table.names if c.split("[")[0] in ("r", "y", "u")])
    out["channels"] = table_metrics(table, (first, end), (u_min, u_max), bedding_in=first)
    if isinstance(table, CSVTable):
        table.drop_cache()
    return out


def write_files(run: ScenarioRun, folder, metrics: dict | None = None, fmt: str = "png") -> list[Path]:
    """Write ``result.csv``, ``metrics.json`` and the figures of ``run`` into ``folder``, each atomically.

    ``folder`` is usually the staging folder of a :class:`~scenarios.cosim.files.RunFolder`
    (see :func:`write_outputs`).  A streamed table's file is moved into place (a
    temporary one), left where it is (streamed into ``folder`` already) or copied
    (from the snapshot the table holds open), never parsed again; the figures
    then read ``result.csv`` and ``metrics.json`` as any later reader would.

    Returns
    -------
    list of Path
        ``result.csv`` (when the run has a table), ``metrics.json``, the figures.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    result = folder / "result.csv"
    table, files = run.table, []
    if isinstance(table, CSVTable):
        if table.owned:
            table.adopt(result)
        elif table.path.resolve() != result.resolve():
            table.copy_to(result)
    elif table is not None:
        table.to_csv(result)
    if table is not None:
        files.append(result)
    with atomic_write(folder / "metrics.json") as fh:
        fh.write(json.dumps(run.metrics if metrics is None else metrics, indent=2) + "\n")
    files.append(folder / "metrics.json")
    if table is not None and len(table) > 1:
        files += plot_run(result, folder, fmt=fmt)
    return files


def folder_record(run: ScenarioRun, command: str = "run_scenario") -> dict:
    """What ran, for the ``status.json`` of its folder: the scenario, controller, seed, samples and command."""
    return {"command": command, "scenario": run.scenario.name, "controller": run.variant, "seed": run.seed,
            "samples": run.scenario.samples}


def write_outputs(run: ScenarioRun, out: Path, fmt: str = "png", metrics: dict | None = None) -> dict:
    """Write the files of ``run`` into the run folder ``out`` as one transaction
    (:func:`scenarios.cosim.files.run_folder`).

    The files are written into a staging folder inside ``out`` and renamed into
    place together, ``status.json`` written first (``running``) and last (``ok``,
    or ``diverged`` with the run's message).

    Returns
    -------
    dict
        ``result``, ``metrics``, ``figures`` and ``status``: the paths in ``out``.
    """
    with run_folder(out, folder_record(run)) as folder:
        written = write_files(run, folder.stage, metrics, fmt)
        folder.commit("diverged" if run.diverged else "ok", run.message)
    paths = [folder.final(p) for p in written]
    return {"result": folder.out / "result.csv", "metrics": folder.out / "metrics.json",
            "figures": [p for p in paths if p.name not in ("result.csv", "metrics.json")],
            "status": folder.out / STATUS_FILE}
