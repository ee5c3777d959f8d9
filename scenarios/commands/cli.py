"""``hyperstable simulate``, ``compare``, ``plot``, ``scenarios`` and ``references``.

``simulate`` and ``compare`` run a scenario (``--set NAME=VALUE`` changes a
controller setting or plant parameter, :mod:`scenarios.scenario.settings`) and write
``result.csv``, ``metrics.json`` (the runner's metrics completed by
:func:`run_record`: every figure of :mod:`scenarios.analysis.metrics`, the output limits,
the plant's events, the description, the settings and where ``--samples`` moved
the window) and the figures of :mod:`scenarios.analysis.plots`; ``plot`` redraws the
figures from those files alone.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import plants
from controller_fmu.commands import add_command

from ..analysis.metrics import plant_events, table_metrics
from ..analysis.plots import FORMATS, plot_run, read_meta
from ..analysis.plots_compare import plot_compare
from ..cosim.files import STATUS_FILE, TRUSTED, atomic_write, check_out, folder_status, printable, run_folder
from ..cosim.loop import ResultTable
from ..cosim.master import MasterError
from ..cosim.user_plant import read_interface
from ..scenario.runner import BACKENDS, FMU_BACKENDS, VARIANTS, controller_config, run_scenario, write_files
from ..scenario.settings import apply_settings
from ..scenario.spec import SCENARIO_DIR, find, load, names
from ..studies.pi_tuning import PI_SOURCES, pi_baseline
from ..studies.sweep import compare_all

__all__ = ["add_parser", "REFERENCE_SAMPLES", "REFERENCE_TOLERANCE", "reference_path",
           "reference_columns", "compare_to_reference", "run_record", "output_folder", "source_checkout",
           "count", "seed_number", "span"]

#: Length of the shortened runs whose results are committed as reference CSVs.
REFERENCE_SAMPLES = 400
#: Largest absolute difference allowed against a committed reference CSV.  The
#: runs are deterministic; this absorbs rounding differences of other numpy or
#: BLAS builds over 400 samples of an adaptive loop.
REFERENCE_TOLERANCE = 1e-8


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


# ------------------------------------------------------------ argument types
def _whole(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None


def count(least: int):
    """An argparse type: a whole number ``>= least``."""
    def check(text: str) -> int:
        v = _whole(text)
        if v < least:
            raise argparse.ArgumentTypeError(f"{v} is too small; allowed: a whole number >= {least}")
        return v
    check.__name__ = "count"
    return check


def seed_number(text: str) -> int:
    """An argparse type: a seed, a whole number >= 0."""
    return count(0)(text)


def span(text: str) -> tuple[int, int]:
    """An argparse type: ``FIRST:END`` sample rows, ``0 <= FIRST < END``."""
    try:
        first, end = (int(x) for x in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected FIRST:END sample numbers, e.g. 2500:2800") from None
    if not 0 <= first < end:
        raise argparse.ArgumentTypeError(f"{text!r}: allowed: 0 <= FIRST < END")
    return first, end


def _common(p) -> None:
    p.add_argument("scenario", nargs="?", default="paper",
                   help=f"a shipped scenario ({', '.join(names())}; see 'hyperstable scenarios') or a .toml file")
    p.add_argument("--samples", type=count(2), default=None,
                   help="run this many samples instead of the scenario's; the evaluation window is scaled alike "
                        "(the output and metrics.json say where it moved)")
    p.add_argument("--set", dest="settings", action="append", default=[], metavar="NAME=VALUE",
                   help="set a controller setting or plant parameter, checked like the scenario file "
                        "(repeatable), e.g. --set eta=0.1 --set u_max[2]=8 --set switch_at=2000")
    p.add_argument("--backend", choices=BACKENDS, default=None,
                   help="fmu: co-simulate the exported FMUs (the default; with --all: native for a registry "
                        "plant, fmu for a plant FMU); native: the native FMUs' C controller and plant in one "
                        "compiled loop (registry plants; the same result.csv, ~20x faster); inprocess: the "
                        "Python core and plant model in one loop, no FMU")
    p.add_argument("--fmu-backend", choices=FMU_BACKENDS, default="native",
                   help="with --backend fmu: native (self-contained C FMUs, the default) or python "
                        "(pythonfmu FMUs running the Python core)")
    p.add_argument("--format", choices=FORMATS, default="png", help="file format of the figures (default png)")


def add_parser(sub) -> None:
    s = add_command(sub, "simulate", _simulate, "co-simulate a scenario (controller FMU + plant FMU) and plot it")
    _common(s)
    s.add_argument("--out", default=None,
                   help="output folder (default out/<scenario> for the default controller, "
                        "out/<scenario>-<controller> for the others)")
    s.add_argument("--seed", type=seed_number, default=0,
                   help="seed of the controller's network (and offset of random references); default 0")
    s.add_argument("--controller", choices=VARIANTS, default="default",
                   help="default or paper preset, no-network (the network switched off) or pi (a discrete PI)")
    _pi_option(s)

    c = add_command(sub, "compare", _compare, "one scenario with every controller, or --all scenarios")
    _common(c)
    c.add_argument("--all", action="store_true", help="every shipped scenario with every controller, "
                                                      "worst over the seeds (no figures)")
    c.add_argument("--seeds", type=count(1), default=None,
                   help="run seeds 0 .. N-1 and report the worst (default 1; 5 with --all)")
    c.add_argument("--workers", type=count(1), default=None,
                   help="with --all: Dask worker processes of the local cluster (default: the cores)")
    c.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="with --all: run on an existing Dask cluster (tcp://host:port) instead")
    c.add_argument("--span", type=span, default=None, metavar="FIRST:END",
                   help="samples shown in compare_outputs (default the first 300 of the evaluation window)")
    c.add_argument("--out", default=None, help="output folder (default out/compare-<scenario>, "
                                                "out/compare-all with --all)")
    _pi_option(c)

    p = add_command(sub, "plot", _plot, "redraw the figures of a simulate or compare folder from its files")
    p.add_argument("folder", help="a folder written by simulate or compare")
    p.add_argument("--format", choices=FORMATS, default="png", help="file format of the figures (default png)")
    p.add_argument("--span", type=span, default=None, metavar="FIRST:END",
                   help="compare folders: samples shown in compare_outputs")

    add_command(sub, "scenarios", _list, "list the shipped scenarios with a one-line description")

    r = add_command(sub, "references", _references, "regenerate (or --check) the committed reference CSVs",
                    description=f"Run every shipped scenario for {REFERENCE_SAMPLES} samples (FMU co-simulation, "
                                f"default controller, seed 0) and write scenarios/data/; only in a source "
                                f"checkout of the project.")
    r.add_argument("--check", action="store_true", help="compare instead of writing; exit 1 on a mismatch")


def _pi_option(p) -> None:
    p.add_argument("--pi", choices=PI_SOURCES, default="tuned",
                   help="gains of the PI baseline: tuned on the scenario (default; the same in simulate, "
                        "compare and compare --all) or the scenario file's [baseline] table")


# ------------------------------------------------------------------ helpers
def output_folder(scenario: str, controller: str) -> Path:
    """``out/<scenario>`` for the default controller, ``out/<scenario>-<controller>`` for the others."""
    return Path("out") / (scenario if controller == "default" else f"{scenario}-{controller}")


def _scenario(args, presets):
    original = find(args.scenario)
    sc = original.shortened(args.samples) if args.samples is not None else original
    sc, applied = apply_settings(sc, args.settings, presets)
    return original, sc, applied


def _window_note(original, sc) -> dict | None:
    if sc.samples == original.samples:
        return None
    return {"scenario_samples": original.samples, "scenario_window": list(original.window),
            "samples": sc.samples, "window": list(sc.window),
            "why": f"--samples {sc.samples}: the scenario's window [{original.window[0]}, {original.window[1]}) "
                   f"of {original.samples} samples is scaled to [{sc.window[0]}, {sc.window[1]})"}


def plant_signals(sc) -> dict:
    """What the columns ``y[i]`` and ``u[i]`` of ``result.csv`` are: ``{"y": [{"column", "name",
    "unit"}], "u": [...]}``. For a plant FMU its own variables (the scenario's ``outputs`` and
    ``inputs``) with the units its model description declares (None where it declares none); for
    a plant of the registry the columns themselves. ``result.csv`` keeps the ``y[i]``/``u[i]``
    columns (``hyperstable plot``, sweeps and tools read them); the figures label the axes with these."""
    if sc.plant_fmu is None:
        return {k: [{"column": f"{k}[{i + 1}]", "name": f"{k}[{i + 1}]", "unit": None} for i in range(sc.n)]
                for k in ("y", "u")}
    variables = read_interface(sc.plant_fmu.path).variables
    # an FMI 3.0 array element (h[2]) has the unit of its array (h)
    unit = {name: getattr(variables.get(name) or variables.get(name.split("[")[0]), "unit", None)
            for name in (*sc.plant_fmu.outputs, *sc.plant_fmu.inputs)}
    return {k: [{"column": f"{k}[{i + 1}]", "name": name, "unit": unit[name]} for i, name in enumerate(names)]
            for k, names in (("y", sc.plant_fmu.outputs), ("u", sc.plant_fmu.inputs))}


def run_record(run, original=None, applied=None) -> dict:
    """The ``metrics.json`` content of a run: the runner's metrics with every figure of
    :func:`scenarios.analysis.metrics.channel_metrics`, the output limits, the plant's events, the
    scenario description, the ``--set`` settings, where ``--samples`` moved the window and the
    plant's names and units of the ``y[i]``, ``u[i]`` columns (:func:`plant_signals`)."""
    sc = run.scenario
    m = dict(run.metrics)
    cfg = controller_config(sc, "default" if run.variant == "pi" else run.variant, run.seed)
    m.update(description=sc.description, Ts=sc.Ts, u_min=list(cfg.u_min), u_max=list(cfg.u_max),
             settings=dict(applied or {}), window_moved=_window_note(original or sc, sc), events=[],
             signals=plant_signals(sc))
    if sc.plant_fmu is None:
        m["events"] = plant_events(plants.get(sc.plant), sc.plant_params)
    first, end = sc.window
    if not run.diverged and run.table is not None and len(run.table) >= end:
        m["channels"] = table_metrics(run.table, (first, end), (cfg.u_min, cfg.u_max), bedding_in=first)
    return m


