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
    The discrete PI baseline with the scenario's ``[baseline]`` gains.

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

import numpy as np

from .loop import ResultTable, run_loop
from .master import Connection, FMUSpec, Master, MasterError
from .metrics import channel_metrics
from .spec import Scenario

__all__ = ["VARIANTS", "run_scenario", "scenario_metrics", "write_outputs", "ScenarioRun", "controller_config",
           "loop_connections", "plant_spec"]

VARIANTS = ("default", "paper", "no-network", "pi")
NO_NETWORK = {"weight_init": 0.0, "eta": 0.0, "rho": 0.0}


class ScenarioRun:
    """A finished run: the result table, its metrics and how it ended."""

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
    from controller_fmu.core import ControllerConfig
    preset = "paper" if variant == "paper" else ("default" if variant in ("default", "no-network") else sc.preset)
    overrides = dict(sc.overrides, seed=seed)
    if sc.master == "jacobi":
        # a Jacobi master gives the plant u(t-1): two samples from u to y (see scenarios.system)
        overrides.setdefault("input_delay", 2)
    if variant == "no-network":
        overrides.update(NO_NETWORK)
    return ControllerConfig.preset(preset, sc.n, **overrides)


def _fmus(sc: Scenario, variant: str, seed: int):
    from controller_fmu.export import controller_settings, pi_settings, plant_identifier, plant_settings
    from controller_fmu.fmu.build import cached_fmu
    if variant == "pi":
        cfg = controller_config(sc, "default", seed)
        ctrl = cached_fmu("pi", pi_settings(sc.n, sc.baseline["kp"], sc.baseline["ki"], list(cfg.u_min),
                                            list(cfg.u_max), sc.Ts), "DiscretePI")
    else:
        cfg = controller_config(sc, variant, seed)
        settings = controller_settings(sc.n, "default", sc.Ts)
        settings["config"] = cfg.to_dict()
        settings["preset"] = variant
        ctrl = cached_fmu("controller", settings, "HyperstableController")
    if sc.plant_fmu is not None:
        return ctrl, sc.plant_fmu.path
    plant = cached_fmu("plant", plant_settings(sc.plant, sc.Ts, sc.plant_params), plant_identifier(sc.plant))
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
                 progress: bool = False) -> ScenarioRun:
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

    Returns
    -------
    ScenarioRun
        ``diverged`` is True when the plant left its domain or an FMU refused a
        step; the table then holds the rows up to that point.
    """
    if variant not in VARIANTS:
        raise ValueError(f"controller = {variant!r}; allowed: {', '.join(VARIANTS)}")
    R = sc.reference(seed)
    if backend == "inprocess":
        import plants
        if sc.plant_fmu is not None:
            raise ValueError(f"backend = 'inprocess': the plant of scenario {sc.name!r} is an FMU "
                             f"(plant.fmu = {sc.plant!r}); it runs with backend 'fmu' only")
        from controller_fmu.core import HyperstableController
        from controller_fmu.core.pi import DiscretePI
        if variant == "pi":
            cfg = controller_config(sc, "default", seed)
            ctrl = DiscretePI(sc.baseline["kp"], sc.baseline["ki"], cfg.u_min, cfg.u_max)
        else:
            ctrl = HyperstableController(controller_config(sc, variant, seed))
        table = run_loop(ctrl, plants.create(sc.plant, **sc.plant_params), R, Ts=sc.Ts)
        return ScenarioRun(sc, variant, seed, table, table.diverged, table.message)
    if backend != "fmu":
        raise ValueError(f"backend = {backend!r}; allowed: fmu, inprocess")
    ctrl_path, plant_path = _fmus(sc, variant, seed)
    master = Master([FMUSpec("controller", ctrl_path), plant_spec(sc, plant_path)], loop_connections(sc),
                    sc.Ts, sc.master)
    inputs = {("controller", f"r[{i + 1}]"): R[:, i] for i in range(sc.n)}
    cb = _progress(f"{sc.name}/{variant}") if progress else None
    try:
        table = master.run(sc.samples, inputs, record="controller", progress=cb)
        return ScenarioRun(sc, variant, seed, table, False)
    except MasterError as exc:
        return ScenarioRun(sc, variant, seed, exc.partial, True, str(exc))


def scenario_metrics(run: ScenarioRun) -> dict:
    """The ``metrics.json`` content of a run."""
    sc, table = run.scenario, run.table
    first, end = sc.window
    out = {"scenario": sc.name, "controller": run.variant, "seed": run.seed, "samples": sc.samples,
           "window": [first, end], "diverged": bool(run.diverged), "message": run.message,
           "step_like": sc.step_like, "channels": []}
    if run.diverged or table is None or len(table) < end:
        return out
    metrics = channel_metrics(table.channels("r"), table.channels("y"), (first, end), bedding_in=first)
    out["channels"] = [{k: (None if not np.isfinite(v) else v) for k, v in m.items()} for m in metrics]
    return out


def write_outputs(run: ScenarioRun, out: Path) -> dict:
    """Write ``result.csv``, ``metrics.json`` and the figures into ``out``."""
    from .plots import plot_run
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if run.table is not None:
        run.table.to_csv(out / "result.csv")
    (out / "metrics.json").write_text(json.dumps(run.metrics, indent=2) + "\n")
    figures = plot_run(out / "result.csv", out, title=f"{run.scenario.name} ({run.variant})",
                       window=run.scenario.window) if run.table is not None and len(run.table) else []
    return {"result": out / "result.csv", "metrics": out / "metrics.json", "figures": figures}
