"""``hyperstable sweep``: Monte Carlo studies and grids of settings, on Dask.

A sweep file (:mod:`scenarios.studies.sweep_spec`) names scenarios, controller
variants, seeds and a grid of ``ControllerConfig`` settings and plant
parameters; the runs are their product.  Every run is a Dask task
(:mod:`scenarios.studies.sweep_exec`) on a local cluster of ``--workers`` processes or
on the cluster of ``--scheduler``; the rows land in ``DIR/rows/`` and
``DIR/runs.parquet`` as runs finish, then ``DIR/summary.csv`` and the figures
are written (:mod:`scenarios.studies.sweep_results`).  Started again on the same
``--out``, a sweep runs only the runs that have no row file.

``compare_all`` is ``hyperstable compare --all`` as a small sweep, and
``sweep_speedup`` the benchmark of a 40-run sweep on 2 workers against the same
runs one after another.
"""
from __future__ import annotations

import json
import math
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from controller_fmu.commands import add_command

from ..cosim.files import atomic_write, check_out
from ..scenario.runner import VARIANTS, run_scenario
from ..scenario.spec import names
from .pi_tuning import PI_SOURCES, pi_baseline
from .sweep_exec import dask_client, pending, run_sweep
from .sweep_results import format_summary, plot_sweep, summarize, write_summary
from .sweep_spec import BACKENDS, SweepSpec, check_backend, load_sweep, make_sweep

__all__ = ["add_parser", "sweep", "compare_all", "sweep_speedup", "SWEEP_DIR"]

#: The example sweep files.
SWEEP_DIR = Path(__file__).resolve().parents[1] / "sweeps"


