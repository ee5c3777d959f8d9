"""``hyperstable sweep``: sweep files, a real Dask cluster, resumable Parquet results.

The cluster tests start ``dask scheduler`` and ``dask worker`` processes on
127.0.0.1 (no dashboards, no nannies, so a SIGKILL is a real worker death) and
stop them in fixture finalizers.  The FMU cache of this process and of the
workers is a temporary folder; the FMUs are exported here before any sweep, so
that workers never race on the cache.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

import pyarrow.parquet as pq  # noqa: E402

from scenarios.examples.tank2_fmu import build_tank2  # noqa: E402
from scenarios.scenario.runner import run_scenario  # noqa: E402
from scenarios.scenario.spec import find  # noqa: E402
from scenarios.studies import sweep as sweep_mod  # noqa: E402
from scenarios.studies.sweep_spec import PLANT_PREFIX, SweepError, load_sweep, make_sweep  # noqa: E402

BIN = Path(sys.executable).parent
METRICS = ("rms_error", "floor_rms", "ratio_to_floor", "iae", "max_abs_error_bedding_in")
SWEEP_24 = {"name": "t24", "scenarios": ["paper", "narendra"], "controllers": ["default", "no-network"],
            "seeds": {"start": 0, "stop": 6}, "samples": 400}


# ----------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """XDG_CACHE_HOME of this process (restored after the module) and of every worker."""
    folder = tmp_path_factory.mktemp("xdg_cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_CACHE_HOME", str(folder))
        mp.setenv("MPLBACKEND", "Agg")
        yield folder


class Cluster:
    """A scheduler and workers as processes on 127.0.0.1."""

    def __init__(self, folder: Path, env: dict, workers: int):
        self.folder, self.env, self.procs, self.workers = folder, env, [], []
        sched_file = folder / "scheduler.json"
        self._start("scheduler", [str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
                                  "--no-dashboard", "--scheduler-file", str(sched_file)])
        deadline = time.monotonic() + 60
        while not sched_file.exists() or not sched_file.read_text().strip():
            self._check_alive(deadline)
            time.sleep(0.1)
        time.sleep(0.2)
        self.address = json.loads(sched_file.read_text())["address"]
        for i in range(workers):
            self.workers.append(self._start(f"worker{i}", [
                str(BIN / "dask"), "worker", self.address, "--nworkers", "1", "--nthreads", "1",
                "--host", "127.0.0.1", "--no-dashboard", "--no-nanny", "--name", f"w{i}"]))
        from distributed import Client
        with Client(self.address, timeout="30s") as client:
            client.wait_for_workers(workers, timeout=90)

    def _start(self, name: str, cmd: list) -> subprocess.Popen:
        log = (self.folder / f"{name}.log").open("w")
        p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=self.env, cwd=self.folder,
                             start_new_session=True)
        log.close()
        self.procs.append(p)
        return p

    def _check_alive(self, deadline: float) -> None:
        if time.monotonic() > deadline or any(p.poll() is not None for p in self.procs):
            logs = "\n".join(f.read_text()[-2000:] for f in self.folder.glob("*.log"))
            raise RuntimeError(f"the Dask cluster did not start:\n{logs}")

    def stop(self) -> None:
        for p in reversed(self.procs):
            if p.poll() is None:
                p.terminate()
        for p in self.procs:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=15)


def _cluster(tmp_path_factory, cache, workers=2) -> Cluster:
    env = dict(os.environ, XDG_CACHE_HOME=str(cache), MPLBACKEND="Agg", PYTHONPATH=str(Path(__file__).parents[1]))
    return Cluster(tmp_path_factory.mktemp("dask"), env, workers)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory, cache):
    c = _cluster(tmp_path_factory, cache)
    try:
        yield c
    finally:
        c.stop()


def _cli(argv: list) -> int:
    """``hyperstable ARGV``: the project's command, with ``sweep`` registered from this module."""
    from hyperstable import cli
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    if "sweep" not in sub.choices:
        sweep_mod.add_parser(sub)
    args = parser.parse_args(argv)
    try:
        return int(args.execute(args) or 0)
    except (ValueError, OSError) as exc:   # as hyperstable's main reports them
        print(f"hyperstable: error: {exc}", file=sys.stderr)
        return 2


