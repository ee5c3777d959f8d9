"""Long runs (issue 21, item 4): do the gains and estimates settle over 10^6 samples?

``python -m scenarios.studies.longrun drift`` runs a scenario (the paper scenario, a zoo
scenario of ``scenarios/zoo/``, or every one of them) for ``--samples`` samples (default
10^6) on the compiled loop (:class:`controller_fmu.native.loop.NativeLoop`: the native
FMUs' C controller and C plant, Gauss-Seidel), the default preset with ``--set NAME=VALUE``
overrides (e.g. ``--set leakage=1e-4``), seed ``--seed``.  The scenario's reference is
extended over the horizon: analytic references (square, sine, step, random steps) are
generated for the whole run (so periodic ones continue with their period), a CSV reference
(the ramp) is repeated.  Per tracked value (``k1 .. k4``, ``kp``, ``a_hat``, ``b_hat``,
``f0_hat`` from the recorded outputs, the integral ``z`` of D21 read from the controller's
state every :data:`CHUNK` samples), per channel (the printed line: the worst), it reports:

* ``max``: ``max |value|`` over the run;
* ``drift``: ``|mean over the last 10 % - mean over 40-50 %|`` of the run;
* ``wander``: ``max - min`` over the last half of the means over 1 % of the run (``trace``, stored);
* ``swing``: ``max - min`` over the last half (what the value sweeps, drift or not);

and for the loop: ``max |y|``, ``max |u|``, the share of samples at the output limits over
the last half, ``rms(e)`` over 40-50 % and over the last 10 %, and whether the loop stopped.

``python -m scenarios.studies.longrun quality`` measures what a setting costs in control
quality: the paper loop's worst ratio to the floor over seeds 0..19 (``hyperstable loop
--seeds 20``'s figure, here on the native loop) and the zoo's figures (10 seeds,
:func:`scenarios.studies.zoo.run_metrics`, judged by :func:`scenarios.studies.zoo.verdict`
against the tuned PI's runs stored in ``scenarios/zoo/results.json``).

``python -m scenarios.studies.longrun table FILE=LABEL ...`` prints the markdown tables of
``docs/longrun-study.md`` from ``drift --json`` files (drift in loop units, :func:`loop_units`)
or, with ``--quality``, from ``quality --json`` files.

Deterministic: the network's initial weights follow ``--seed``, the noisy plant's noise too.
"""
from __future__ import annotations

import argparse
import ctypes
import json
import math
import sys
import time
from dataclasses import asdict

import numpy as np

from controller_fmu.assignments import parse_setting
from controller_fmu.core import ControllerConfig
from controller_fmu.native.ctypes_controller import config_to_c
from controller_fmu.native.loop import HsLoopSetup, NativeLoop

from ..analysis.metrics import channel_metrics
from ..scenario.reference import paper_reference
from ..scenario.spec import Scenario, find
from . import zoo
from .pi_tuning import make_plant, output_limits

__all__ = ["CHUNK", "TRACE", "TRACKED", "GAINS", "ESTIMATES", "long_reference", "run_long", "worst", "trend",
           "loop_units", "table", "paper_quality", "zoo_quality", "quality_table"]

#: Samples per call of the C loop; statistics are kept per chunk (and z read once a chunk).
CHUNK = 200
#: Points of the stored trace of each value (means over 1 % of the run each).
TRACE = 100
#: The recorded outputs followed, then the integral of D21 (from the state).
TRACKED = ("k1", "k2", "k3", "k4", "kp", "a_hat", "b_hat", "f0_hat", "z")


def long_reference(sc: Scenario, samples: int, seed: int = 0) -> np.ndarray:
    """``(samples, n)``: the scenario's references over ``samples`` (CSV references repeated)."""
    cols = []
    for ref in sc.references:
        if ref.kind == "csv":
            base = ref.generate(sc.samples, seed, sc.data_folder)
            cols.append(np.resize(base, samples))
        else:
            cols.append(ref.generate(samples, seed, sc.data_folder))
    return np.stack(cols, axis=1)


