"""``hyperstable zoo``: the plant zoo of issue 14, the tuned PI beside the hyperstable controller.

The zoo's scenarios are the files of ``scenarios/zoo/`` (plants of
:data:`plants.ZOO`, each with step-like and sinusoidal references; load one with
``scenarios.scenario.spec.find("scenarios/zoo/<name>.toml")``).  For each scenario the
command tunes the PI on seed 0 (:mod:`scenarios.studies.pi_tuning`), runs both
controllers on seeds ``0 .. N-1``, all on ``--backend`` (default ``native``: the native
FMUs' C controller, PI and plant in one compiled loop,
:mod:`controller_fmu.native.loop`, the rows of the FMU co-simulation; or
``inprocess``: the Python core and plant model) and measures, beside the window's
ratio to the floor:

* over the whole run after the bedding-in (:data:`BEDDING_IN` samples): the share
  of samples at the output limits, and ``max |e|`` on reachable set-points;
* over the whole run: the longest stretch of consecutive samples at the limits;
* on scenarios with unreachable set-points (:data:`UNREACHABLE`): whether ``u``
  sits at the limit in the direction of the set-point while it is out of reach,
  and after how many samples tracking resumes when it is reachable again.

It prints the zoo table of the README (``--check`` compares it with the README's
and fails on a difference) and judges each acceptance line of issue 14.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path

import numpy as np

from controller_fmu.commands import add_command
from controller_fmu.core import ControllerConfig, HyperstableController
from controller_fmu.core.pi import DiscretePI

from ..analysis.metrics import channel_metrics
from ..scenario.reference import ramp
from ..scenario.spec import Scenario, find
from .native_loop import simulate_native
from .pi_tuning import figure_key, make_plant, output_limits, simulate, tune_pi

__all__ = ["ZOO_DIR", "BACKENDS", "BEDDING_IN", "UNREACHABLE", "RECOVERY_SAMPLES", "zoo_scenarios", "run_controller",
           "run_metrics", "limit_mask", "longest_run", "unreachable_metrics"]

ZOO_DIR = Path(__file__).resolve().parents[1] / "zoo"
#: Where the zoo's runs (the PI's tuning too) run; the first is the default.
BACKENDS = ("native", "inprocess")
#: Samples at the start of a run left out of the limit share and of max |e|.
BEDDING_IN = 300
#: Scenarios with set-points out of reach: per channel (0-based) the band of
#: reachable set-points ``(low, high)``.
UNREACHABLE = {
    "zoo_weak_actuator": {0: (-1.0, 1.0)},
    "zoo_paper_unreachable": {0: (-10.0, 10.0)},
    "zoo_paper_unreachable_start": {0: (-10.0, 10.0), 1: (-10.0, 10.0)},
    "zoo_narendra_unreachable": {0: (-10.0, 10.0)},
}
#: Samples within which tracking must resume once the set-point is reachable again.
RECOVERY_SAMPLES = 50
#: Samples at the start of an unreachable stretch not judged for the direction of u.
REACH_GRACE = 10


def zoo_scenarios() -> list[Scenario]:
    """Every scenario of ``scenarios/zoo/``, sorted by name."""
    return [find(str(p)) for p in sorted(ZOO_DIR.glob("*.toml"))]


def run_controller(sc: Scenario, kind: str, seed: int, pi_gains: tuple | None = None,
                   overrides: dict | None = None, backend: str = "native") -> tuple:
    """One run of ``kind`` (``default``, ``paper`` or ``pi``) on ``sc`` with ``seed``.

    ``pi_gains`` is ``(kp, ki)`` for ``kind = "pi"``; ``overrides`` are extra
    controller settings (for studies); ``backend`` one of :data:`BACKENDS`.  The
    plant is :func:`~scenarios.studies.pi_tuning.make_plant`'s (a noise seed follows
    ``seed``).  Returns ``(r, y, u, diverged)``.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend = {backend!r}; allowed: {', '.join(BACKENDS)}")
    if kind == "pi":
        lo, hi = output_limits(sc)
        gains = {"kp": [pi_gains[0]] * sc.n, "ki": [pi_gains[1]] * sc.n, "u_min": lo, "u_max": hi}
    else:
        gains = ControllerConfig.preset(kind, sc.n, **dict(sc.overrides, seed=seed, **(overrides or {})))
    plant = make_plant(sc, seed)
    if backend == "native":
        return simulate_native(gains, sc.plant, asdict(plant.params), sc.reference(seed), sc.Ts)
    ctrl = (DiscretePI(gains["kp"], gains["ki"], gains["u_min"], gains["u_max"]) if kind == "pi"
            else HyperstableController(gains))
    return simulate(ctrl, plant, sc.reference(seed), sc.Ts)


