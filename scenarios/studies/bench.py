"""``hyperstable bench``: what a sample costs, measured side by side in one process.

Costs per sample, each repeated and reported as median (min, max) in us:

1. ``core_step_us``: the Python core's ``HyperstableController.step`` (default
   preset, n = 2);
2. ``native_step_us``: the C step of the native FMU (the same settings), timed in
   C around a closed loop with a first-order plant (``hs_bench.c``);
3. ``fmu_step_us`` and ``native_fmu_step_us``: the controller FMU alone in fmpy
   (``setReal`` of r and y, ``doStep``, ``getReal`` of u), python and native backend;
4. ``closed_loop_us``: the ``paper`` loop in the master (native controller FMU and
   native plant FMU, Gauss-Seidel, recording the plant's inputs and outputs), and
   ``closed_loop_python_us``, the same with the python backend;
5. ``floor_us``: the same master with two pass-through FMUs of the same interfaces,
   recording the same columns: what the master and fmpy cost with no model behind;
6. ``native_loop_us``: the ``paper`` scenario (default controller) in the compiled
   loop of ``--backend native`` (:mod:`controller_fmu.native.loop`: the native
   controller and plant, Gauss-Seidel, every column the master records for the
   controller, 27, into memory), per sample, timed per tenth of the samples as the
   native step is (the fastest tenth, of as many samples as the step's).
7. ``isolated_plant_us`` and ``inprocess_plant_us``: the example plant FMU of a user
   (``Tank2``, 10 sub-steps a sample) alone in the master, in a child process of its
   own (``[plant] isolation = "process"``, the default for a user's FMU) and in the
   master's process: their difference is what the isolation costs a sample.

The repeats interleave the measurements, so that a slow spell of the machine
touches all of them alike.  Then a scaling table of the core step for n = 1, 2, 4,
8, 16, the growth of the resident set over 10^6 core samples and, unless
``--quick``, the speed-up of a 40-run sweep on two Dask workers against the same
runs one after another.  Nothing here is asserted: speed is measured here, never
by timed tests.  ``--write`` records the result in ``docs/bench.json`` and
regenerates the README's performance block from it (a test keeps the two equal).
"""
from __future__ import annotations

import json
import os
import platform
import resource
import sys
import tempfile
import time
from pathlib import Path

import fmpy
import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from controller_fmu.commands import add_command
from controller_fmu.core import ControllerConfig, HyperstableController
from controller_fmu.export import controller_settings, plant_settings
from controller_fmu.fmu.build import build_fmu
from controller_fmu.native.ctypes_controller import bench_step_us, compile_shared, load_library
from controller_fmu.native.export import build_native_fmu
from controller_fmu.native.loop import NativeLoop

from ..cosim.files import atomic_write
from ..cosim.master import Connection, FMUSpec, Master
from ..cosim.recorder import MemoryRecorder
from ..examples.tank2_fmu import build_tank2
from ..scenario.reference import paper_reference
from ..scenario.runner import controller_config
from ..scenario.spec import find
from .sweep import sweep_speedup

__all__ = ["run_bench", "readme_block", "write_results", "add_parser", "BENCH_JSON", "README"]

ROOT = Path(__file__).resolve().parents[2]   # the repository (or the folder the packages are installed in)
#: Where ``--write`` records the last full run, and the README whose block it regenerates.
BENCH_JSON = ROOT / "docs" / "bench.json"
README = ROOT / "README.md"
MARK_BEGIN, MARK_END = "<!-- bench -->", "<!-- /bench -->"


def _rss_mb() -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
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


def _time_core(n: int, samples: int, **settings) -> float:
    ctrl = HyperstableController(ControllerConfig.default(n, **settings))
    R, Y = _inputs(samples + 50, n)
    for k in range(50):                       # warm up (caches, first-sample path)
        ctrl.step(R[k], Y[k])
    t0 = time.perf_counter()
    for k in range(50, samples + 50):
        ctrl.step(R[k], Y[k])
    return (time.perf_counter() - t0) / samples * 1e6


class _FMUAlone:
    """A controller FMU instantiated once in fmpy; each call times ``samples`` steps."""

    def __init__(self, path: Path, workdir: Path):
        md = read_model_description(str(path))
        self.slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path), unzipdir=str(workdir / path.stem)),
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


