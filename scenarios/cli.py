"""``hyperstable simulate``, ``compare`` and ``references``."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .loop import ResultTable
from .plots import plot_overlay
from .runner import VARIANTS, run_scenario, write_outputs
from .spec import SCENARIO_DIR, find, names

__all__ = ["add_parser", "REFERENCE_SAMPLES", "REFERENCE_TOLERANCE", "reference_path",
           "reference_columns", "compare_to_reference"]

#: Length of the shortened runs whose results are committed as reference CSVs.
REFERENCE_SAMPLES = 400
#: Largest absolute difference allowed against a committed reference CSV.  The
#: runs are deterministic; this absorbs rounding differences of other numpy or
#: BLAS builds over 400 samples of an adaptive loop.
REFERENCE_TOLERANCE = 1e-8
BACKENDS = ("fmu", "inprocess")


def reference_path(name: str) -> Path:
    return SCENARIO_DIR / "data" / f"{name}.csv"


def reference_columns(table: ResultTable) -> list[str]:
    return ["time"] + [c for c in table.names if c.split("[")[0] in ("r", "y", "u")]


def compare_to_reference(name: str, table: ResultTable) -> float:
    """Largest absolute difference between ``table`` and the committed reference CSV."""
    ref = ResultTable.from_csv(reference_path(name))
    worst = 0.0
    for col in ref.names:
        if col not in table.names or len(table[col]) != len(ref[col]):
            return float("inf")
        worst = max(worst, float(np.max(np.abs(table[col] - ref[col]))))
    return worst


def add_parser(sub) -> None:
    s = sub.add_parser("simulate", help="co-simulate a scenario (controller FMU + plant FMU) and plot it",
                       description="Export the FMUs a scenario needs (cached), co-simulate them in the "
                                   "master, write result.csv, metrics.json and figures.")
    s.add_argument("scenario", nargs="?", default="paper", help=f"name ({', '.join(names())}) or a .toml file")
    s.add_argument("--out", default=None, help="output folder (default out/<scenario>)")
    s.add_argument("--samples", type=int, default=None, help="shorten or lengthen the run")
    s.add_argument("--seed", type=int, default=0, help="controller seed (and random-reference offset)")
    s.add_argument("--controller", choices=VARIANTS, default="default")
    s.add_argument("--backend", choices=BACKENDS, default="fmu",
                   help="fmu: co-simulate the exported FMUs (default); inprocess: the core in one loop")
    s.set_defaults(execute=_simulate)

    c = sub.add_parser("compare", help="one scenario with every controller variant, or --all scenarios",
                       description="Runs the default preset, the paper preset, the network switched off "
                                   "and a discrete PI baseline; prints rms(e)/floor per channel.")
    c.add_argument("scenario", nargs="?", default="paper")
    c.add_argument("--all", action="store_true", help="every shipped scenario x controller, worst over seeds")
    c.add_argument("--seeds", type=int, default=None, help="seeds per run (default 1; 5 with --all)")
    c.add_argument("--samples", type=int, default=None)
    c.add_argument("--out", default=None, help="output folder (default out/compare[-all])")
    c.add_argument("--backend", choices=BACKENDS, default="fmu")
    c.set_defaults(execute=_compare)

    r = sub.add_parser("references", help="regenerate (or --check) the committed reference CSVs",
                       description=f"Runs every shipped scenario for {REFERENCE_SAMPLES} samples (FMU "
                                   f"co-simulation, default preset, seed 0) and writes scenarios/data/.")
    r.add_argument("--check", action="store_true", help="compare instead of writing; exit 1 on a mismatch")
    r.set_defaults(execute=_references)


def _print_metrics(run) -> None:
    m = run.metrics
    print(f"scenario {m['scenario']}, controller {m['controller']}, seed {m['seed']}, {m['samples']} samples, "
          f"window [{m['window'][0]}, {m['window'][1]})")
    if m["diverged"]:
        print(f"DIVERGED: {m['message']}")
        return
    print(f"{'channel':>7}  {'rms(e)':>9}  {'floor':>9}  {'ratio':>7}  {'IAE':>9}  {'max|e| bed-in':>13}")
    for i, ch in enumerate(m["channels"]):
        ratio = ch["ratio_to_floor"]
        print(f"{i + 1:>7}  {ch['rms_error']:9.4f}  {ch['floor_rms']:9.4f}  "
              f"{'   n/a' if ratio is None else f'{ratio:7.3f}'}  {ch['iae']:9.2f}  "
              f"{ch['max_abs_error_bedding_in']:13.4f}")


def _scenario(args):
    sc = find(args.scenario)
    if args.samples is not None:
        sc = sc.shortened(args.samples)
    return sc


def _simulate(args) -> int:
    sc = _scenario(args)
    run = run_scenario(sc, args.controller, args.seed, args.backend, progress=True)
    out = Path(args.out or Path("out") / sc.name)
    files = write_outputs(run, out)
    _print_metrics(run)
    print(f"wrote {files['result']}, {files['metrics']}, " + ", ".join(str(f) for f in files["figures"]))
    return 1 if run.diverged else 0


def _worst(run) -> float:
    if run.diverged:
        return float("inf")
    ratios = [c["ratio_to_floor"] for c in run.metrics["channels"]]
    return float("nan") if any(r is None for r in ratios) else max(ratios)


def _compare(args) -> int:
    if args.all:
        return _compare_all(args)
    sc = _scenario(args)
    out = Path(args.out or Path("out") / f"compare-{sc.name}")
    seeds = args.seeds or 1
    print(f"scenario {sc.name}: rms(e)/floor per channel over [{sc.window[0]}, {sc.window[1]}), "
          f"worst over {seeds} seed(s)")
    print(f"{'controller':>12}  " + "  ".join(f"{'ch' + str(i + 1):>7}" for i in range(sc.n)))
    results, summary = {}, {}
    for variant in VARIANTS:
        worst = np.zeros(sc.n)
        diverged = False
        for seed in range(seeds):
            run = run_scenario(sc, variant, seed, args.backend)
            if seed == 0:
                files = write_outputs(run, out / variant)
                results[variant] = files["result"]
            if run.diverged:
                diverged = True
                break
            worst = np.maximum(worst, [c["ratio_to_floor"] or np.nan for c in run.metrics["channels"]])
        summary[variant] = None if diverged else worst.tolist()
        cells = "  diverged" if diverged else "  ".join(f"{w:7.3f}" for w in worst)
        print(f"{variant:>12}  {cells}")
    plot_overlay(results, out, title=sc.name)
    (out / "compare.json").write_text(json.dumps({"scenario": sc.name, "seeds": seeds, "ratio_to_floor": summary},
                                                 indent=2) + "\n")
    print(f"wrote {out}/compare.json, {out}/compare_outputs.png and one folder per controller")
    return 0


def _compare_all(args) -> int:
    seeds = args.seeds or 5
    out = Path(args.out or Path("out") / "compare-all")
    out.mkdir(parents=True, exist_ok=True)
    table = {}
    print(f"worst rms(e)/floor over all channels and {seeds} seed(s), evaluation window of each scenario")
    print(f"{'scenario':>16}  {'step-like':>9}  " + "  ".join(f"{v:>10}" for v in VARIANTS))
    for name in names():
        sc = find(name)
        if args.samples is not None:
            sc = sc.shortened(args.samples)
        row = {}
        for variant in VARIANTS:
            w = 0.0
            for seed in range(seeds):
                w = max(w, _worst(run_scenario(sc, variant, seed, args.backend)))
                if not np.isfinite(w) and not np.isnan(w):
                    break
            row[variant] = w
        table[name] = {"step_like": sc.step_like, **row}
        cells = "  ".join(f"{'diverged' if np.isinf(v) else ('bounded' if np.isnan(v) else f'{v:.3f}'):>10}"
                          for v in row.values())
        print(f"{name:>16}  {'yes' if sc.step_like else 'no':>9}  {cells}")
    (out / "compare_all.json").write_text(json.dumps(
        {"seeds": seeds, "table": {k: {kk: (None if isinstance(vv, float) and not np.isfinite(vv) else vv)
                                         for kk, vv in v.items()} for k, v in table.items()}}, indent=2) + "\n")
    bad = [n for n, r in table.items() if np.isinf(r["default"])]
    print(f"wrote {out}/compare_all.json" + (f"; default diverged on {', '.join(bad)}" if bad else ""))
    return 1 if bad else 0


def _references(args) -> int:
    bad = 0
    for name in names():
        sc = find(name).shortened(REFERENCE_SAMPLES)
        run = run_scenario(sc, "default", 0, "fmu")
        if run.diverged:
            print(f"{name}: diverged: {run.message}")
            bad += 1
            continue
        cols = {c: run.table[c] for c in reference_columns(run.table)}
        table = ResultTable(cols)
        if args.check:
            diff = compare_to_reference(name, table)
            ok = diff <= REFERENCE_TOLERANCE
            bad += not ok
            print(f"{name}: max |difference| = {diff:.3g} ({'ok' if ok else 'MISMATCH'}, tolerance "
                  f"{REFERENCE_TOLERANCE:g})")
        else:
            path = reference_path(name)
            path.parent.mkdir(parents=True, exist_ok=True)
            table.to_csv(path)
            print(f"wrote {path}")
    return 1 if bad else 0