def add_parser(sub) -> None:
    """Register ``hyperstable sweep``."""
    s = add_command(sub, "sweep", _execute, "run a sweep file (scenarios x controllers x seeds x grid) on Dask")
    s.add_argument("spec", help="sweep file (.toml); examples in scenarios/sweeps/")
    s.add_argument("--out", default=None, help="results folder (default out/sweep-<name>)")
    s.add_argument("--workers", type=int, default=None,
                   help="worker processes of the local cluster (default: the machine's cores)")
    s.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on an existing Dask cluster (tcp://host:port) instead of a local one")
    s.add_argument("--backend", choices=BACKENDS, default=None,
                   help="instead of the file's backend (default auto: native for a registry plant, fmu for a "
                        "plant FMU; the rows of fmu and native are equal)")
    s.add_argument("--retry-failed", action="store_true", help="also redo the runs whose row is failed")
    s.add_argument("--no-progress", action="store_true", help="no progress line")
    s.add_argument("--pi", choices=PI_SOURCES, default="tuned",
                   help="gains of the pi controller: tuned on each scenario (default, as compare) or the "
                        "scenario file's [baseline] table")


def with_pi_baseline(spec: SweepSpec, pi: str = "tuned") -> SweepSpec:
    """``spec`` with the PI baseline's gains in each scenario (:func:`scenarios.studies.pi_tuning.pi_baseline`:
    tuned on the scenario as the sweep runs it, before its grid, or its ``[baseline]`` table), when
    the sweep runs the ``pi`` controller: the same PI as ``compare``."""
    if "pi" not in spec.controllers:
        return spec
    scenarios = []
    for sc in spec.scenarios:
        gains = pi_baseline(sc if spec.samples is None else sc.shortened(spec.samples), pi)[0].baseline
        print(f"PI baseline of {sc.name} ({pi}): " + ", ".join(f"{k} = {' '.join(f'{v:.4g}' for v in gains[k])}"
                                                               for k in ("kp", "ki")))
        scenarios.append(replace(sc, baseline=gains))
    return replace(spec, scenarios=tuple(scenarios))


def sweep(spec: SweepSpec, out, workers: int | None = None, scheduler: str | None = None,
          retry_failed: bool = False, progress: bool = True, pi: str = "tuned"):
    """Run ``spec`` into ``out``, then write the summary and the figures; the ``pi`` controller
    runs the PI baseline of :func:`with_pi_baseline` (``pi``: ``tuned`` or ``scenario``).

    Returns
    -------
    outcome : SweepOutcome
    summary : list of dict
        :func:`~scenarios.studies.sweep_results.summarize` of every row of the sweep.
    files : list of Path
        ``runs.parquet``, ``summary.csv`` and the figures.
    """
    if workers is not None and workers < 1:
        raise ValueError(f"--workers {workers}: allowed: >= 1")
    out = Path(out)
    spec = with_pi_baseline(spec, pi)
    if pending(spec, out, retry_failed):
        with dask_client(workers, scheduler) as client:
            outcome = run_sweep(spec, out, client, retry_failed=retry_failed, progress=progress)
    else:   # nothing to run: no cluster
        outcome = run_sweep(spec, out, None, retry_failed=retry_failed, progress=False)
    summary = summarize(outcome.rows)
    files = [outcome.runs_path, write_summary(summary, out)] + plot_sweep(outcome.runs_path, out)
    return outcome, summary, files


def _execute(args) -> int:
    """Runs every run of a sweep file as a Dask task, on a local cluster of --workers processes
    or on the cluster of --scheduler; writes DIR/runs.parquet (one row a run), DIR/summary.csv
    and figures. Started again on the same --out it runs only the runs that have no row in
    DIR/rows/ (delete a row file to redo that run)."""
    spec = load_sweep(args.spec)
    if args.backend is not None:
        spec = replace(spec, backend=check_backend(args.spec, args.backend, spec.scenarios, "--backend"))
    out = check_out(args.out or Path("out") / f"sweep-{spec.name}")
    total = len(spec.runs())
    print(f"sweep {spec.name}: {total} runs ({len(spec.scenarios)} scenarios x {len(spec.controllers)} "
          f"controllers x {len(spec.seeds)} seeds x {total // max(1, len(spec.scenarios) * len(spec.controllers) * len(spec.seeds))} "
          f"grid points), results in {out}")
    outcome, summary, files = sweep(spec, out, args.workers, args.scheduler, args.retry_failed,
                                    not args.no_progress, args.pi)
    print(f"ran {len(outcome.ran)} run(s); {total - len(outcome.ran)} already had a row")
    print("worst rms(e)/floor over channels, per run; worst and median over the runs:")
    print(format_summary(summary))
    print("wrote " + ", ".join(str(f) for f in files))
    return 1 if any(r["status"] == "failed" for r in outcome.rows) else 0


def compare_all(seeds: int = 5, samples: int | None = None, out=None, backend: str = "auto",
                workers: int | None = None, scheduler: str | None = None, scenarios=None, pi: str = "tuned") -> int:
    """``hyperstable compare --all`` as a sweep: every shipped scenario x controller x seed.

    Prints the table of the worst ``rms(e)/floor`` over channels and seeds and
    writes ``compare_all.json`` (same format as before) beside the sweep's
    results in ``out`` (default ``out/compare-all``); the PI is ``compare``'s
    (``pi``: tuned on each scenario, or its ``[baseline]``).  Returns 1 when the
    ``default`` controller diverged on a scenario, else 0.  ``scenarios``:
    names or files (default: every shipped scenario).
    """
    out = Path(out or Path("out") / "compare-all")
    data = {"name": "compare-all", "scenarios": list(scenarios or names()), "controllers": list(VARIANTS),
            "seeds": {"start": 0, "stop": seeds}, "backend": backend}
    if samples is not None:
        data["samples"] = samples
    spec = make_sweep(data, "compare --all")
    outcome, summary, _files = sweep(spec, out, workers, scheduler, progress=True, pi=pi)
    cell = {(s["scenario"], s["controller"]): s for s in summary}
    print(f"worst rms(e)/floor over all channels and {seeds} seed(s), evaluation window of each scenario")
    print(f"{'scenario':>16}  {'step-like':>9}  " + "  ".join(f"{v:>10}" for v in VARIANTS))
    table = {}
    for sc in spec.scenarios:
        row = {}
        for v in VARIANTS:
            s = cell[(sc.name, v)]
            row[v] = math.nan if s["failed"] and not s["diverged"] else s["worst_ratio_to_floor"]
        table[sc.name] = {"step_like": sc.step_like, **row}
        texts = ["failed" if cell[(sc.name, v)]["failed"] and not cell[(sc.name, v)]["diverged"] else
                 ("diverged" if math.isinf(w) else ("bounded" if math.isnan(w) else f"{w:.3f}"))
                 for v, w in row.items()]
        print(f"{sc.name:>16}  {'yes' if sc.step_like else 'no':>9}  " + "  ".join(f"{t:>10}" for t in texts))
    finite = {k: {kk: (None if isinstance(vv, float) and not math.isfinite(vv) else vv) for kk, vv in v.items()}
              for k, v in table.items()}
    with atomic_write(out / "compare_all.json") as fh:
        fh.write(json.dumps({"seeds": seeds, "table": finite}, indent=2) + "\n")
    bad = [n for n, r in table.items() if math.isinf(r["default"])]
    print(f"wrote {out}/compare_all.json, {out}/runs.parquet, {out}/summary.csv"
          + (f"; default diverged on {', '.join(bad)}" if bad else ""))
    return 1 if bad else 0


def sweep_speedup(runs: int = 40, workers: int = 2, samples: int = 10000, scenario: str = "paper") -> dict:
    """A sweep of ``runs`` seeds on ``workers`` local workers against the same runs one after another.

    The FMUs are exported first (the cache is warm for both).  The sweep's time
    includes starting and closing its local cluster; the serial time is
    ``run_scenario`` of every run in this process.

    Returns
    -------
    dict
        ``runs``, ``workers``, ``samples``, ``scenario``, ``serial_s``,
        ``sweep_s``, ``ratio`` (``sweep_s / serial_s``), ``cluster_start_s``
        (starting the cluster alone, measured separately) and
        ``metrics_equal`` (every run's ratio equal in both).
    """
    spec = make_sweep({"name": "speedup", "scenarios": [scenario], "controllers": ["default"],
                       "seeds": {"start": 0, "stop": runs}, "samples": samples, "backend": "fmu"},
                      "sweep_speedup")   # the serial runs' backend: the ratio is that of the cluster alone
    plan = spec.runs()
    for r in plan:   # export every FMU now: neither timing pays for it
        run_scenario(r.scenario.shortened(2), r.controller, r.seed)
    t = time.perf_counter()
    serial = {r.run_id: run_scenario(r.scenario, r.controller, r.seed).metrics for r in plan}
    serial_s = time.perf_counter() - t
    with tempfile.TemporaryDirectory(prefix="hyperstable_speedup_") as tmp:
        t = time.perf_counter()
        with dask_client(workers):
            cluster_start_s = time.perf_counter() - t
        t = time.perf_counter()
        with dask_client(workers) as client:
            outcome = run_sweep(spec, Path(tmp) / "sweep", client, progress=False)
        sweep_s = time.perf_counter() - t
    equal = all(row["status"] == "ok" and row["ratio_to_floor_1"] == serial[row["run_id"]]["channels"][0]["ratio_to_floor"]
                for row in outcome.rows) and len(outcome.rows) == len(plan)
    return {"runs": runs, "workers": workers, "samples": samples, "scenario": scenario,
            "serial_s": serial_s, "sweep_s": sweep_s, "ratio": sweep_s / serial_s,
            "cluster_start_s": cluster_start_s, "metrics_equal": bool(equal)}