#: The instance whose variables the loop and the floor record: the plant's inputs u and outputs y,
#: the same columns for both (the controller would record 22 columns, the pass-through 2).
RECORDED = "plant"


def _connections() -> list:
    conns = [Connection("plant", f"y[{i}]", "controller", f"y[{i}]") for i in (1, 2)]
    return conns + [Connection("controller", f"u[{i}]", "plant", f"u[{i}]") for i in (1, 2)]


def _time_master(ctrl_path: Path, plant_path: Path, samples: int) -> float:
    R = paper_reference(samples)
    inputs = {("controller", f"r[{i + 1}]"): R[:, i] for i in range(2)}
    master = Master([FMUSpec("controller", ctrl_path), FMUSpec("plant", plant_path)], _connections(), 1.0)
    master.run(5, inputs, record=RECORDED)   # warm: extraction, loading and imports are not per sample
    master.run(samples, inputs, record=RECORDED)
    return master.loop_seconds / samples * 1e6   # the stepping loop only, not set-up and tear-down


def _time_user_plant(fmu: Path, isolation: str, samples: int) -> float:
    """The ``Tank2`` example alone in the master (10 sub-steps of 0.1 s a sample), ``isolation`` as given."""
    pumps = np.full(samples, 0.5)
    master = Master([FMUSpec("plant", fmu, {"A1": 4.0}, substeps=10, isolation=isolation)], [], 1.0)
    inputs = {("plant", "pump1"): pumps, ("plant", "pump2"): pumps}
    master.run(5, inputs, record="plant")
    master.run(samples, inputs, record="plant")
    return master.loop_seconds / samples * 1e6   # the loop only: not the child's start-up


