"""``--backend native``: the native controller and plant in one compiled loop (``hs_loop.c``).

Against the master with the native FMUs (``--backend fmu``): the same columns, the
same values (to 1e-12; bit for bit here), the same stop and message, on every
shipped scenario of a registry plant and every zoo scenario, under Gauss-Seidel
and Jacobi, for every controller variant; runs are short (``SAMPLES``) for speed.
"""
from __future__ import annotations

import shutil
import subprocess
import sys
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest

from controller_fmu.core import ControllerConfig
from controller_fmu.core.pi import DiscretePI
from controller_fmu.export import plant_settings
from controller_fmu.native.build import HOST_LIBRARY_NAME, host_library, source_files
from controller_fmu.native.ctypes_controller import compile_shared
from controller_fmu.native.loop import NativeLoop
from scenarios.cosim.master import FMUSpec, Master, MasterError
from scenarios.cosim.recorder import CSVRecorder, MemoryRecorder
from scenarios.examples.tank2_fmu import build_tank2
from scenarios.scenario.runner import VARIANTS, _fmus, loop_connections, plant_spec, run_scenario
from scenarios.scenario.spec import SCENARIO_DIR, find, load, names
from scenarios.studies import zoo
from scenarios.studies.native_loop import simulate_native
from scenarios.studies.pi_tuning import make_plant, simulate

SAMPLES = 40
TOL = 1e-12


def _registry_scenarios() -> list:
    shipped = [find(n) for n in names()]
    return [sc for sc in shipped if sc.plant_fmu is None] + zoo.zoo_scenarios()


SCENARIOS = {sc.name: sc for sc in _registry_scenarios()}


def _assert_same_run(a, b, label: str) -> None:
    """Two ScenarioRuns: same columns, rows, values to TOL, stop and message."""
    assert a.table.names == b.table.names, label
    assert len(a.table) == len(b.table), (label, len(a.table), len(b.table))
    for col in a.table.names:
        diff = np.max(np.abs(a.table[col] - b.table[col]), initial=0.0)
        assert diff <= TOL, (label, col, diff)
    assert (a.diverged, a.message) == (b.diverged, b.message), label


def test_every_registry_scenario_is_covered():
    assert {"paper", "narendra", "coupled3", "quadruple_tank", "switching", "paper_sine"} <= set(SCENARIOS)
    assert sum(name.startswith("zoo_") for name in SCENARIOS) == len(list(zoo.ZOO_DIR.glob("*.toml")))


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_native_equals_fmu_for_every_controller_and_master(name):
    base = SCENARIOS[name].shortened(SAMPLES)
    if not base.baseline:   # the zoo's files carry no PI gains (the zoo tunes them); any fixed ones test the loop
        base = replace(base, baseline={"kp": [0.4] * base.n, "ki": [0.3] * base.n})
    for master in ("gauss-seidel", "jacobi"):
        sc = replace(base, master=master)
        for variant in VARIANTS:
            fmu = run_scenario(sc, variant, 0, "fmu")
            native = run_scenario(sc, variant, 0, "native")
            _assert_same_run(fmu, native, f"{name}/{master}/{variant}")
            assert native.metrics == fmu.metrics


def test_jacobi_gives_the_plant_the_previous_sample():
    sc = find("paper").shortened(60)
    gs = run_scenario(sc, "pi", 0, "native").table
    jac = run_scenario(replace(sc, master="jacobi"), "pi", 0, "native").table
    # the PI's first u is nonzero; under Jacobi the plant gets it one sample later
    assert gs["y[1]"][1] != 0.0 and jac["y[1]"][1] == 0.0 and jac["y[1]"][2] != 0.0


def _crossing_scenario(tmp_path: Path, d_eps: float, samples: int = 50):
    """The paper plant driven to y1 y2 < 0, where its denominator passes ``d_eps``: it refuses a step."""
    text = find("paper").path.read_text().split("[[reference]]")[0].replace('name = "paper"', 'name = "cross"', 1)
    refs = "".join(f'[[reference]]\nkind = "square"\nhigh = {v}\nlow = {v}\nperiod = 100\n\n' for v in (2.0, -2.0))
    (tmp_path / "cross.toml").write_text(text + refs)
    return replace(load(tmp_path / "cross.toml").shortened(samples), plant_params={"d_eps": d_eps})


@pytest.mark.parametrize("d_eps, rows", [(1.5, 1), (0.5, None)])
def test_a_plant_refusing_its_step_stops_both_alike(tmp_path, d_eps, rows):
    sc = _crossing_scenario(tmp_path, d_eps)
    for variant in ("default", "paper", "pi"):
        fmu, native = run_scenario(sc, variant, 0, "fmu"), run_scenario(sc, variant, 0, "native")
        _assert_same_run(fmu, native, variant)
        assert native.diverged and native.message.startswith("FMU 'plant': fmi2DoStep at t = ")
        assert "returned DISCARD: doStep at t = " in native.message and "PaperPlant: denominator" in native.message
        assert 0 < len(native.table) < sc.samples and (rows is None or len(native.table) == rows)
        assert native.metrics == fmu.metrics