def _rows(path: Path) -> dict:
    return {r["run_id"]: r for r in pq.read_table(path).to_pylist()}


@pytest.fixture(scope="module")
def simulated(tmp_path_factory, cache):
    """metrics.json of ``hyperstable simulate`` for every run of SWEEP_24 (exports the FMUs too)."""
    folder = tmp_path_factory.mktemp("simulate")
    out = {}
    for run in make_sweep(SWEEP_24).runs():
        target = folder / run.run_id
        _cli(["simulate", run.scenario.name, "--samples", "400", "--seed", str(run.seed),
              "--controller", run.controller, "--out", str(target)])
        out[run.run_id] = json.loads((target / "metrics.json").read_text())
    return out


@pytest.fixture(scope="module")
def finished(tmp_path_factory, cluster, simulated):
    """SWEEP_24 run once through ``hyperstable sweep --scheduler``."""
    folder = tmp_path_factory.mktemp("sweep24")
    spec_file = folder / "t24.toml"
    spec_file.write_text('name = "t24"\nscenarios = ["paper", "narendra"]\n'
                         'controllers = ["default", "no-network"]\nseeds = {start = 0, stop = 6}\nsamples = 400\n')
    out = folder / "out"
    assert _cli(["sweep", str(spec_file), "--out", str(out), "--scheduler", cluster.address, "--no-progress"]) == 0
    return spec_file, out


# -------------------------------------------------------------- cluster tests
def test_every_row_equals_simulate(finished, simulated):
    _spec, out = finished
    rows = _rows(out / "runs.parquet")
    assert len(rows) == 24 and set(rows) == set(simulated)
    for rid, m in simulated.items():
        row = rows[rid]
        assert (row["scenario"], row["controller"], row["seed"], row["samples"]) == \
            (m["scenario"], m["controller"], m["seed"], m["samples"])
        assert row["status"] == "ok" and row["message"] == "" and row["wall_s"] > 0
        assert row["worker"].startswith("tcp://127.0.0.1:")
        assert m["channels"] and set(METRICS) <= set(m["channels"][0])
        for i, ch in enumerate(m["channels"], start=1):
            for name, value in ch.items():   # every per-channel metric of metrics.json
                expected = value if value is None or isinstance(value, (int, float)) else json.dumps(value)
                assert row[f"{name}_{i}"] == expected, (rid, name, i, row[f"{name}_{i}"], value)
        assert row["worst_ratio_to_floor"] == max(ch["ratio_to_floor"] for ch in m["channels"])
    # narendra has one channel: its second-channel columns are empty
    assert all(r["ratio_to_floor_2"] is None for r in rows.values() if r["scenario"] == "narendra")
    assert len({r["worker"] for r in rows.values()}) == 2   # both workers ran runs


def test_summary_and_figures(finished):
    _spec, out = finished
    rows = list(_rows(out / "runs.parquet").values())
    with (out / "summary.csv").open() as fh:
        summary = list(csv.DictReader(fh))
    assert len(summary) == 4
    for s in summary:
        ratios = [r["worst_ratio_to_floor"] for r in rows
                  if (r["scenario"], r["controller"]) == (s["scenario"], s["controller"])]
        assert int(s["runs"]) == int(s["ok"]) == 6
        assert float(s["worst_ratio_to_floor"]) == max(ratios)
        assert float(s["median_ratio_to_floor"]) == pytest.approx(float(np.median(ratios)), rel=1e-15)
    assert (out / "ratio_box.png").stat().st_size > 1000