def _pct(v) -> str:
    return "    n/a" if v is None else f"{100 * v:6.1f}%"


def _num(v, fmt: str, width: int) -> str:
    return f"{'n/a':>{width}}" if v is None else f"{v:>{width}{fmt}}"


def _print_metrics(m: dict) -> None:
    print(f"scenario {m['scenario']}, controller {m['controller']}, seed {m['seed']}, {m['samples']} samples, "
          f"window [{m['window'][0]}, {m['window'][1]})")
    if m.get("window_moved"):
        print(f"note: {m['window_moved']['why']}")
    for k, v in m.get("settings", {}).items():
        print(f"set: {k} = {v!r}")
    if m["diverged"]:
        print(f"DIVERGED: {m['message']}")
        return
    print(f"{'channel':>7}  {'ratio':>7}  {'rms(e)':>8}  {'IAE':>8}  {'rms(u)':>7}  {'at lim':>7}  "
          f"{'overshoot med/worst':>19}  {'settling med/worst':>18}  {'max|e1| bed-in':>14}")
    for i, ch in enumerate(m["channels"]):
        over = f"{_num(ch['overshoot_pct_median'], '.1f', 0)} / {_num(ch['overshoot_pct_worst'], '.1f', 0)} %"
        settle = f"{_num(ch['settling_samples_median'], '.0f', 0)} / {_num(ch['settling_samples_worst'], '.0f', 0)}"
        print(f"{i + 1:>7}  {_num(ch['ratio_to_floor'], '.3f', 7)}  {ch['rms_error']:8.4f}  {ch['iae']:8.2f}  "
              f"{ch['rms_u']:7.3f}  {_pct(ch['share_at_limits'])}  {over:>19}  {settle:>18}  "
              f"{ch['max_abs_error_bedding_in']:14.4f}")
    for i, ch in enumerate(m["channels"]):
        if ch.get("supervisor_changes"):
            share = ", ".join(f"{100 * s:.1f} %" for s in ch["mode_share"])
            print(f"supervisor (D25), channel {i + 1}: {ch['supervisor_changes']} changes, samples in modes 0/1/2: "
                  f"{share}, delays used {ch['delays_used']}")
    print("over the window: ratio = rms(e)/rms(r(t) - r(t-1)) (1.0 is the one-step limit); at lim = share of "
          "samples at the\noutput limits; overshoot in % of the step; settling = samples to stay within 5 % of "
          "the step;\nmax|e1| bed-in: largest r(t-1) - y(t) before the window (all in metrics.json, defined in "
          "scenarios/analysis/metrics.py)")