def limit_mask(u: np.ndarray, lo, hi) -> np.ndarray:
    """Boolean ``(rows, n)``: ``u`` at its lower or upper limit (to 1e-9 of the range)."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    tol = 1e-9 * (hi - lo)
    return (u <= lo + tol) | (u >= hi - tol)


def longest_run(mask: np.ndarray) -> int:
    """The longest stretch of consecutive True values of a 1-d Boolean array."""
    best = cur = 0
    for v in mask:
        cur = cur + 1 if v else 0
        best = max(best, cur)
    return best


def _reachable(sc: Scenario, r: np.ndarray) -> np.ndarray:
    ok = np.ones(r.shape, dtype=bool)
    for i, (lo, hi) in UNREACHABLE.get(sc.name, {}).items():
        ok[:, i] = (r[:, i] >= lo) & (r[:, i] <= hi)
    return ok


def run_metrics(sc: Scenario, r, y, u, diverged: bool) -> dict:
    """The zoo's figures of one run (worst channel of each).

    Returns
    -------
    dict
        ``diverged``; and, if not: ``ratio`` (window ratio to the floor), ``rms``
        (window ``rms(e)``), ``limit_share`` (share of samples after the bedding-in at
        the limits), ``longest_at_limits`` (samples, whole run), ``max_e`` (``max |e|``
        after the bedding-in on reachable set-points) and, for :data:`UNREACHABLE`
        scenarios, ``right_limit_share`` and ``recovery`` (see :func:`unreachable_metrics`).
    """
    if diverged or len(r) < sc.samples:
        return {"diverged": True}
    lo, hi = output_limits(sc)
    m = channel_metrics(r, y, sc.window)
    at = limit_mask(u, lo, hi)
    e = np.abs(r - y)[BEDDING_IN:]
    reach = _reachable(sc, r)[BEDDING_IN:]
    out = {"diverged": False,
           "ratio": max(c["ratio_to_floor"] for c in m),
           "rms": max(c["rms_error"] for c in m),
           "limit_share": float(at[BEDDING_IN:].mean(axis=0).max()),
           "longest_at_limits": max(longest_run(at[:, i]) for i in range(sc.n)),
           "max_e": float(np.max(np.where(reach, e, 0.0)))}
    if sc.name in UNREACHABLE:
        out.update(unreachable_metrics(sc, r, y, u))
    return out


def unreachable_metrics(sc: Scenario, r, y, u) -> dict:
    """How a run handles set-points out of reach (channels of :data:`UNREACHABLE`).

    ``right_limit_share``: the smallest, over the unreachable stretches (their
    first :data:`REACH_GRACE` samples left out), share of samples with ``u`` at the
    limit on the side of the set-point (``u_max`` above the reachable band, ``u_min``
    below).  ``recovery``: the largest, over the returns to a reachable set-point,
    number of samples until ``|e| <= 0.1 max(|r|, 0.1)`` (``inf`` if not within the run).
    """
    lo, hi = output_limits(sc)
    worst_share, worst_rec = 1.0, 0.0
    for i, (blo, bhi) in UNREACHABLE[sc.name].items():
        ri = r[:, i]
        out = (ri < blo) | (ri > bhi)
        k = 0
        while k < len(ri):
            if not out[k]:
                k += 1
                continue
            end = k
            while end < len(ri) and out[end]:
                end += 1
            seg = slice(k + REACH_GRACE, end)
            target = np.where(ri[seg] > bhi, hi[i], lo[i])
            share = float(np.mean(np.abs(u[seg, i] - target) <= 1e-9 * (hi[i] - lo[i]))) if end > k + REACH_GRACE else 1.0
            worst_share = min(worst_share, share)
            if end < len(ri):
                tol = 0.1 * max(abs(ri[end]), 0.1)
                hit = np.flatnonzero(np.abs(ri[end:] - y[end:, i]) <= tol)
                worst_rec = max(worst_rec, float(hit[0]) if len(hit) else math.inf)
            k = end
    return {"right_limit_share": worst_share, "recovery": worst_rec}


# ------------------------------------------------------------------ evaluation and the table
RESULTS = ZOO_DIR / "results.json"
README = Path(__file__).resolve().parents[2] / "README.md"
MARKERS = ("<!-- zoo-table -->", "<!-- /zoo-table -->")
#: The acceptance margins of issue 14 (every zoo plant): time at the limits, step-like ratio, sine rms.
LIMIT_MARGIN, STEP_FACTOR, STEP_FLOOR, SINE_FACTOR = 0.01, 1.05, 1.25, 1.5
#: Scenarios whose plant lies outside the class the paper's analysis covers (a zero outside the
#: unit circle), judged by issue 21's line for them: the figure at most ``OUTSIDE_FACTOR`` x the
#: tuned PI's, the time at the limits at most ``OUTSIDE_LIMIT_MARGIN`` beyond the PI's.
OUTSIDE_CLASS = frozenset({"zoo_inverse_response", "zoo_inverse_response_sine"})
OUTSIDE_FACTOR, OUTSIDE_LIMIT_MARGIN = 2.0, 0.05


def evaluate(sc: Scenario, seeds: int, backend: str = "native") -> dict:
    """Tune the PI on seed 0, run it and the default preset on ``seeds`` seeds on ``backend``; the figures.

    Returns a JSON-safe dict: ``pi`` (``kp``, ``ki``), ``figure``
    (:func:`~scenarios.studies.pi_tuning.figure_key`), and per controller the list of
    :func:`run_metrics` per seed.
    """
    tuned = tune_pi(sc, 0, backend)
    out = {"scenario": sc.name, "plant": sc.plant, "figure": figure_key(sc),
           "reference": "+".join(sorted({r.kind for r in sc.references})),
           "pi": {"kp": tuned.kp, "ki": tuned.ki}, "hyperstable": [], "tuned_pi": []}
    for seed in range(seeds):
        out["hyperstable"].append(run_metrics(sc, *run_controller(sc, "default", seed, backend=backend)))
        out["tuned_pi"].append(run_metrics(sc, *run_controller(sc, "pi", seed, (tuned.kp, tuned.ki),
                                                               backend=backend)))
    return out


def divergences(sc: Scenario, seeds: int, backend: str = "native") -> list:
    """The seeds among ``0 .. seeds-1`` on which the default preset's run on ``sc`` diverged."""
    return [seed for seed in range(seeds) if run_controller(sc, "default", seed, backend=backend)[3]]