def test_rerun_does_nothing_and_deleted_rows_are_redone(finished, cluster, capsys):
    spec_file, out = finished
    before = _rows(out / "runs.parquet")
    mtimes = {p.name: p.stat().st_mtime_ns for p in (out / "rows").glob("[0-9a-f]*.parquet")}
    outcome, _s, _f = sweep_mod.sweep(load_sweep(spec_file), out, scheduler=cluster.address, progress=False)
    assert outcome.ran == []
    assert {p.name: p.stat().st_mtime_ns for p in (out / "rows").glob("[0-9a-f]*.parquet")} == mtimes
    gone = sorted(before)[:3]
    for rid in gone:
        (out / "rows" / f"{rid}.parquet").unlink()
    assert _cli(["sweep", str(spec_file), "--out", str(out), "--scheduler", cluster.address, "--no-progress"]) == 0
    assert "ran 3 run(s); 21 already had a row" in capsys.readouterr().out
    after = _rows(out / "runs.parquet")
    assert set(after) == set(before)
    changed = {rid for rid in after if after[rid]["wall_s"] != before[rid]["wall_s"]}
    assert changed == set(gone)   # exactly the three deleted runs ran again
    for rid in gone:
        assert after[rid]["ratio_to_floor_1"] == before[rid]["ratio_to_floor_1"]


def test_a_sweep_on_each_backend_gives_the_same_metrics(cluster, tmp_path):
    """The same small sweep on fmu (the master) and native (the compiled loop): equal rows but for
    the run's own columns (backend, wall_s, worker); the default backend is native for registry plants."""
    data = {"scenarios": ["paper", "narendra", "coupled3"], "controllers": ["default", "pi"], "seeds": [0, 1],
            "samples": 300}
    assert {r.backend for r in make_sweep(data, tmp_path / "auto.toml").runs()} == {"native"}
    rows = {}
    for backend in ("fmu", "native"):
        spec = make_sweep(dict(data, backend=backend), tmp_path / f"{backend}.toml")
        if backend == "fmu":
            for r in spec.runs():   # export here: the workers never race on the FMU cache
                run_scenario(r.scenario.shortened(2), r.controller, r.seed)
        outcome, _s, _f = sweep_mod.sweep(spec, tmp_path / backend, scheduler=cluster.address, progress=False)
        rows[backend] = _rows(tmp_path / backend / "runs.parquet")
        assert len(rows[backend]) == 12 and {r["backend"] for r in rows[backend].values()} == {backend}
    assert set(rows["fmu"]) == set(rows["native"])      # the id leaves the backend out
    own = {"backend", "wall_s", "worker"}
    for rid, a in rows["fmu"].items():
        b = rows["native"][rid]
        assert a["status"] == "ok" and set(a) == set(b)
        assert {k: v for k, v in a.items() if k not in own} == {k: v for k, v in b.items() if k not in own}, rid
    assert pq.read_table(tmp_path / "native" / "runs.parquet").column_names[:6] == \
        ["run_id", "scenario", "controller", "seed", "samples", "backend"]