# ----------------------------------------------------------------- commands
def _simulate(args) -> int:
    """Export the FMUs a scenario needs (cached), co-simulate them in the master, write
    result.csv, metrics.json and the figures, and print the metrics."""
    preset = "paper" if args.controller == "paper" else "default"
    original, sc, applied = _scenario(args, (preset,))
    out = Path(args.out) if args.out else output_folder(sc.name, args.controller)
    if args.controller == "pi":
        sc = _pi_baseline(sc, args.pi)[0]
    what = {"command": "simulate", "scenario": sc.name, "controller": args.controller, "seed": args.seed,
            "samples": sc.samples}
    with run_folder(out, what) as folder:     # checks --out before the run; the files land together at the end
        # the rows stream straight into the staged result.csv: memory stays flat
        run = run_scenario(sc, args.controller, args.seed, args.backend or "fmu", progress=True,
                           result=folder.stage / "result.csv", fmu_backend=args.fmu_backend)
        record = run_record(run, original, applied)
        files = write_files(run, folder.stage, record, args.format)
        folder.commit("failed" if run.error else "diverged" if run.diverged else "ok", run.error or run.message)
    if run.error:   # the rows so far and metrics.json ("complete", "error") are written: then one error line
        print("wrote " + ", ".join(str(folder.final(f)) for f in files + [folder.stage / STATUS_FILE]))
        raise MasterError(run.error)
    _print_metrics(record)
    print("wrote " + ", ".join(str(folder.final(f)) for f in files + [folder.stage / STATUS_FILE]))
    return 1 if run.diverged else 0