def _worst(runs: list, key: str) -> float:
    if any(r["diverged"] for r in runs):
        return math.inf
    return max(r[key] for r in runs)


def _median(runs: list, key: str) -> float:
    if any(r["diverged"] for r in runs):
        return math.inf
    return float(np.median([r[key] for r in runs]))


def verdict(res: dict) -> str:
    """Which acceptance lines the scenario's figures meet: ``ok`` or the failures.  Issue 14's
    lines for every plant; for a plant outside the paper's class (:data:`OUTSIDE_CLASS`), issue
    21's: at most 2 x the tuned PI's figure and 5 points beyond its time at the limits."""
    hs, pi, key = res["hyperstable"], res["tuned_pi"], res["figure"]
    if any(r["diverged"] for r in hs):
        return "diverged"
    fails = []
    if res["scenario"] in UNREACHABLE:
        share, rec = min(r["right_limit_share"] for r in hs), max(r["recovery"] for r in hs)
        text = f"u at the limit {100 * share:.0f} %, tracking back in {_f(rec)} samples"
        if share < 0.9:
            fails.append("u not at the limit")
        if rec > RECOVERY_SAMPLES:
            fails.append("slow recovery")
        return f"ok ({text})" if not fails else f"{', '.join(fails)} ({text})"
    outside = res["scenario"] in OUTSIDE_CLASS
    if _worst(hs, "limit_share") > _worst(pi, "limit_share") + (OUTSIDE_LIMIT_MARGIN if outside else LIMIT_MARGIN):
        fails.append("limits")
    w, p = _worst(hs, key), _worst(pi, key)
    if outside:
        bound = OUTSIDE_FACTOR * p
    else:
        bound = max(STEP_FLOOR, STEP_FACTOR * p) if key == "ratio" else SINE_FACTOR * p
    if w > bound:
        fails.append(f"{key} {w / p:.2f} x PI")
    return "ok" if not fails else ", ".join(fails)


def _f(v: float) -> str:
    return "inf" if not math.isfinite(v) else f"{v:.3g}"


