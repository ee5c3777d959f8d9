"""``hyperstable bench``: what a sample costs, measured side by side in one process.

Four costs per sample, each repeated and reported as median (min, max) in us:

1. ``core_step_us``: ``HyperstableController.step`` (default preset, n = 2);
2. ``fmu_step_us``: the controller FMU alone in fmpy (``setReal`` of r and y,
   ``doStep``, ``getReal`` of u);
3. ``closed_loop_us``: the ``paper`` loop in the master (controller FMU + plant
   FMU, Gauss-Seidel, recording the controller's variables);
4. ``floor_us``: the same master with two pass-through FMUs of the same
   interfaces: what the master and fmpy cost with no model behind them.

The repeats interleave the four measurements, so that a slow spell of the
machine touches all of them alike.  Then a scaling table of the core step for
n = 1, 2, 4, 8, 16 and the growth of the resident set over 10^6 core samples.
Nothing here is asserted: the test suite only checks the structure of the
output (speed is measured here, never by timed tests).
"""
from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

import numpy as np

__all__ = ["run_bench", "add_parser"]


def _rss_mb() -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _stats(values) -> dict:
    v = np.asarray(values, dtype=float)
    return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max())}


def _inputs(samples: int, n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.2, 1.0, (samples, n)), rng.uniform(-0.2, 1.2, (samples, n))


def _time_core(n: int, samples: int) -> float:
    from controller_fmu.core import ControllerConfig, HyperstableController
    ctrl = HyperstableController(ControllerConfig.default(n))
    R, Y = _inputs(samples + 50, n)
    for k in range(50):                       # warm up (caches, first-sample path)
        ctrl.step(R[k], Y[k])
    t0 = time.perf_counter()
    for k in range(50, samples + 50):
        ctrl.step(R[k], Y[k])
    return (time.perf_counter() - t0) / samples * 1e6


class _FMUAlone:
    """The controller FMU instantiated once in fmpy; each call times ``samples`` steps."""

    def __init__(self, path: Path, workdir: Path):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        md = read_model_description(str(path))
        self.slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path), unzipdir=str(workdir / "alone")),
                               modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
        self.slave.instantiate()
        self.slave.setupExperiment(startTime=0.0)
        self.slave.enterInitializationMode()
        self.slave.exitInitializationMode()
        vr = {v.name: v.valueReference for v in md.modelVariables}
        self.vin = [vr[n] for n in ("r[1]", "r[2]", "y[1]", "y[2]")]
        self.vout = [vr["u[1]"], vr["u[2]"]]
        self.t = 0.0

    def time(self, samples: int) -> float:
        R, Y = _inputs(samples, 2, seed=int(self.t) % 1000)
        vals = np.hstack([R, Y]).tolist()
        s, vin, vout = self.slave, self.vin, self.vout
        t = self.t
        t0 = time.perf_counter()
        for k in range(samples):
            s.setReal(vin, vals[k])
            s.doStep(t, 1.0)
            s.getReal(vout)
            t += 1.0
        self.t = t
        return (time.perf_counter() - t0) / samples * 1e6

    def close(self) -> None:
        self.slave.terminate()
        self.slave.freeInstance()


def _time_master(ctrl_path: Path, plant_path: Path, samples: int, names) -> float:
    from .master import Connection, FMUSpec, Master
    (cy, cu), (py, pu) = names
    conns = [Connection("plant", f"{py}[{i}]", "controller", f"{cy}[{i}]") for i in (1, 2)]
    conns += [Connection("controller", f"{cu}[{i}]", "plant", f"{pu}[{i}]") for i in (1, 2)]
    from .reference import paper_reference
    R = paper_reference(samples)
    inputs = {("controller", f"r[{i + 1}]"): R[:, i] for i in range(2)}
    master = Master([FMUSpec("controller", ctrl_path), FMUSpec("plant", plant_path)], conns, 1.0)
    master.run(5, inputs, record="controller")   # warm: extraction, loading and imports are not per sample
    master.run(samples, inputs, record="controller")
    return master.loop_seconds / samples * 1e6   # the stepping loop only, not set-up and tear-down


def _fmus(workdir: Path) -> dict:
    from controller_fmu.export import controller_settings, plant_identifier, plant_settings
    from controller_fmu.fmu.build import cached_fmu
    passthrough_c = {"inputs": ["r[1]", "r[2]", "y[1]", "y[2]"], "outputs": ["u[1]", "u[2]"],
                     "source": [2, 3], "Ts": 1.0, "description": "pass-through (benchmark floor)"}
    passthrough_p = {"inputs": ["u[1]", "u[2]"], "outputs": ["y[1]", "y[2]"], "source": [0, 1], "Ts": 1.0,
                     "description": "pass-through (benchmark floor)"}
    return {
        "controller": cached_fmu("controller", controller_settings(2, "default", 1.0), "HyperstableController"),
        "plant": cached_fmu("plant", plant_settings("paper", 1.0), plant_identifier("paper")),
        "pass_c": cached_fmu("passthrough", passthrough_c, "PassThroughController"),
        "pass_p": cached_fmu("passthrough", passthrough_p, "PassThroughPlant"),
    }