def _worst(run) -> float:
    if run.diverged:
        return float("inf")
    ratios = [c["ratio_to_floor"] for c in run.metrics["channels"]]
    return float("nan") if any(r is None for r in ratios) else max(ratios)


def _pi_baseline(sc, source: str):
    """The scenario with the PI baseline's gains (:func:`scenarios.studies.pi_tuning.pi_baseline`), said on stdout."""
    sc, baseline = pi_baseline(sc, source)
    gains = ", ".join(f"{k} = {' '.join(f'{v:.4g}' for v in vs)}" for k, vs in baseline["gains"].items())
    if baseline["tuned"]:
        print(f"PI baseline tuned on seed 0 ({baseline['runs']} runs, cost {baseline['cost']:.4g}): {gains}")
    else:
        print(f"PI baseline: the scenario's [baseline] gains {gains}")
    return sc, baseline


def _compare(args) -> int:
    """Run the default preset, the paper preset, the network switched off and a discrete PI
    baseline (its gains tuned on seed 0); print rms(e)/floor per channel; draw a bar chart of it
    and one panel of outputs per controller."""
    if args.all:
        return _compare_all(args)
    original, sc, applied = _scenario(args, ("default", "paper"))
    out = Path(args.out or Path("out") / f"compare-{sc.name}")
    with run_folder(out, {"command": "compare", "scenario": sc.name, "seeds": args.seeds or 1,
                          "samples": sc.samples}) as folder:   # --out checked before any run
        figures = _compare_into(folder.stage, args, original, sc, applied)
        folder.commit("ok")
    print(f"wrote {out / 'compare.json'}, " + ", ".join(str(folder.final(f)) for f in figures)
          + f", {out / STATUS_FILE} and one folder per controller")
    return 0


def _compare_into(out: Path, args, original, sc, applied) -> list[Path]:
    """Run every controller on ``sc`` and write the compare folder's files into ``out`` (a staging folder)."""
    seeds = args.seeds or 1
    note = _window_note(original, sc)
    if note:
        print(f"note: {note['why']}")
    print(f"scenario {sc.name}: rms(e)/floor per channel over [{sc.window[0]}, {sc.window[1]}), "
          f"worst over {seeds} seed(s)")
    tuned, baseline = _pi_baseline(sc, args.pi)
    scenarios = {v: (tuned if v == "pi" else sc) for v in VARIANTS}
    print(f"{'controller':>12}  " + "  ".join(f"{'ch' + str(i + 1):>7}" for i in range(sc.n)))
    summary = {}
    for variant in VARIANTS:
        worst = np.zeros(sc.n)
        diverged = False
        for seed in range(seeds):
            run = run_scenario(scenarios[variant], variant, seed, args.backend or "fmu",
                               fmu_backend=args.fmu_backend)
            if run.error:   # an FMU crashed, hung or refused its set-up: no comparison, the previous folder kept
                raise MasterError(f"compare, controller {variant}, seed {seed}: {run.error}")
            record = run_record(run, original, applied)
            if seed == 0:
                write_files(run, out / variant, record, args.format)
            if run.diverged:
                diverged = True
                break
            worst = np.maximum(worst, [np.nan if c["ratio_to_floor"] is None else c["ratio_to_floor"]
                                       for c in record["channels"]])
        summary[variant] = None if diverged else [None if not np.isfinite(w) else float(w) for w in worst]
        cells = "  diverged" if diverged else "  ".join(_num(w, ".3f", 7) for w in summary[variant])
        print(f"{variant:>12}  {cells}")
    with atomic_write(out / "compare.json") as fh:
        fh.write(json.dumps({"scenario": sc.name, "seeds": seeds, "samples": sc.samples, "window": list(sc.window),
                             "window_moved": note, "settings": applied, "pi_baseline": baseline,
                             "ratio_to_floor": summary}, indent=2) + "\n")
    return plot_compare(out, args.span, args.format)