def render(results: list, seeds: int, backend: str) -> str:
    """The README's zoo table (markdown) from the results of :func:`evaluate` run on ``backend``."""
    lines = [f"Worst and median over {seeds} seeds; figure: `ratio` to the floor (step-like references) "
             f"or `rms(e)` (others) over the window; at limits: worst share of samples at the output "
             f"limits after the first {BEDDING_IN}; PI tuned on seed 0 (`scenarios/studies/pi_tuning.py`); "
             f"runs on backend `{backend}`.",
             "",
             "| scenario | plant | figure | hyperstable worst | median | tuned PI worst | median | PI kp, ki "
             "| at limits (hyperstable / PI) | verdict |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for res in results:
        hs, pi, key = res["hyperstable"], res["tuned_pi"], res["figure"]
        lines.append(
            f"| {res['scenario'].removeprefix('zoo_')} | {res['plant']} | {key} | {_f(_worst(hs, key))} "
            f"| {_f(_median(hs, key))} | {_f(_worst(pi, key))} | {_f(_median(pi, key))} "
            f"| {res['pi']['kp']:.3g}, {res['pi']['ki']:.3g} "
            f"| {100 * _worst(hs, 'limit_share'):.1f} % / {100 * _worst(pi, 'limit_share'):.1f} % "
            f"| {verdict(res)} |")
    return "\n".join(lines)


def readme_table(text: str) -> str:
    """The zoo table between the README's markers."""
    if MARKERS[0] not in text or MARKERS[1] not in text:
        raise ValueError(f"README.md has no zoo table: add the markers {MARKERS[0]} and {MARKERS[1]}")
    return text.split(MARKERS[0] + "\n")[1].split("\n" + MARKERS[1])[0]


def add_parser(sub) -> None:
    p = add_command(sub, "zoo", execute, "the plant zoo: tuned PI against the hyperstable controller (README table)")
    p.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 (default 10)")
    p.add_argument("--only", default=None, help="comma-separated scenario names (without zoo_); "
                                                "results are not written then")
    p.add_argument("--divergence", type=int, default=0, metavar="N",
                   help="instead: count the default preset's divergences over seeds 0..N-1 per scenario")
    p.add_argument("--backend", choices=BACKENDS, default=BACKENDS[0],
                   help="native: the native FMUs' controller, PI and plant in one compiled loop (default, "
                        "the FMU co-simulation's numbers); inprocess: the Python core and plant models")
    p.add_argument("--check", action="store_true",
                   help="compare the README's zoo table with the stored results; exit 1 on a difference")


def execute(args) -> int:
    """Tune a PI per zoo scenario (seed 0), run it and the default preset on N seeds in process,
    write scenarios/zoo/results.json and print the README's zoo table; --check compares the
    README's table with the stored results instead."""
    if args.check:
        data = json.loads(RESULTS.read_text())
        want = render(data["results"], data["seeds"], data["backend"])
        have = readme_table(README.read_text())
        if have != want:
            print("README.md's zoo table differs from scenarios/zoo/results.json; "
                  "paste the output of `hyperstable zoo` between the markers")
            return 1
        print("README.md's zoo table is up to date")
        return 0
    if args.seeds < 1:
        raise ValueError(f"--seeds = {args.seeds}: allowed: at least 1")
    scs = zoo_scenarios()
    if args.only:
        wanted = {f"zoo_{n.strip().removeprefix('zoo_')}" for n in args.only.split(",")}
        unknown = sorted(wanted - {s.name for s in scs})
        if unknown:
            raise ValueError(f"--only: unknown zoo scenario(s) {', '.join(unknown)}; allowed: "
                             f"{', '.join(s.name.removeprefix('zoo_') for s in scs)}")
        scs = [s for s in scs if s.name in wanted]
    if args.divergence:
        total = 0
        for sc in scs:
            bad = divergences(sc, args.divergence, args.backend)
            total += len(bad)
            print(f"{sc.name:32s} {len(bad)} of {args.divergence} seeds diverged{': ' if bad else ''}"
                  f"{', '.join(map(str, bad))}", flush=True)
        return 1 if total else 0
    results = [evaluate(sc, args.seeds, args.backend) for sc in scs]
    if not args.only:
        RESULTS.write_text(json.dumps({"seeds": args.seeds, "backend": args.backend, "results": results},
                                      indent=1, default=lambda v: None) + "\n")
    print(MARKERS[0])
    print(render(results, args.seeds, args.backend))
    print(MARKERS[1])
    return 0 if all(verdict(r).startswith("ok") for r in results) else 1


#: The ramp reference of the zoo's ramp scenarios (``scenarios/zoo/ramp.csv``, column ``r``):
#: ``reference.ramp(RAMP_SAMPLES, RAMP_LEVELS, RAMP_RISE, RAMP_HOLD)``.
RAMP_CSV = ZOO_DIR / "ramp.csv"
RAMP_SAMPLES, RAMP_LEVELS, RAMP_RISE, RAMP_HOLD = 3000, (0.0, 1.0, -0.5, 0.5, -1.0), 150, 50


def ramp_reference() -> np.ndarray:
    """The zoo's ramp reference (what ``scenarios/zoo/ramp.csv`` holds)."""
    return ramp(RAMP_SAMPLES, RAMP_LEVELS, RAMP_RISE, RAMP_HOLD)


def write_ramp_csv(path: Path = RAMP_CSV) -> Path:
    """Write :func:`ramp_reference` as the CSV the ramp scenarios read (17 significant digits)."""
    r = ramp_reference()
    path.write_text("r\n" + "".join(f"{v!r}\n" for v in r.tolist()))
    return path