def _state_reader(loop: NativeLoop, cfg: ControllerConfig, key: str):
    """A function returning the controller's state array ``key`` (a copy) inside the loop's block."""
    lib = loop.lib
    lib.hs_controller_size.restype, lib.hs_controller_size.argtypes = ctypes.c_size_t, [ctypes.c_void_p]
    fn = lib.hs_controller_state_array
    fn.restype = ctypes.POINTER(ctypes.c_double)
    fn.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.POINTER(ctypes.c_size_t)]
    # hs_loop_block (hs_loop.c): tag, the setup, the plant's pointer, then ctrl_at, ctrl_size
    at = 8 + ctypes.sizeof(HsLoopSetup) + 8
    at += (-at) % 8
    base = ctypes.addressof(loop._mem)
    ctrl_at, ctrl_size = (ctypes.c_size_t * 2).from_address(base + at)
    want = lib.hs_controller_size(ctypes.byref(config_to_c(cfg)))
    if ctrl_size != want:
        raise RuntimeError(f"loop block layout not as expected (controller size {ctrl_size}, expected {want})")
    count = ctypes.c_size_t()
    ptr = fn(ctypes.c_void_p(base + ctrl_at), key.encode(), ctypes.byref(count))
    if not ptr:
        raise RuntimeError(f"no state array {key!r}")
    return lambda: np.ctypeslib.as_array(ptr, shape=(count.value,)).copy()