def run_bench(quick: bool = False, progress=None) -> dict:
    """Run the benchmark; returns the ``--json`` object."""
    import tempfile
    repeats = 3 if quick else 7
    core_n, fmu_n, loop_n = (300, 200, 200) if quick else (3000, 2000, 2000)
    rss_samples = 20_000 if quick else 1_000_000
    say = progress or (lambda msg: None)
    with tempfile.TemporaryDirectory(prefix="hyperstable_bench_") as tmp:
        tmp = Path(tmp)
        fmus = _fmus(tmp)
        alone = _FMUAlone(fmus["controller"], tmp)
        core, fmu, loop, floor = [], [], [], []
        try:
            for rep in range(repeats):
                say(f"repeat {rep + 1}/{repeats}")
                core.append(_time_core(2, core_n))
                fmu.append(alone.time(fmu_n))
                loop.append(_time_master(fmus["controller"], fmus["plant"], loop_n, (("y", "u"), ("y", "u"))))
                floor.append(_time_master(fmus["pass_c"], fmus["pass_p"], loop_n, (("y", "u"), ("y", "u"))))
        finally:
            alone.close()
        say("scaling")
        scaling = {}
        for n in (1, 2, 4, 8, 16):
            scaling[str(n)] = _stats([_time_core(n, max(core_n // 2, 100)) for _ in range(repeats)])
        say(f"memory over {rss_samples} core samples")
        from controller_fmu.core import ControllerConfig, HyperstableController
        ctrl = HyperstableController(ControllerConfig.default(2))
        R, Y = _inputs(1000, 2)
        for k in range(1000):
            ctrl.step(R[k], Y[k])
        rss_before = _rss_mb()
        for k in range(rss_samples):
            ctrl.step(R[k % 1000], Y[k % 1000])
        rss_after = _rss_mb()
    import fmpy
    out = {
        "core_step_us": _stats(core), "fmu_step_us": _stats(fmu),
        "closed_loop_us": _stats(loop), "floor_us": _stats(floor),
        "ratios": {"closed_loop_to_floor": float(np.median(loop) / np.median(floor)),
                   "fmu_to_core": float(np.median(fmu) / np.median(core)),
                   "core_n16_to_n2": scaling["16"]["median"] / scaling["2"]["median"]},
        "scaling": scaling,
        "rss_before_mb": rss_before, "rss_after_mb": rss_after, "rss_samples": rss_samples,
        "rss_growth_mb": rss_after - rss_before,
        "machine": {"cpu": _cpu_model(), "cores": os.cpu_count(), "python": platform.python_version(),
                    "numpy": np.__version__, "fmpy": fmpy.__version__, "platform": platform.platform()},
        "settings": {"repeats": repeats, "samples": {"core": core_n, "fmu": fmu_n, "loop": loop_n},
                     "preset": "default", "quick": quick},
    }
    return out


def _table(res: dict) -> str:
    def row(label, st):
        return f"{label:<44} {st['median']:9.1f} {st['min']:9.1f} {st['max']:9.1f}"
    lines = [f"{'cost per sample (us)':<44} {'median':>9} {'min':>9} {'max':>9}",
             row("1 core step (default preset, n = 2)", res["core_step_us"]),
             row("2 controller FMU alone in fmpy", res["fmu_step_us"]),
             row("3 paper closed loop in the master", res["closed_loop_us"]),
             row("4 floor: master with pass-through FMUs", res["floor_us"]),
             "",
             f"ratio (3)/(4) = {res['ratios']['closed_loop_to_floor']:.2f}   "
             f"(2)/(1) = {res['ratios']['fmu_to_core']:.2f}   "
             f"core n=16 / n=2 = {res['ratios']['core_n16_to_n2']:.2f}",
             "",
             "core step by channels (us):  " + "  ".join(f"n={k}: {v['median']:.1f}" for k, v in res["scaling"].items()),
             f"RSS {res['rss_before_mb']:.1f} MB -> {res['rss_after_mb']:.1f} MB over {res['rss_samples']} core "
             f"samples (growth {res['rss_growth_mb']:+.2f} MB)",
             f"machine: {res['machine']['cpu']}, {res['machine']['cores']} cores, Python {res['machine']['python']}, "
             f"numpy {res['machine']['numpy']}"]
    return "\n".join(lines)


def add_parser(sub) -> None:
    p = sub.add_parser("bench", help="measure the cost per sample (core, FMU, closed loop, floor)",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quick", action="store_true", help="fewer repeats and samples (a smoke run)")
    p.set_defaults(execute=_execute)


def _execute(args) -> int:
    import sys
    res = run_bench(args.quick, progress=None if args.json else (lambda m: print(m, file=sys.stderr)))
    print(json.dumps(res, indent=2) if args.json else _table(res))
    return 0