def _compare_all(args) -> int:
    """``compare --all``: a small sweep (every shipped scenario x controller x seed) on Dask."""
    if args.settings:
        raise ValueError("--set does not combine with --all; write a sweep file with a [grid] table "
                         "(see scenarios/sweeps/) and run hyperstable sweep")
    if args.span is not None:
        raise ValueError("--span does not combine with --all (compare --all draws no outputs figure); "
                         "run compare on one scenario")
    out = check_out(args.out or Path("out") / "compare-all")
    return compare_all(args.seeds or 5, args.samples, out, args.backend or "auto", args.workers,
                       args.scheduler, pi=args.pi)


def _plot(args) -> int:
    """Read result.csv and metrics.json (a simulate folder) or compare.json and the controllers'
    result.csv (a compare folder) and draw the figures again; nothing is simulated."""
    folder = Path(args.folder)
    compare = (folder / "compare.json").is_file()
    if not compare and not (folder / "result.csv").is_file():
        raise ValueError(f"{folder}: holds neither result.csv (a simulate folder) nor compare.json "
                         f"(a compare folder)")
    if not compare and args.span is not None:
        raise ValueError(f"--span applies to compare folders; {folder} is a simulate folder (its figures "
                         f"show the whole run, with a zoom column)")

    def draw(into: Path) -> list[Path]:
        if compare:
            return plot_compare(folder, args.span, args.format, out=into)
        return plot_run(folder / "result.csv", into, fmt=args.format, meta=read_meta(folder / "result.csv"))
    status = folder_status(folder)
    if status is None:      # a folder of an earlier version, without status.json: each figure atomically
        files = draw(folder)
    elif status.get("status") not in TRUSTED:
        raise ValueError(f"{folder}: marked {status.get('status')!r} in {STATUS_FILE} (a run was stopped while it "
                         f"renamed its files into place: they may come from two runs); run it again")
    else:                   # the new figures join the run's files, status.json updated
        with run_folder(folder, status.get("run")) as staged:
            files = [staged.final(f) for f in draw(staged.stage)]
            staged.commit(status["status"], status.get("message", ""), merge=True)
    print("wrote " + ", ".join(str(f) for f in files))
    return 0


def _first_sentence(text: str) -> str:
    head = text.split(". ")[0].split("; ")[0].rstrip(".")
    return head if len(head) <= 90 else head[:87] + "..."


def _list(args) -> int:
    """The scenario files shipped in the scenarios folder; give a name to simulate, compare or
    export ssp."""
    print(f"{'scenario':<16} {'plant':<16} {'ch':>2} {'samples':>7} {'Ts [s]':>6}  description")
    for name in names():
        sc = load(SCENARIO_DIR / f"{name}.toml")
        plant = sc.plant if sc.plant_fmu is None else Path(sc.plant).name
        print(f"{name:<16} {plant:<16} {sc.n:>2} {sc.samples:>7} {sc.Ts:>6g}  "
              f"{printable(_first_sentence(sc.description))}")
    print(f"files in {SCENARIO_DIR}; 'hyperstable simulate NAME' runs one, 'hyperstable compare NAME' "
          f"compares the controllers on it")
    return 0


def source_checkout(folder: Path = SCENARIO_DIR) -> bool:
    """True when ``folder`` (the scenarios package) is part of a source checkout, not an installed package."""
    folder = Path(folder).resolve()
    installed = any(part in ("site-packages", "dist-packages") for part in folder.parts)
    return not installed and (folder.parent / "pyproject.toml").is_file()


def _references(args) -> int:
    if not args.check and not source_checkout(SCENARIO_DIR):
        raise ValueError(f"{SCENARIO_DIR / 'data'} belongs to an installed package, not a source checkout: "
                         f"'hyperstable references' rewrites it only in a checkout of the project "
                         f"(git clone, then pip install -e .); 'hyperstable references --check' works here")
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