def test_a_plant_fmu_runs_on_the_master_and_native_is_refused_for_it(tmp_path, capsys):
    build_tank2(tmp_path / "Tank2.fmu")
    shutil.copy(find("paper").path.parent / "examples" / "tank2.toml", tmp_path / "tank2.toml")
    data = {"scenarios": ["tank2.toml", "paper"], "samples": 20}
    runs = make_sweep(data, tmp_path / "s.toml").runs()
    assert {r.scenario.name: r.backend for r in runs} == {"tank2": "fmu", "paper": "native"}
    for backend in ("native", "inprocess"):
        with pytest.raises(SweepError, match=f"backend = '{backend}': scenario 'tank2' has a plant FMU"):
            make_sweep(dict(data, backend=backend), tmp_path / "s.toml")
    (tmp_path / "s.toml").write_text('scenarios = ["tank2.toml"]\nsamples = 20\n')
    assert _cli(["sweep", str(tmp_path / "s.toml"), "--backend", "native", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "s.toml: --backend = 'native': scenario 'tank2' has a plant FMU" in err
    assert not (tmp_path / "o").exists()


def test_grid_of_controller_settings_and_plant_parameters(cluster, tmp_path):
    spec = make_sweep({"scenarios": ["paper"], "seeds": [0], "samples": 400,
                       "grid": {"eta": [0.05, 0.3]}, "plant_grid": {"b1": [0.4, 0.5]}}, tmp_path / "g.toml")
    runs = spec.runs()
    assert len(runs) == 4 and spec.grid_columns == ["eta", "plant.b1"]
    base = find("paper").shortened(400)
    expected = {}
    for r in runs:   # in-process, which also exports the FMUs before the workers need them
        sc = replace(base, overrides={"eta": r.grid["eta"]}, plant_params={"b1": r.grid[PLANT_PREFIX + "b1"]})
        expected[r.run_id] = run_scenario(sc, "default", 0).metrics["channels"][0]["ratio_to_floor"]
    outcome, _s, files = sweep_mod.sweep(spec, tmp_path / "out", scheduler=cluster.address, progress=False)
    got = {r["run_id"]: r for r in outcome.rows}
    assert {rid: got[rid]["ratio_to_floor_1"] for rid in expected} == expected
    assert len(set(expected.values())) == 4   # every grid point is a different run
    assert {(r["eta"], r["plant.b1"]) for r in got.values()} == {(0.05, 0.4), (0.05, 0.5), (0.3, 0.4), (0.3, 0.5)}
    assert {f.name for f in files} >= {"ratio_box.png", "ratio_vs_eta.png", "ratio_vs_plant_b1.png"}


def test_a_run_that_raises_or_times_out_is_a_failed_row(cluster, tmp_path):
    (tmp_path / "ref.csv").write_text("r1,r2\n1.0,0.5\n0.8,0.5\n")      # valid when the sweep file is read ..
    text = find("paper").path.read_text().replace('name = "paper"', 'name = "badcsv"', 1)
    head, _sep, _refs = text.partition("[[reference]]")
    (tmp_path / "badcsv.toml").write_text(head + '[[reference]]\nkind = "csv"\nfile = "ref.csv"\ncolumn = "r1"\n\n'
                                                 '[[reference]]\nkind = "csv"\nfile = "ref.csv"\ncolumn = "r2"\n')
    spec = make_sweep({"scenarios": ["badcsv.toml", "paper"], "seeds": [0], "samples": 400}, tmp_path / "s.toml")
    (tmp_path / "ref.csv").unlink()                                      # .. gone when the run reads it
    outcome, summary, _f = sweep_mod.sweep(spec, tmp_path / "out", scheduler=cluster.address, progress=False)
    by = {r["scenario"]: r for r in outcome.rows}
    assert by["badcsv"]["status"] == "failed"
    assert "ref.csv" in by["badcsv"]["message"] and "Error" in by["badcsv"]["message"]
    assert by["paper"]["status"] == "ok"
    assert [s["failed"] for s in summary] == [1, 0]
    slow = make_sweep({"scenarios": ["paper"], "seeds": [0], "samples": 20000, "timeout": 0.3, "backend": "fmu"},
                      tmp_path / "t.toml")   # the master: a run of seconds (native would end in the timeout)
    outcome, _s, _f = sweep_mod.sweep(slow, tmp_path / "slow", scheduler=cluster.address, progress=False)
    (row,) = outcome.rows
    assert row["status"] == "failed" and row["message"] == "timed out after 0.3 s (the sweep's timeout)"
    assert 0.3 <= row["wall_s"] < 5


def test_retry_failed_reruns_the_failed_rows_only(cluster, tmp_path, capsys):
    """A failed row stays failed on a plain rerun (it has a row); --retry-failed runs it again, and
    only it, once the cause is gone."""
    ref = tmp_path / "ref.csv"
    ref.write_text("r1,r2\n1.0,0.5\n0.8,0.5\n")
    text = find("paper").path.read_text().replace('name = "paper"', 'name = "badcsv"', 1)
    head, _sep, _refs = text.partition("[[reference]]")
    (tmp_path / "badcsv.toml").write_text(head + '[[reference]]\nkind = "csv"\nfile = "ref.csv"\ncolumn = "r1"\n\n'
                                                 '[[reference]]\nkind = "csv"\nfile = "ref.csv"\ncolumn = "r2"\n')
    spec_file = tmp_path / "s.toml"
    spec_file.write_text('name = "retry"\nscenarios = ["badcsv.toml", "paper"]\nseeds = [0]\nsamples = 400\n')
    out = tmp_path / "out"
    spec = load_sweep(spec_file)
    ref.unlink()                                      # the CSV reference is gone when the run reads it
    outcome, _s, _f = sweep_mod.sweep(spec, out, scheduler=cluster.address, progress=False)
    by = {r["scenario"]: r for r in outcome.rows}
    assert (by["badcsv"]["status"], by["paper"]["status"]) == ("failed", "ok")
    files = {rid: (out / "rows" / f"{rid}.parquet").stat().st_mtime_ns for rid in (r["run_id"] for r in outcome.rows)}
    ref.write_text("r1,r2\n" + "1.0,0.5\n" * 200 + "0.8,0.5\n" * 200)   # the cause is gone
    argv = ["sweep", str(spec_file), "--out", str(out), "--scheduler", cluster.address, "--no-progress"]
    assert _cli(argv) == 1                           # a failed row is a row: nothing ran, still failed
    assert "ran 0 run(s); 2 already had a row" in capsys.readouterr().out
    assert {rid: (out / "rows" / f"{rid}.parquet").stat().st_mtime_ns for rid in files} == files
    assert _cli(argv + ["--retry-failed"]) == 0
    assert "ran 1 run(s); 1 already had a row" in capsys.readouterr().out
    after = {r["scenario"]: r for r in _rows(out / "runs.parquet").values()}
    assert after["badcsv"]["status"] == "ok" and after["badcsv"]["message"] == ""
    assert after["paper"] == by["paper"]              # the ok row was not run again
    assert (out / "rows" / f"{by['paper']['run_id']}.parquet").stat().st_mtime_ns == files[by["paper"]["run_id"]]
    assert (out / "rows" / f"{by['badcsv']['run_id']}.parquet").stat().st_mtime_ns != files[by["badcsv"]["run_id"]]


def _row_files(out: Path) -> int:
    return len(list((out / "rows").glob("[0-9a-f]*.parquet"))) if (out / "rows").exists() else 0


def test_killing_a_worker_loses_no_run(tmp_path_factory, cache, simulated, tmp_path):
    c = _cluster(tmp_path_factory, cache)
    try:
        spec = make_sweep(dict(SWEEP_24, samples=3000, backend="fmu"))   # same FMUs as `simulated`, longer runs
        out = tmp_path / "out"
        result = {}
        t = threading.Thread(target=lambda: result.update(
            zip(("outcome", "summary", "files"), sweep_mod.sweep(spec, out, scheduler=c.address, progress=False))))
        t.start()
        deadline = time.monotonic() + 120
        while _row_files(out) < 4:
            assert time.monotonic() < deadline and t.is_alive()
            time.sleep(0.05)
        done_at_kill = _row_files(out)
        os.kill(c.workers[0].pid, signal.SIGKILL)
        t.join(timeout=180)
        assert not t.is_alive() and "outcome" in result
        assert done_at_kill < 24
        rows = _rows(out / "runs.parquet")
        assert len(rows) == 24 and all(r["status"] == "ok" for r in rows.values())
        assert len(list((out / "rows").glob("[0-9a-f]*.parquet"))) == 24
        assert c.workers[0].wait(timeout=10) == -signal.SIGKILL
    finally:
        c.stop()


def test_compare_all_is_a_sweep(cluster, tmp_path, capsys):
    for name in ("paper", "narendra", "coupled3"):   # export first
        for v in ("default", "paper", "no-network", "pi"):
            run_scenario(find(name).shortened(300), v, 0)
    names = ["paper", "narendra", "coupled3"]   # three scenarios keep the test short
    code = sweep_mod.compare_all(seeds=1, samples=300, out=tmp_path, scheduler=cluster.address, scenarios=names)
    text = capsys.readouterr().out
    data = json.loads((tmp_path / "compare_all.json").read_text())
    rows = list(_rows(tmp_path / "runs.parquet").values())
    assert len(rows) == 12 and set(data["table"]) == set(names)
    for r in rows:
        value = data["table"][r["scenario"]][r["controller"]]
        assert value == (None if r["status"] == "diverged" else r["worst_ratio_to_floor"])
    assert code == (1 if any(data["table"][n]["default"] is None for n in names) else 0)
    assert "paper" in text and "coupled3" in text


# ------------------------------------------------------------- sweep files
def _write(tmp_path, text: str) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, key, value", [
    ('scenarios = ["paper"]\ncontrolers = ["default"]\n', "controlers", "['default']"),
    ('scenarios = ["paper"]\ncontrollers = ["best"]\n', "controllers", "'best'"),
    ('scenarios = ["nowhere"]\n', "scenarios", "'nowhere'"),
    ('scenarios = ["paper"]\nseeds = {start = 5, stop = 2}\n', "seeds.stop", "2"),
    ('scenarios = ["paper"]\nseeds = [0, -1]\n', "seeds", "-1"),
    ('scenarios = ["paper"]\nsamples = 1\n', "samples", "1"),
    ('scenarios = ["paper"]\n[grid]\netta = [0.1]\n', "grid.etta", "[0.1]"),
    ('scenarios = ["paper"]\n[grid]\neta = 0.1\n', "grid.eta", "0.1"),
    ('scenarios = ["paper"]\n[grid]\nforgetting = [0.99, 1.5]\n', "forgetting", "1.5"),
    ('scenarios = ["paper"]\n[plant_grid]\nb9 = [0.1]\n', "plant_grid.b9", "[0.1]"),
    ('scenarios = ["paper"]\ntimeout = -1\n', "timeout", "-1"),
    ('scenarios = ["paper"]\nbackend = "gpu"\n', "backend", "'gpu'"),
])
def test_bad_sweep_file_is_a_one_line_error(tmp_path, capsys, text, key, value):
    path = _write(tmp_path, text)
    with pytest.raises(SweepError) as info:
        load_sweep(path)
    msg = str(info.value)
    assert "\n" not in msg and str(path) in msg and key in msg and value in msg, msg
    assert _cli(["sweep", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(path) in err and key in err
    assert not (tmp_path / "o").exists()


def test_unknown_grid_key_lists_the_allowed_settings(tmp_path):
    with pytest.raises(SweepError, match=r"allowed: y_lags, u_lags, .*eta.*forgetting"):
        load_sweep(_write(tmp_path, 'scenarios = ["paper"]\n[grid]\nseed = [1, 2]\n'))


def test_runs_are_the_product_with_stable_distinct_ids(tmp_path):
    data = {"scenarios": ["paper", "narendra"], "controllers": ["default", "pi"],
            "seeds": {"start": 3, "stop": 6}, "samples": 500, "grid": {"eta": [0.05, 1], "hidden": [8, 16]}}
    runs = make_sweep(data, tmp_path / "a.toml").runs()
    assert len(runs) == 2 * 2 * 3 * 2 * 2
    assert len({r.run_id for r in runs}) == len(runs)
    assert [r.run_id for r in make_sweep(dict(data), tmp_path / "b.toml").runs()] == [r.run_id for r in runs]
    assert {r.seed for r in runs} == {3, 4, 5}
    assert {r.grid["eta"] for r in runs} == {0.05, 1.0} and all(isinstance(r.grid["eta"], float) for r in runs)
    assert all(r.scenario.samples == 500 and r.scenario.overrides["hidden"] == r.grid["hidden"] for r in runs)
    other = make_sweep(dict(data, samples=501), tmp_path / "a.toml").runs()
    assert not {r.run_id for r in other} & {r.run_id for r in runs}   # samples are part of the id


def test_example_sweep_files_parse():
    files = sorted(sweep_mod.SWEEP_DIR.glob("*.toml"))
    assert files
    for f in files:
        spec = load_sweep(f)
        assert len(spec.runs()) == (len(spec.scenarios) * len(spec.controllers) * len(spec.seeds)
                                    * math.prod(len(v) for v in [*spec.grid.values(), *spec.plant_grid.values()]))


def test_local_cluster_restarts_a_worker_after_a_timeout(cache, simulated, tmp_path):
    import multiprocessing
    spec = make_sweep({"scenarios": ["paper"], "seeds": [0, 1], "samples": 20000, "timeout": 0.3, "backend": "fmu"},
                      tmp_path / "t.toml")
    outcome, _s, _f = sweep_mod.sweep(spec, tmp_path / "out", workers=1, progress=False)
    assert [r["status"] for r in outcome.rows] == ["failed", "failed"]
    assert all(r["message"].startswith("timed out after 0.3 s") for r in outcome.rows), outcome.rows
    # the nanny restarted the worker after the first timeout: the second run ran on a new worker
    assert outcome.rows[0]["worker"] != outcome.rows[1]["worker"]
    assert all(r["worker"].startswith("tcp://127.0.0.1:") for r in outcome.rows)
    assert multiprocessing.active_children() == []   # the local cluster is closed


def test_the_local_cluster_listens_on_loopback_only_and_leaves_no_scratch_space(tmp_path, monkeypatch):
    """dask_client's local cluster: every socket this process listens on while two of them run
    (each scheduler and its HTTP server, which distributed starts even without a dashboard) is
    bound to 127.0.0.1 on a port of its own (no "port 8787 is already in use"), the workers'
    scratch space is a temporary folder of its own, and that folder is gone once the cluster is
    closed."""
    import tempfile
    import warnings

    import psutil

    from scenarios.studies.sweep_exec import dask_client
    monkeypatch.setenv("TMPDIR", str(tmp_path))           # an empty temporary folder of its own
    monkeypatch.setattr(tempfile, "tempdir", None)
    me = psutil.Process()
    before = {c.laddr for c in me.net_connections("tcp") if c.status == psutil.CONN_LISTEN}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with dask_client(workers=1) as client, dask_client(workers=1):
            listening = [c.laddr for c in me.net_connections("tcp")
                         if c.status == psutil.CONN_LISTEN and c.laddr not in before]
            scratch = list(client.run(lambda dask_worker: dask_worker.local_directory).values())
            http = client.scheduler_info()["services"]["dashboard"]       # the HTTP server's port
            import urllib.error
            import urllib.request
            assert urllib.request.urlopen(f"http://127.0.0.1:{http}/health", timeout=10).status == 200
            with pytest.raises(urllib.error.HTTPError, match="404"):       # no dashboard
                urllib.request.urlopen(f"http://127.0.0.1:{http}/status", timeout=10)
    assert not [w for w in caught if "already in use" in str(w.message)], [str(w.message) for w in caught]
    assert len(listening) >= 4, listening                 # two schedulers and their HTTP servers
    assert all(a.ip == "127.0.0.1" for a in listening), listening
    assert len(scratch) == 1, scratch
    top = [p for p in (Path(scratch[0]), *Path(scratch[0]).parents) if p.name.startswith("hyperstable-dask-")]
    assert len(top) == 1 and not top[0].exists(), scratch
    assert list(tmp_path.iterdir()) == []                 # no dask-scratch-space either