@pytest.mark.parametrize("variant", ["default", "pi"])
def test_a_controller_refusing_its_input_stops_both_alike(variant):
    """A NaN reference at step 30: the master's MasterError and partial rows, the loop's stop and rows."""
    sc = find("paper").shortened(50)
    R = sc.reference(0).copy()
    R[30, 1] = np.nan
    ctrl_path, plant_path = _fmus(sc, variant, 0, "native")
    master = Master([FMUSpec("controller", ctrl_path), plant_spec(sc, plant_path)], loop_connections(sc), sc.Ts)
    with pytest.raises(MasterError) as exc:
        master.run(sc.samples, {("controller", f"r[{i + 1}]"): R[:, i] for i in range(2)}, record="controller")
    partial = exc.value.partial
    if variant == "pi":
        cfg = ControllerConfig.preset("default", 2, seed=0)
        ctrl = {"kp": list(sc.baseline["kp"]), "ki": list(sc.baseline["ki"]), "u_min": list(cfg.u_min),
                "u_max": list(cfg.u_max)}
    else:
        ctrl = ControllerConfig.preset("default", 2, seed=0)
    loop = NativeLoop(ctrl, "paper", plant_settings("paper", 1.0)["params"], 1.0)
    rec = MemoryRecorder()
    rec.start(loop.columns)
    stop = loop.run(R, rec.record_block, block=7)      # blocks that end mid-way, and one that stops
    table = rec.finish()
    assert stop is not None and stop.message == str(exc.value)
    assert stop.fmu == "controller" and stop.status == "DISCARD" and "r[2] = nan" in stop.log
    assert table.names == partial.names and len(table) == len(partial) == 30
    for col in table.names:
        assert np.array_equal(table[col], partial[col]), col
    assert loop.run(R[30:], rec.record_block) == stop     # a stopped loop runs no more