def _time_native_loop(samples: int) -> float:
    """Per sample of the ``paper`` scenario's stepping loop on ``--backend native``, recording into memory.

    Timed per tenth of the samples (one C call and its recording), the fastest tenth
    counting, as ``hs_bench_step_us`` times the bare step: on a shared machine the others
    include time the process was descheduled.
    """
    block = max(samples // 10, 1)
    sc = find("paper").shortened(samples)
    loop = NativeLoop(controller_config(sc, "default", 0), sc.plant, plant_settings(sc.plant, sc.Ts,
                                                                                    sc.plant_params)["params"], sc.Ts)
    recorder = MemoryRecorder()
    recorder.start(loop.columns)
    marks = [(0, time.perf_counter())]
    if loop.run(sc.reference(0), recorder.record_block, block=block,
                progress=lambda done, _total: marks.append((done, time.perf_counter()))) is not None:
        raise RuntimeError(f"the paper scenario stopped in the native loop: {loop.stop().message}")
    return min((t1 - t0) / (k1 - k0) for (k0, t0), (k1, t1) in zip(marks, marks[1:])) * 1e6


def _fmus(workdir: Path) -> dict:
    """The FMUs measured, exported into ``workdir`` (no cache: the benchmark leaves nothing behind)."""
    ctrl = dict(controller_settings(2, "default", 1.0), kind="controller")
    plant = dict(plant_settings("paper", 1.0), kind="plant")
    pass_c = {"inputs": ["r[1]", "r[2]", "y[1]", "y[2]"], "outputs": ["u[1]", "u[2]"],
              "source": [2, 3], "Ts": 1.0, "description": "pass-through (benchmark floor)"}
    pass_p = {"inputs": ["u[1]", "u[2]"], "outputs": ["y[1]", "y[2]"], "source": [0, 1], "Ts": 1.0,
              "description": "pass-through (benchmark floor)"}
    py, nat = workdir / "python", workdir / "native"
    return {
        "controller_python": build_fmu("controller", ctrl, py, "HyperstableController"),
        "plant_python": build_fmu("plant", plant, py, "Plant_Paper"),
        "controller_native": build_native_fmu("controller", ctrl, nat, "HyperstableController"),
        "plant_native": build_native_fmu("plant", plant, nat, "Plant_Paper"),
        "pass_c": build_native_fmu("passthrough", pass_c, nat, "PassThroughController"),
        "pass_p": build_native_fmu("passthrough", pass_p, nat, "PassThroughPlant"),
        "tank2": build_tank2(workdir / "user" / "Tank2.fmu"),
    }


def _native_step_lib(workdir: Path):
    return load_library(compile_shared(workdir / "libhs_bench.so", extra_sources=("hs_bench.c",)))


def run_bench(quick: bool = False, progress=None, sweep=None) -> dict:
    """Run the benchmark; returns the ``--json`` object.

    ``sweep``: a callable returning the sweep speed-up measurement (a dict), run
    last; None leaves it out.
    """
    repeats = 3 if quick else 7
    core_n, native_n, fmu_n, loop_n = (300, 20_000, 200, 200) if quick else (3000, 200_000, 2000, 2000)
    native_loop_n = native_n       # blocks of a tenth: as long as the native step's
    rss_samples = 20_000 if quick else 1_000_000
    say = progress or (lambda msg: None)
    with tempfile.TemporaryDirectory(prefix="hyperstable_bench_") as tmp:
        tmp = Path(tmp)
        fmus = _fmus(tmp)
        lib = _native_step_lib(tmp)
        alone_py = _FMUAlone(fmus["controller_python"], tmp / "alone_python")
        alone_nat = _FMUAlone(fmus["controller_native"], tmp / "alone_native")
        m = {k: [] for k in ("core_step_us", "native_step_us", "core_step_off_us", "native_step_off_us",
                             "fmu_step_us", "native_fmu_step_us",
                             "closed_loop_us", "closed_loop_python_us", "floor_us", "isolated_plant_us",
                             "inprocess_plant_us", "native_loop_us")}
        try:
            for rep in range(repeats):
                say(f"repeat {rep + 1}/{repeats}")
                m["core_step_us"].append(_time_core(2, core_n))
                m["native_step_us"].append(bench_step_us(lib, 2, native_n))
                # the supervisor's cost (D25), side by side: the same steps with delay_max = 0
                m["core_step_off_us"].append(_time_core(2, core_n, delay_max=0))
                m["native_step_off_us"].append(bench_step_us(lib, 2, native_n, delay_max=0))
                m["fmu_step_us"].append(alone_py.time(fmu_n))
                m["native_fmu_step_us"].append(alone_nat.time(fmu_n))
                m["closed_loop_us"].append(_time_master(fmus["controller_native"], fmus["plant_native"], loop_n))
                m["closed_loop_python_us"].append(_time_master(fmus["controller_python"], fmus["plant_python"],
                                                               loop_n))
                m["floor_us"].append(_time_master(fmus["pass_c"], fmus["pass_p"], loop_n))
                m["isolated_plant_us"].append(_time_user_plant(fmus["tank2"], "process", loop_n))
                m["inprocess_plant_us"].append(_time_user_plant(fmus["tank2"], "none", loop_n))
                m["native_loop_us"].append(_time_native_loop(native_loop_n))
        finally:
            alone_py.close()
            alone_nat.close()
        say("scaling")
        scaling = {str(n): _stats([_time_core(n, max(core_n // 2, 100)) for _ in range(repeats)])
                   for n in (1, 2, 4, 8, 16)}
        say(f"memory over {rss_samples} core samples")
        ctrl = HyperstableController(ControllerConfig.default(2))
        R, Y = _inputs(1000, 2)
        for k in range(1000):
            ctrl.step(R[k], Y[k])
        rss_before = _rss_mb()
        for k in range(rss_samples):
            ctrl.step(R[k % 1000], Y[k % 1000])
        rss_after = _rss_mb()
    out = {key: _stats(v) for key, v in m.items()}
    med = {key: float(np.median(v)) for key, v in m.items()}
    out.update({
        "ratios": {"core_to_native": med["core_step_us"] / med["native_step_us"],
                   "fmu_to_core": med["fmu_step_us"] / med["core_step_us"],
                   "python_fmu_to_native_fmu": med["fmu_step_us"] / med["native_fmu_step_us"],
                   "closed_loop_to_floor": med["closed_loop_us"] / med["floor_us"],
                   "closed_loop_python_to_native": med["closed_loop_python_us"] / med["closed_loop_us"],
                   "native_loop_to_step": med["native_loop_us"] / med["native_step_us"],
                   "closed_loop_to_native_loop": med["closed_loop_us"] / med["native_loop_us"],
                   "core_n16_to_n2": scaling["16"]["median"] / scaling["2"]["median"],
                   "supervisor_core_us": med["core_step_us"] - med["core_step_off_us"],
                   "supervisor_native_us": med["native_step_us"] - med["native_step_off_us"],
                   "isolation_us": med["isolated_plant_us"] - med["inprocess_plant_us"]},
        "scaling": scaling,
        "rss_before_mb": rss_before, "rss_after_mb": rss_after, "rss_samples": rss_samples,
        "rss_growth_mb": rss_after - rss_before,
        "machine": {"cpu": _cpu_model(), "cores": os.cpu_count(), "python": platform.python_version(),
                    "numpy": np.__version__, "fmpy": fmpy.__version__, "platform": platform.platform()},
        "settings": {"repeats": repeats, "samples": {"core": core_n, "native": native_n, "fmu": fmu_n,
                                                      "loop": loop_n, "native_loop": native_loop_n},
                     "preset": "default", "quick": quick},
    })
    if sweep is not None:
        say("sweep on two workers")
        out["sweep"] = sweep()
    return out


_ROWS = (("core_step_us", "1 core step, Python, default preset, n = 2"),
         ("native_step_us", "2 native step, C (timed in C), same settings"),
         ("core_step_off_us", "1b core step with the supervisor off (delay_max = 0)"),
         ("native_step_off_us", "2b native step with the supervisor off (delay_max = 0)"),
         ("fmu_step_us", "3 controller FMU alone in fmpy, python backend (setReal, doStep, getReal)"),
         ("native_fmu_step_us", "4 controller FMU alone in fmpy, native backend"),
         ("closed_loop_us", "5 paper closed loop in the master, native FMUs"),
         ("closed_loop_python_us", "6 paper closed loop in the master, python-backend FMUs"),
         ("floor_us", "7 floor: the master with two pass-through FMUs"),
         ("native_loop_us", "8 paper scenario in the compiled loop (`--backend native`), 27 columns recorded"),
         ("isolated_plant_us", "9 a user's plant FMU (Tank2, 10 sub-steps) alone in the master, in a child process"),
         ("inprocess_plant_us", "10 the same plant FMU in the master's process"))


def readme_block(res: dict) -> str:
    """The README's performance block, from a ``run_bench`` result."""
    mach, r = res["machine"], res["ratios"]

    def cell(st):
        return f"{st['median']:.2f} ({st['min']:.2f}, {st['max']:.2f})"
    lines = [f"`hyperstable bench` on this machine ({mach['cpu']}, {mach['cores']} cores, Python "
             f"{mach['python']}, numpy {mach['numpy']}, fmpy {mach['fmpy']}), medians of "
             f"{res['settings']['repeats']} interleaved repeats:", "",
             "| cost per sample | median (min, max) in us |", "|---|---|"]
    lines += [f"| {label} | {cell(res[key])} |" for key, label in _ROWS if key in res]   # rows recorded
    lines += ["", f"Ratios: (1)/(2) = {r['core_to_native']:.1f} (the native step against the Python core), "
                  f"(3)/(4) = {r['python_fmu_to_native_fmu']:.1f}, (6)/(5) = {r['closed_loop_python_to_native']:.1f}, "
                  f"(5)/(7) = {r['closed_loop_to_floor']:.2f}, (8)/(2) = {r['native_loop_to_step']:.2f} (the "
                  f"compiled loop against the bare step), (5)/(8) = {r['closed_loop_to_native_loop']:.1f}. "
                  + (f"The supervisor (D25, on by default) costs (1) - (1b) = {r['supervisor_core_us']:.1f} us in the "
                     f"core and (2) - (2b) = {r['supervisor_native_us']:.2f} us in the native step. "
                     if "supervisor_core_us" in r else "")
                  + "Core step for n = 1, 2, 4, 8, 16 channels: "
                  + ", ".join(f"{v['median']:.1f}" for v in res["scaling"].values())
                  + f" us (n = 16 is {r['core_n16_to_n2']:.1f}x n = 2). Resident memory: {res['rss_before_mb']:.1f} MB "
                  f"before and {res['rss_after_mb']:.1f} MB after {res['rss_samples']:.0e} core samples "
                  f"(growth {res['rss_growth_mb']:.1f} MB)."]
    if "isolation_us" in r:
        lines[-1] += (f" Process isolation of a user's plant FMU: (9) - (10) = {r['isolation_us']:.1f} us a sample "
                      f"(one round trip to the child process per sample, the sub-steps inside it).")
    sw = res.get("sweep")
    if sw:
        lines += ["", sweep_sentence(sw)]
    lines += ["", "Command: `hyperstable bench --write` (this block and `docs/bench.json`); `--json` prints the "
                  "machine-readable object. Medians move by a few percent between runs."]
    return "\n".join(lines)


def sweep_sentence(sw: dict) -> str:
    """One sentence on the sweep measurement of :func:`scenarios.studies.sweep.sweep_speedup`."""
    return (f"Sweep: {sw['runs']} runs of the `{sw['scenario']}` scenario ({sw['samples']} samples each, native "
            f"FMUs) on {sw['workers']} local Dask workers took {sw['sweep_s']:.1f} s, starting and stopping the "
            f"cluster included ({sw['cluster_start_s']:.1f} s to start one), against {sw['serial_s']:.1f} s one "
            f"after another: ratio {sw['ratio']:.2f}; every run's metrics equal: {sw['metrics_equal']}.")


def write_results(res: dict, readme: Path = README, record: Path = BENCH_JSON) -> None:
    """Record ``res`` in ``record`` and regenerate the block of ``readme`` between the markers."""
    text = readme.read_text()
    if MARK_BEGIN not in text or MARK_END not in text:
        raise ValueError(f"{readme}: no {MARK_BEGIN} ... {MARK_END} block to regenerate")
    head, rest = text.split(MARK_BEGIN, 1)
    _, tail = rest.split(MARK_END, 1)
    with atomic_write(record) as fh:
        fh.write(json.dumps(res, indent=2) + "\n")
    with atomic_write(readme) as fh:
        fh.write(f"{head}{MARK_BEGIN}\n{readme_block(res)}\n{MARK_END}{tail}")


def _table(res: dict) -> str:
    width = max(len(label) for _, label in _ROWS)
    lines = [f"{'cost per sample (us)':<{width}} {'median':>9} {'min':>9} {'max':>9}"]
    lines += [f"{label:<{width}} {res[key]['median']:9.2f} {res[key]['min']:9.2f} {res[key]['max']:9.2f}"
              for key, label in _ROWS]
    lines += ["", "ratios: " + ", ".join(f"{k} = {v:.2f}" for k, v in res["ratios"].items()),
              "core step by channels (us):  " + "  ".join(f"n={k}: {v['median']:.1f}"
                                                         for k, v in res["scaling"].items()),
              f"RSS {res['rss_before_mb']:.1f} MB -> {res['rss_after_mb']:.1f} MB over {res['rss_samples']} core "
              f"samples (growth {res['rss_growth_mb']:+.2f} MB)"]
    if res.get("sweep"):
        lines.append(sweep_sentence(res["sweep"]))
    m = res["machine"]
    lines.append(f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, numpy {m['numpy']}")
    return "\n".join(lines)


def add_parser(sub) -> None:
    p = add_command(sub, "bench", _execute,
                    "measure the cost per sample (core, native step, FMUs, closed loop, floor)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quick", action="store_true", help="fewer repeats and samples, no sweep (a smoke run)")
    p.add_argument("--write", action="store_true",
                   help="record the result in docs/bench.json and regenerate the README's performance block")


def _execute(args) -> int:
    """Measure the cost per sample of the Python core, the native C step, the controller FMU of
    each backend in fmpy, the paper loop in the master and the master's own floor, side by side;
    medians of interleaved repeats."""
    if args.write and args.quick:
        raise ValueError("--write records a full run: leave out --quick")
    res = run_bench(args.quick, progress=None if args.json else (lambda m: print(m, file=sys.stderr)),
                    sweep=None if args.quick else _sweep_measurement)
    print(json.dumps(res, indent=2) if args.json else _table(res))
    if args.write:
        write_results(res)
        print(f"wrote {BENCH_JSON} and the performance block of {README}", file=sys.stderr)
    return 0


#: Samples of each run of the sweep measurement: a run of about 1.5 s with native FMUs, so that the
#: measurement is of the runs rather than of starting the cluster (3 to 6 s here).
SWEEP_SAMPLES = 60_000


def _sweep_measurement() -> dict:
    return sweep_speedup(runs=40, workers=2, samples=SWEEP_SAMPLES)
