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

__all__ = ["VARIANTS", "run_scenario", "scenario_metrics", "write_outputs", "ScenarioRun"]

VARIANTS = ("default", "paper", "no-network", "pi")
NO_NETWORK = {"weight_init": 0.0, "eta": 0.0, "rho": 0.0}


class ScenarioRun:
    """A finished run: the result table, its metrics and how it ended."""

    def __init__(self, scenario: Scenario, variant: str, seed: int, table: ResultTable,
                 diverged: bool, message: str = ""):
        self.scenario, self.variant, self.seed = scenario, variant, seed
        self.table, self.diverged, self.message = table, diverged, message
        self.metrics = scenario_metrics(self)


def _controller_config(sc: Scenario, variant: str, seed: int):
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
        cfg = _controller_config(sc, "default", seed)
        ctrl = cached_fmu("pi", pi_settings(sc.n, sc.baseline["kp"], sc.baseline["ki"], list(cfg.u_min),
                                            list(cfg.u_max), sc.Ts), "DiscretePI")
    else:
        cfg = _controller_config(sc, variant, seed)
        settings = controller_settings(sc.n, "default", sc.Ts)
        settings["config"] = cfg.to_dict()
        settings["preset"] = variant
        ctrl = cached_fmu("controller", settings, "HyperstableController")
    plant = cached_fmu("plant", plant_settings(sc.plant, sc.Ts, sc.plant_params), plant_identifier(sc.plant))
    return ctrl, plant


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
        from controller_fmu.core import HyperstableController
        from controller_fmu.core.pi import DiscretePI
        if variant == "pi":
            cfg = _controller_config(sc, "default", seed)
            ctrl = DiscretePI(sc.baseline["kp"], sc.baseline["ki"], cfg.u_min, cfg.u_max)
        else:
            ctrl = HyperstableController(_controller_config(sc, variant, seed))
        table = run_loop(ctrl, plants.create(sc.plant, **sc.plant_params), R, Ts=sc.Ts)
        return ScenarioRun(sc, variant, seed, table, table.diverged, table.message)
    if backend != "fmu":
        raise ValueError(f"backend = {backend!r}; allowed: fmu, inprocess")
    ctrl_path, plant_path = _fmus(sc, variant, seed)
    n = sc.n
    conns = [Connection("plant", f"y[{i}]", "controller", f"y[{i}]") for i in range(1, n + 1)]
    conns += [Connection("controller", f"u[{i}]", "plant", f"u[{i}]") for i in range(1, n + 1)]
    master = Master([FMUSpec("controller", ctrl_path), FMUSpec("plant", plant_path)], conns,
                    sc.Ts, sc.master)
    inputs = {("controller", f"r[{i + 1}]"): R[:, i] for i in range(n)}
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