def test_a_plant_fmu_of_the_user_is_refused_in_one_line(tmp_path):
    build_tank2(tmp_path / "Tank2.fmu")
    shutil.copy(SCENARIO_DIR / "examples" / "tank2.toml", tmp_path / "tank2.toml")
    sc = load(tmp_path / "tank2.toml")
    with pytest.raises(ValueError, match="backend = 'native'.*FMU.*backend 'fmu' only"):
        run_scenario(sc, backend="native")
    proc = subprocess.run([sys.executable, "-m", "hyperstable", "simulate", str(tmp_path / "tank2.toml"),
                           "--backend", "native", "--samples", "20", "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("hyperstable: error: backend = 'native'")


def test_simulate_writes_the_same_result_csv_byte_for_byte(tmp_path):
    """The command's ``result.csv`` of both backends; a long run streams through the CSV recorder."""
    for backend in ("fmu", "native"):
        proc = subprocess.run([sys.executable, "-m", "hyperstable", "simulate", "paper", "--samples", "300",
                               "--controller", "paper", "--backend", backend, "--out", str(tmp_path / backend)],
                              capture_output=True, text=True, cwd=tmp_path, timeout=600)
        assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "fmu" / "result.csv").read_bytes() == (tmp_path / "native" / "result.csv").read_bytes()
    a = (tmp_path / "fmu" / "metrics.json").read_text()
    assert a == (tmp_path / "native" / "metrics.json").read_text()


def test_record_block_writes_what_record_writes(tmp_path):
    rows = np.array([[0.0, 0.1, -1e-300, np.nan], [1.0, np.inf, -np.inf, 1 / 3]])
    one, block = CSVRecorder(tmp_path / "one.csv", flush_every=1), CSVRecorder(tmp_path / "block.csv", flush_every=1)
    for rec in (one, block):
        rec.start(["a", "b", "c"])
    for row in rows:
        one.record(row)
    block.record_block(rows)
    one.finish(), block.finish()
    assert (tmp_path / "one.csv").read_bytes() == (tmp_path / "block.csv").read_bytes()
    mem = MemoryRecorder()
    mem.start(["a", "b", "c"])
    mem.record_block(rows)
    mem.record_block(rows[:1])
    t = mem.finish()
    assert len(t) == 3 and np.array_equal(t["a"], [0.1, np.inf, 0.1]) and np.isnan(t["c"][:2]).tolist() == [True, False]


def test_the_setup_is_checked_in_one_line():
    cfg = ControllerConfig.default(2)
    params = plant_settings("paper", 1.0)["params"]
    with pytest.raises(ValueError, match="plant = 'nope' is not a registry plant"):
        NativeLoop(cfg, "nope", params, 1.0)
    with pytest.raises(ValueError, match="plant 'narendra' has 1 input"):
        NativeLoop(cfg, "narendra", plant_settings("narendra", 1.0)["params"], 1.0)
    with pytest.raises(ValueError, match="Ts = 0.0 is out of range"):
        NativeLoop(cfg, "paper", params, 0.0)
    with pytest.raises(ValueError, match="invalid parameter: PaperPlantParams.d_eps = -1.0"):
        NativeLoop(cfg, "paper", dict(params, d_eps=-1.0), 1.0)
    with pytest.raises(ValueError, match="master = 'seidel'"):
        NativeLoop(cfg, "paper", params, 1.0, "seidel")
    with pytest.raises(ValueError, match="allowed: fmu, native, inprocess"):
        run_scenario(find("paper").shortened(10), backend="nativ")


def test_the_host_library_exports_the_loop_and_no_fmu_carries_it(tmp_path):
    lib = host_library()
    assert lib.name.startswith(HOST_LIBRARY_NAME) and lib.is_file()
    assert not {"hs_loop.c", "hs_loop.h"} & {p.name for p in source_files()}      # never in an FMU's sources
    # the loop compiles without a warning (-Wall -Wextra) with the models it drives
    compile_shared(tmp_path / "libloop.so", extra_sources=("hs_plants.c", "hs_plant_small.c", "hs_plant_zoo.c",
                                                          "hs_loop.c"))
    if sys.platform.startswith("linux") and shutil.which("nm"):
        syms = subprocess.run(["nm", "-D", "--defined-only", str(lib)], capture_output=True, text=True).stdout
        for fn in ("hs_loop_size", "hs_loop_init", "hs_loop_run", "hs_loop_stop", "hs_loop_width",
                   "hs_loop_samples", "hs_loop_plant_output"):
            assert f" T {fn}\n" in syms, fn


# ------------------------------------------------------------ the studies' loop
@pytest.mark.parametrize("name", ["zoo_lead_zero", "zoo_noisy", "zoo_resonant_sine"])
def test_simulate_native_against_the_in_process_loop(name):
    sc = SCENARIOS[name].shortened(400)
    lo, hi = [-5.0] * sc.n, [5.0] * sc.n
    ref = simulate(DiscretePI([0.4] * sc.n, [0.3] * sc.n, lo, hi), make_plant(sc, 3), sc.reference(3), sc.Ts)
    got = simulate_native({"kp": [0.4] * sc.n, "ki": [0.3] * sc.n, "u_min": lo, "u_max": hi}, sc.plant,
                          asdict(make_plant(sc, 3).params), sc.reference(3), sc.Ts)
    for a, b in zip(ref[:3], got[:3]):      # the PI and the plants equal operation for operation
        assert np.array_equal(a, b)
    assert ref[3] is got[3] is False


def test_simulate_native_ends_a_run_away_loop_as_diverged_where_the_fmu_refuses():
    """Positive feedback on an unstable plant: the C PI (as its FMU) refuses |y| > 1e6 and the run ends
    there as diverged; the Python PI takes any y, and its loop ends later, at |y| = 1e12."""
    sc = SCENARIOS["zoo_unstable1"].shortened(3000)
    gains = {"kp": [-3.0] * sc.n, "ki": [0.0] * sc.n, "u_min": [-1e5] * sc.n, "u_max": [1e5] * sc.n}
    ref = simulate(DiscretePI(gains["kp"], gains["ki"], gains["u_min"], gains["u_max"]), make_plant(sc, 0),
                   sc.reference(0), sc.Ts)
    got = simulate_native(gains, sc.plant, asdict(make_plant(sc, 0).params), sc.reference(0), sc.Ts)
    assert ref[3] and got[3]
    k = len(got[0])
    assert 1 < k < len(ref[0]) < sc.samples
    for a, b in zip(ref[:3], got[:3]):
        assert np.array_equal(a[:k], b)
    assert np.max(np.abs(got[1])) <= 1e6 < np.max(np.abs(ref[1][:k + 1]))    # y(k) is the refused input


def test_the_zoo_runs_natively_as_in_process():
    sc = find(str(zoo.ZOO_DIR / "lead_zero.toml"))
    for kind, gains in (("default", None), ("pi", (0.3, 1.3))):
        a = zoo.run_metrics(sc, *zoo.run_controller(sc, kind, 1, gains, backend="native"))
        b = zoo.run_metrics(sc, *zoo.run_controller(sc, kind, 1, gains, backend="inprocess"))
        for key in ("ratio", "rms", "limit_share", "max_e"):
            assert a[key] == pytest.approx(b[key], rel=1e-9, abs=1e-12), (kind, key)
    with pytest.raises(ValueError, match="backend = 'fmu'; allowed: native, inprocess"):
        zoo.run_controller(sc, "default", 0, backend="fmu")
