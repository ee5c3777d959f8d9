"""``hyperstable loop``: the closed loop on the paper plant, in process or compiled, with metrics."""
from __future__ import annotations

import json
from dataclasses import asdict

import numpy as np

import plants
from controller_fmu.commands import add_command
from controller_fmu.core import PRESETS, ControllerConfig, HyperstableController
from controller_fmu.native.loop import NativeLoop

from ..analysis.metrics import channel_metrics
from ..cosim.loop import run_loop
from ..cosim.recorder import MemoryRecorder
from ..scenario.reference import paper_reference
from .cli import count

BACKENDS = ("inprocess", "native")


def add_parser(sub) -> None:
    p = add_command(sub, "loop", execute, "run the paper loop without FMUs (in process or compiled) and print metrics")
    p.add_argument("--preset", choices=PRESETS, default="default", help="controller preset (default: default)")
    p.add_argument("--samples", type=count(2), default=5000, help="samples to run (default 5000)")
    p.add_argument("--seeds", type=count(1), default=1, help="run seeds 0 .. N-1 and report each (default 1)")
    p.add_argument("--window-start", type=count(0), default=None,
                   help="first row of the evaluation window (default: half the samples)")
    p.add_argument("--backend", choices=BACKENDS, default="inprocess",
                   help="inprocess: the Python core and plant model (default); native: the native FMUs' C "
                        "controller and plant in one compiled loop")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")


def _native(cfg: ControllerConfig, R):
    """The paper loop compiled (:class:`~controller_fmu.native.loop.NativeLoop`): the table and the stop."""
    loop = NativeLoop(cfg, "paper", asdict(plants.create("paper").params), 1.0)
    recorder = MemoryRecorder()
    recorder.start(loop.columns)
    stop = loop.run(R, recorder.record_block)
    res = recorder.finish()
    res.diverged, res.message = stop is not None, "" if stop is None else stop.message
    return res


def evaluate(preset: str, samples: int, seed: int, first: int, backend: str = "inprocess") -> dict:
    """One run of the paper loop on ``backend``; its per-channel metrics over ``[first, samples)``."""
    cfg = ControllerConfig.preset(preset, 2, seed=seed)
    R = paper_reference(samples)
    res = _native(cfg, R) if backend == "native" else run_loop(HyperstableController(cfg), plants.create("paper"), R)
    out = {"preset": preset, "seed": seed, "samples": samples, "window": [first, samples], "backend": backend,
           "diverged": res.diverged, "message": res.message}
    if not res.diverged:
        out["channels"] = channel_metrics(res.channels("r"), res.channels("y"), (first, samples),
                                          bedding_in=first)
    return out


def execute(args) -> int:
    """Closed loop of the core controller and the paper plant, in one process, with the paper
    reference."""
    if args.samples < 2:
        raise ValueError(f"--samples = {args.samples}: allowed: at least 2")
    first = args.samples // 2 if args.window_start is None else args.window_start
    if not 0 <= first < args.samples:
        raise ValueError(f"--window-start = {first}: allowed: 0 .. {args.samples - 1}")
    runs = [evaluate(args.preset, args.samples, s, first, args.backend) for s in range(args.seeds)]
    if args.json:
        print(json.dumps(runs, indent=2))
    else:
        print(f"paper loop ({args.backend}), preset {args.preset}, {args.samples} samples, "
              f"window [{first}, {args.samples}) -- rms(e)/floor (1.0 is the one-step limit)")
        print(f"{'seed':>4}  {'ch1':>8}  {'ch2':>8}")
        for r in runs:
            if r["diverged"]:
                print(f"{r['seed']:>4}  diverged: {r['message']}")
            else:
                c = r["channels"]
                print(f"{r['seed']:>4}  {c[0]['ratio_to_floor']:8.4f}  {c[1]['ratio_to_floor']:8.4f}")
        ok = [r for r in runs if not r["diverged"]]
        if ok:
            worst = np.max([[c["ratio_to_floor"] for c in r["channels"]] for r in ok], axis=0)
            print(f"{'max':>4}  {worst[0]:8.4f}  {worst[1]:8.4f}")
    return 1 if any(r["diverged"] for r in runs) else 0