def run_long(sc: Scenario, samples: int = 1_000_000, overrides: dict | None = None, seed: int = 0) -> dict:
    """One long run of the default preset (with ``overrides``) on ``sc``; the figures (see the module).

    ``samples`` is at least ``TRACE * CHUNK`` (one chunk per point of the trace)."""
    if samples < TRACE * CHUNK:
        raise ValueError(f"samples = {samples}: allowed: at least {TRACE * CHUNK} (TRACE * CHUNK)")
    cfg = ControllerConfig.preset("default", sc.n, **dict(sc.overrides, seed=seed, **(overrides or {})))
    loop = NativeLoop(cfg, sc.plant, asdict(make_plant(sc, seed).params), sc.Ts, sc.master)
    n = sc.n
    col = {name: 1 + i for i, name in enumerate(loop.columns)}
    idx = {key: [col[f"{key}[{i + 1}]"] for i in range(n)] for key in TRACKED[:-1]}
    idx["u"] = [col[f"u[{i + 1}]"] for i in range(n)]
    idx["y"] = [col[f"y[{i + 1}]"] for i in range(n)]
    idx["e"] = [col[f"e[{i + 1}]"] for i in range(n)]
    read_z = _state_reader(loop, cfg, "z")
    lo, hi = (np.asarray(v, dtype=float) for v in output_limits(sc))
    tol = 1e-9 * (hi - lo)
    R = long_reference(sc, samples, seed)
    chunks = math.ceil(samples / CHUNK)
    keys = TRACKED[:-1]
    mean = {k: np.full((chunks, n), np.nan) for k in TRACKED}
    mn = {k: np.full((chunks, n), np.nan) for k in TRACKED}
    mx = {k: np.full((chunks, n), np.nan) for k in TRACKED}
    ymax, umax = np.zeros(chunks), np.zeros(chunks)
    e2, at_lim, cnt = np.zeros((chunks, n)), np.zeros((chunks, n)), np.zeros(chunks)
    state = {"c": 0}

    def record(rows):
        c = state["c"]
        for k in keys:
            v = rows[:, idx[k]]
            mean[k][c], mn[k][c], mx[k][c] = v.mean(axis=0), v.min(axis=0), v.max(axis=0)
        z = read_z()
        mean["z"][c] = mn["z"][c] = mx["z"][c] = z
        u, y, e = rows[:, idx["u"]], rows[:, idx["y"]], rows[:, idx["e"]]
        ymax[c], umax[c] = np.abs(y).max(), np.abs(u).max()
        e2[c] = (e ** 2).sum(axis=0)
        at_lim[c] = ((u <= lo + tol) | (u >= hi - tol)).sum(axis=0)
        cnt[c] = len(rows)
        state["c"] = c + 1

    start = time.perf_counter()
    stop = loop.run(R, record, block=CHUNK)
    seconds = time.perf_counter() - start
    done = loop.samples
    out = {"scenario": sc.name, "samples": samples, "seed": seed, "overrides": dict(overrides or {}),
           "stopped": None if stop is None else stop.message, "samples_run": int(done),
           "seconds": round(seconds, 2)}
    if stop is not None or not np.all(np.isfinite(ymax[:state["c"]])):
        out["diverged"] = True
        return out
    out["diverged"] = False
    # windows in chunks (CHUNK divides the usual horizons; else the nearest chunk boundaries)
    w = lambda f: int(round(f * chunks))
    A, B, H = slice(w(0.4), w(0.5)), slice(w(0.9), chunks), slice(w(0.5), chunks)
    gains = {}
    for k in TRACKED:
        m_a, m_b = np.nanmean(mean[k][A], axis=0), np.nanmean(mean[k][B], axis=0)
        trace = np.array([np.nanmean(mean[k][w(j / TRACE):w((j + 1) / TRACE)], axis=0) for j in range(TRACE)])
        half = trace[TRACE // 2:]
        per = {"max": np.nanmax(np.maximum(np.abs(mn[k]), np.abs(mx[k])), axis=0),
               "drift": np.abs(m_b - m_a),
               "wander": half.max(axis=0) - half.min(axis=0),
               "swing": np.nanmax(mx[k][H], axis=0) - np.nanmin(mn[k][H], axis=0),
               "mean_40_50": m_a, "mean_last10": m_b, "trace": trace.T}
        gains[k] = {name: np.round(vals, 6).tolist() for name, vals in per.items()}
    out["gains"] = gains
    rms = lambda s: [float(v) for v in np.sqrt(e2[s].sum(axis=0) / cnt[s].sum())]
    out["loop"] = {"max_abs_y": float(ymax.max()), "max_abs_u": float(umax.max()),
                   "limit_share_last_half": float((at_lim[H].sum(axis=0) / cnt[H].sum()).max()),
                   "rms_e_40_50": rms(A), "rms_e_last10": rms(B)}
    return out


def worst(res: dict, key: str = "drift") -> tuple:
    """``(value, tracked name, channel)`` of the largest ``key`` over the tracked values."""
    best = (-1.0, "", 0)
    for k, per in res["gains"].items():
        for i, v in enumerate(per[key]):
            if v > best[0]:
                best = (v, k, i + 1)
    return best


#: Tracked values measured in units of ``1 / b_hat`` (their drift times ``|b_hat|`` is in loop units).
PER_B = ("k1", "k2", "k4", "kp", "z")


def trend(trace) -> np.ndarray:
    """Per channel: ``|slope|`` of the least-squares line through the last half of a trace
    (:data:`TRACE` means over 1 % of the run each) times the half's length: how far the value
    moved over the last half, the fluctuations from one 1 % window to the next averaged out."""
    t = np.asarray(trace, dtype=float)[:, TRACE // 2:]
    x = np.arange(t.shape[1], dtype=float)
    x -= x.mean()
    return np.abs((t - t.mean(axis=1, keepdims=True)) @ x / (x @ x)) * t.shape[1]


#: The adaptive gains and the integral (what leakage and the dead zone act on) and the estimates.
GAINS, ESTIMATES = ("k1", "k2", "k3", "k4", "z"), ("kp", "a_hat", "b_hat", "f0_hat")


def loop_units(res: dict, key: str = "drift", keys=TRACKED) -> tuple:
    """``(value, name, channel)``: the largest ``key`` (``drift``, ``wander`` or ``trend``,
    :func:`trend`) in loop units.

    ``k1, k2, k4, kp`` and ``z`` times ``|b_hat|`` (``k1 = -k4 = 1/b``, ``kp = |a|/b`` ideally, so
    ``b k`` is the share of the signal the gain passes on, ``b z`` the integral's part of ``y``);
    ``b_hat`` relative to ``|b_hat|``; ``k3``, ``a_hat``, ``f0_hat`` as they are (``k3`` and
    ``a_hat`` dimensionless, ``f0_hat`` in units of ``y``, bounded by ``f_max``); ``b_hat`` the
    channel's mean over the last 10 %.
    """
    b = np.abs(np.asarray(res["gains"]["b_hat"]["mean_last10"]))
    best = (-1.0, "", 0)
    for k in keys:
        per = res["gains"][k]
        v = trend(per["trace"]) if key == "trend" else np.asarray(per[key])
        if k in PER_B:
            v = v * b
        elif k == "b_hat":
            v = v / b
        i = int(np.argmax(v))
        if v[i] > best[0]:
            best = (float(v[i]), k, i + 1)
    return best


def table(files: list, labels: list) -> str:
    """Markdown: per scenario and run file (one JSON line per run, ``drift --json``): the largest
    drift in loop units (:func:`loop_units`) of the gains (:data:`GAINS`) and of the estimates
    (:data:`ESTIMATES`), each with the value it belongs to, and rms(e) over the last 10 %
    (worst channel); ``L`` marks a run at the output limits over more than 90 % of its last half."""
    runs = []
    for f in files:
        with open(f) as fh:
            runs.append({r["scenario"]: r for r in map(json.loads, fh)})
    lines = ["| scenario | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
    for name in runs[0]:
        cells = []
        for rr in runs:
            r = rr.get(name)
            if r is None:
                cells.append("-")
                continue
            if r["diverged"]:
                cells.append(f"diverged at {r['samples_run']}")
                continue
            text = []
            for keys in (GAINS, ESTIMATES):
                v, k, ch = loop_units(r, "drift", keys)
                text.append(f"{v:.3f} {k if len(r['gains'][k]['max']) == 1 else f'{k}[{ch}]'}")
            lp = r["loop"]
            mark = " L" if lp["limit_share_last_half"] > 0.9 else ""
            cells.append(f"{text[0]} / {text[1]} / {max(lp['rms_e_last10']):.3g}{mark}")
        lines.append(f"| {name.removeprefix('zoo_')} | " + " | ".join(cells) + " |")
    # the summary over the runs not held at the limits (L in the first file)
    held = {n for n, r in runs[0].items() if not r["diverged"] and r["loop"]["limit_share_last_half"] > 0.9}
    for keys, what in ((GAINS, "gains"), (ESTIMATES, "estimates")):
        cells = []
        for rr in runs:
            v = np.array([loop_units(r, "drift", keys)[0] for n, r in rr.items() if n not in held and not r["diverged"]])
            cells.append(f"<= 0.05: {int((v <= 0.05).sum())}, <= 0.1: {int((v <= 0.1).sum())} of {len(v)}; "
                         f"median {np.median(v):.3f}, max {v.max():.3f}")
        lines.append(f"| **{what}** (runs not L) | " + " | ".join(cells) + " |")
    return "\n".join(lines)


# ------------------------------------------------------------------ control quality
def paper_quality(overrides: dict | None = None, seeds: int = 20, samples: int = 5000) -> dict:
    """The paper loop (``hyperstable loop``'s reference and window) over ``seeds`` seeds on the
    native loop: per seed the ratio to the floor of each channel, and the worst."""
    first = samples // 2
    R = paper_reference(samples)
    sc = find("paper")
    ratios = []
    for seed in range(seeds):
        cfg = ControllerConfig.preset("default", 2, seed=seed, **(overrides or {}))
        loop = NativeLoop(cfg, "paper", asdict(make_plant(sc, seed).params), 1.0)
        blocks = []
        stop = loop.run(R, lambda rows: blocks.append(rows.copy()))
        if stop is not None:
            ratios.append([math.inf, math.inf])
            continue
        rows = np.concatenate(blocks)
        r, y = rows[:, 1:3], rows[:, 3:5]
        m = channel_metrics(r, y, (first, samples), bedding_in=first)
        ratios.append([c["ratio_to_floor"] for c in m])
    arr = np.array(ratios)
    return {"ratios": arr.tolist(), "worst": arr.max(axis=0).tolist()}


def zoo_quality(overrides: dict | None = None, seeds: int = 10, names: list | None = None) -> list:
    """Per zoo scenario: the default preset with ``overrides`` on ``seeds`` seeds (native loop),
    with the tuned PI's stored runs of ``scenarios/zoo/results.json``, as ``zoo.evaluate`` returns."""
    stored = {r["scenario"]: r for r in json.loads(zoo.RESULTS.read_text())["results"]}
    out = []
    for sc in zoo.zoo_scenarios():
        if names and sc.name.removeprefix("zoo_") not in names:
            continue
        res = dict(stored[sc.name])
        res["hyperstable"] = [zoo.run_metrics(sc, *zoo.run_controller(sc, "default", s, overrides=overrides))
                              for s in range(seeds)]
        res["tuned_pi"] = res["tuned_pi"][:seeds]
        out.append(res)
    return out


def quality_table(files: list, labels: list) -> str:
    """Markdown: per zoo scenario the worst figure over the seeds of each ``quality --json`` file
    (``zoo.verdict`` not ``ok``: the figure marked ``*``), the tuned PI's worst, and a last row
    with the number of verdicts ``ok``."""
    runs = []
    for f in files:
        with open(f) as fh:
            runs.append({r["scenario"]: r for r in json.load(fh)})
    lines = ["| scenario | figure | " + " | ".join(labels) + " | tuned PI |",
             "|---|---|" + "---|" * (len(labels) + 1)]
    oks = [0] * len(runs)
    for name, first in runs[0].items():
        key = first["figure"]
        cells = []
        for j, rr in enumerate(runs):
            ok = zoo.verdict(rr[name]).startswith("ok")
            oks[j] += ok
            cells.append(f"{zoo._f(zoo._worst(rr[name]['hyperstable'], key))}{'' if ok else ' *'}")
        lines.append(f"| {name.removeprefix('zoo_')} | {key} | " + " | ".join(cells)
                     + f" | {zoo._f(zoo._worst(first['tuned_pi'], key))} |")
    lines.append("| verdicts ok | | " + " | ".join(f"{k} of {len(runs[0])}" for k in oks) + " | |")
    return "\n".join(lines)


# ------------------------------------------------------------------ command line
def _settings(items) -> dict:
    """``--set NAME=VALUE`` items (values read as TOML, as ``hyperstable simulate --set``) as overrides."""
    out = {}
    for item in items:
        _, key, index, value = parse_setting(item)
        if index is not None:
            raise ValueError(f"--set {item!r}: one value for every channel here")
        out[key] = value
    ControllerConfig.preset("default", 1, **out)        # refuses a bad name or value
    return out


def _scenarios(which: str) -> list:
    if which == "all":
        return [find("paper")] + zoo.zoo_scenarios()
    return [find("paper") if w == "paper" else find(str(zoo.ZOO_DIR / f"{w.removeprefix('zoo_')}.toml"))
            for w in which.split(",")]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m scenarios.studies.longrun", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("drift", help="long runs: max, drift and swing of every gain and estimate")
    d.add_argument("--scenarios", default="all", help="'all' (paper and every zoo scenario) or comma-separated names")
    d.add_argument("--samples", type=int, default=1_000_000)
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--set", dest="settings", action="append", default=[], metavar="NAME=VALUE")
    d.add_argument("--json", default=None, help="append one JSON line per run to this file")
    d.add_argument("--detail", action="store_true", help="print every tracked value, not only the worst")
    q = sub.add_parser("quality", help="paper (20 seeds) and zoo (10 seeds) figures with the settings")
    q.add_argument("--set", dest="settings", action="append", default=[], metavar="NAME=VALUE")
    q.add_argument("--only", default=None, help="comma-separated zoo scenarios (without zoo_)")
    q.add_argument("--no-zoo", action="store_true")
    q.add_argument("--json", default=None, help="write the zoo's results (zoo.evaluate's form) to this file")
    t = sub.add_parser("table", help="markdown table of drift runs (drift --json files): FILE=LABEL ...")
    t.add_argument("runs", nargs="+", metavar="FILE=LABEL")
    t.add_argument("--quality", action="store_true", help="the files are quality --json files")
    args = p.parse_args(argv)
    if args.cmd == "table":
        pairs = [r.rpartition("=") for r in args.runs]
        print((quality_table if args.quality else table)([f for f, _, _ in pairs], [lab for _, _, lab in pairs]))
        return 0
    overrides = _settings(args.settings)
    if args.cmd == "drift":
        for sc in _scenarios(args.scenarios):
            res = run_long(sc, args.samples, overrides, args.seed)
            if args.json:
                with open(args.json, "a") as fh:
                    fh.write(json.dumps(res) + "\n")
            if res["diverged"]:
                print(f"{sc.name:32s} DIVERGED after {res['samples_run']} samples: {res['stopped']}", flush=True)
                continue
            v, k, ch = worst(res)
            mxv, mk, mch = worst(res, "max")
            lp = res["loop"]
            print(f"{sc.name:32s} worst drift {v:9.3g} ({k}[{ch}])  max {mxv:9.3g} ({mk}[{mch}])  "
                  f"max|y| {lp['max_abs_y']:8.3g} max|u| {lp['max_abs_u']:6.3g} "
                  f"limits {100 * lp['limit_share_last_half']:5.1f} %  rms(e) "
                  f"{max(lp['rms_e_40_50']):.4g} -> {max(lp['rms_e_last10']):.4g}  ({res['seconds']} s)",
                  flush=True)
            if args.detail:
                for key, per in res["gains"].items():
                    for i in range(sc.n):
                        print(f"    {key + f'[{i + 1}]':10s} max {per['max'][i]:9.4g}  drift {per['drift'][i]:9.3g}  "
                              f"wander {per['wander'][i]:9.3g}  swing {per['swing'][i]:9.3g}  mean 40-50 % {per['mean_40_50'][i]:9.4g}  "
                              f"last 10 % {per['mean_last10'][i]:9.4g}")
        return 0
    pq = paper_quality(overrides)
    print(f"paper, 20 seeds, worst ratio to the floor: ch1 {pq['worst'][0]:.4f}  ch2 {pq['worst'][1]:.4f}", flush=True)
    if args.no_zoo:
        return 0
    results = zoo_quality(overrides, names=args.only.split(",") if args.only else None)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, default=lambda v: None)
    print(zoo.render(results, 10, "native"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
