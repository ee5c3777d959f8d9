"""Scenario files, the co-simulation master, the runner and the CLI (issue: the main job)."""
import json
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

import plants
from controller_fmu.core import HyperstableController
from scenarios import paper_reference, run_loop
from scenarios.commands.cli import REFERENCE_SAMPLES, REFERENCE_TOLERANCE, compare_to_reference, reference_path
from scenarios.cosim.master import Connection, FMUSpec, Master, MasterError
from scenarios.scenario.runner import VARIANTS, run_scenario
from scenarios.scenario.spec import ScenarioError, find, load, names


def _paper_master(mode, ctrl_path, plant_path):
    conns = [Connection("plant", f"y[{i}]", "controller", f"y[{i}]") for i in (1, 2)]
    conns += [Connection("controller", f"u[{i}]", "plant", f"u[{i}]") for i in (1, 2)]
    return Master([FMUSpec("controller", ctrl_path), FMUSpec("plant", plant_path)], conns, 1.0, mode)


@pytest.fixture(scope="module")
def paper_fmus(tmp_path_factory):
    from controller_fmu.export import export_controller, export_plant
    out = tmp_path_factory.mktemp("paper_fmus")
    return export_controller(out), export_plant("paper", out)


def test_gauss_seidel_equals_the_in_process_loop_over_5000_samples(paper_fmus):
    R = paper_reference(5000)
    res = _paper_master("gauss-seidel", *paper_fmus).run(
        5000, {("controller", "r[1]"): R[:, 0], ("controller", "r[2]"): R[:, 1]}, record="controller")
    ref = run_loop(HyperstableController(), plants.create("paper"), R)
    assert res.names[:7] == ["time", "r[1]", "r[2]", "y[1]", "y[2]", "u[1]", "u[2]"]
    for col in ref.names:
        np.testing.assert_allclose(res[col], ref[col], rtol=0, atol=1e-12, err_msg=col)


class _DelayedInput:
    """A plant that applies the input of the previous sample: the Jacobi loop in-process."""

    def __init__(self, plant):
        self.plant, self.prev = plant, np.zeros(plant.n_u)

    @property
    def y(self):
        return self.plant.y

    def step(self, u, dt=None):
        y = self.plant.step(self.prev, dt)
        self.prev = np.array(u, dtype=float)
        return y


def test_jacobi_adds_exactly_one_sample_of_delay(paper_fmus):
    R = paper_reference(600)
    res = _paper_master("jacobi", *paper_fmus).run(
        600, {("controller", "r[1]"): R[:, 0], ("controller", "r[2]"): R[:, 1]}, record="controller")
    delayed = run_loop(HyperstableController(), _DelayedInput(plants.create("paper")), R)
    for col in ("y[1]", "y[2]", "u[1]", "u[2]", "a_hat[1]"):
        # the native FMU against the Python core: equal but for rounding (their tanh differ in the last bit),
        # which the adaptive loop carries to a few 1e-13 relative over 600 samples
        np.testing.assert_allclose(res[col], delayed[col], rtol=1e-11, atol=1e-12, err_msg=col)
    plain = run_loop(HyperstableController(), plants.create("paper"), R)
    assert np.max(np.abs(res["y[1]"] - plain["y[1]"])) > 1e-3


def test_master_stops_on_a_failing_call_names_it_and_frees(paper_fmus, tmp_path):
    R = paper_reference(50)
    R[30, 1] = np.nan                       # a bad reference at step 30
    m = _paper_master("gauss-seidel", *paper_fmus)
    with pytest.raises(MasterError) as exc:
        m.run(50, {("controller", "r[1]"): R[:, 0], ("controller", "r[2]"): R[:, 1]}, record="controller")
    msg = str(exc.value)
    assert "'controller'" in msg and "fmi2DoStep" in msg and "t = 30" in msg and "DISCARD" in msg
    assert "r[2]" in msg and "nan" in msg
    assert len(exc.value.partial) == 30
    # the instances were freed: the same master runs again
    ok = m.run(10, {("controller", "r[1]"): R[:10, 0], ("controller", "r[2]"): R[:10, 1]})
    assert len(ok) == 10


def test_master_rejects_bad_wiring(paper_fmus):
    with pytest.raises(ValueError, match="no FMU named 'nope'"):
        Master([FMUSpec("controller", paper_fmus[0])], [Connection("nope", "y[1]", "controller", "y[1]")], 1.0)
    with pytest.raises(ValueError, match="mode"):
        Master([FMUSpec("controller", paper_fmus[0])], [], 1.0, "seidel")


# ----------------------------------------------------------------- scenario files
def _write(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


BASE = """
name = "x"
Ts = 1.0
samples = 100
[plant]
name = "narendra"
[[reference]]
kind = "square"
high = 1.0
low = 0.0
period = 10
"""


@pytest.mark.parametrize("edit,fragment", [
    (lambda s: s + "bogus = 1\n", "bogus = 1: unknown key"),
    (lambda s: s.replace("Ts = 1.0", "Ts = -1.0"), "Ts = -1.0: out of range; allowed: > 0"),
    (lambda s: s.replace("samples = 100\n", ""), "samples is missing (required)"),
    (lambda s: s.replace('name = "narendra"', 'name = "nope"'), "plant.name = 'nope': unknown plant"),
    (lambda s: s.replace("period = 10", "period = 0"), "reference[1].period = 0: out of range"),
    (lambda s: s.replace('kind = "square"', 'kind = "triangle"'), "reference[1].kind = 'triangle'"),
    (lambda s: s.replace("low = 0.0", "low = 0.0\nwidth = 3"), "reference[1].width = 3: unknown key"),
    (lambda s: s.replace("samples = 100", "samples = 100\nwindow = [50, 200]"), "window = [50, 200]"),
    (lambda s: s + "[controller]\noverrides = { eta = -1.0 }\n", "eta = -1.0 is out of range"),
    (lambda s: s + "[[reference]]\nkind = \"constant\"\nvalue = 1.0\n", "one [[reference]] per channel"),
])
def test_scenario_errors_name_file_key_and_value(tmp_path, edit, fragment):
    path = _write(tmp_path, edit(BASE))
    with pytest.raises(ScenarioError) as exc:
        load(path)
    assert str(path) in str(exc.value) and fragment in str(exc.value)


def test_every_reference_kind_and_csv(tmp_path):
    (tmp_path / "r.csv").write_text("k,level\n0,0.1\n1,0.2\n2,0.3\n")
    text = BASE.replace("[[reference]]\nkind = \"square\"\nhigh = 1.0\nlow = 0.0\nperiod = 10\n",
                        "[[reference]]\nkind = \"csv\"\nfile = \"r.csv\"\ncolumn = \"level\"\n")
    sc = load(_write(tmp_path, text))
    np.testing.assert_array_equal(sc.reference()[:5, 0], [0.1, 0.2, 0.3, 0.3, 0.3])
    for kind, extra in [("constant", "value = 0.4"), ("step", "before = 0\nafter = 1\nat = 5"),
                        ("sine", "offset = 0\namplitude = 1\nperiod = 20.0"),
                        ("random_steps", "low = -1\nhigh = 1\nhold = 7\nseed = 3")]:
        t = BASE.replace('kind = "square"\nhigh = 1.0\nlow = 0.0\nperiod = 10', f'kind = "{kind}"\n{extra}')
        sc = load(_write(tmp_path, t))
        r = sc.reference(seed=1)
        assert r.shape == (100, 1) and np.isfinite(r).all()
    a, b = sc.reference(seed=1), sc.reference(seed=2)
    assert not np.array_equal(a, b) and np.array_equal(a, sc.reference(seed=1))


def test_shipped_scenarios_load_and_cover_the_required_plants():
    shipped = names()
    for n in ("paper", "narendra", "quadruple_tank", "switching", "coupled3"):
        assert n in shipped
    assert {find(n).plant for n in shipped} >= {"paper", "narendra", "quadruple_tank", "switching", "coupled3"}
    assert find("coupled3").n == 3
    assert find("paper").shortened(400).window == (200, 400)


# ------------------------------------------------------- every scenario, shortened
@pytest.mark.parametrize("name", names())
def test_scenario_matches_its_committed_reference(name):
    sc = find(name).shortened(REFERENCE_SAMPLES)
    run = run_scenario(sc, "default", 0, "fmu")
    assert not run.diverged, run.message
    diff = compare_to_reference(name, run.table)
    assert diff <= REFERENCE_TOLERANCE, f"{name}: max |difference| {diff} > {REFERENCE_TOLERANCE}"
    m = run.metrics
    assert m["window"] == list(sc.window) and m["samples"] == REFERENCE_SAMPLES
    assert all(np.isfinite(c["rms_error"]) for c in m["channels"])
    # the in-process loop of the core gives the same run
    inproc = run_scenario(sc, "default", 0, "inprocess")
    for col in ("y[1]", "u[1]"):
        np.testing.assert_allclose(inproc.table[col], run.table[col], rtol=0, atol=1e-12)


def test_reference_files_exist_for_every_scenario():
    for name in names():
        assert reference_path(name).is_file(), f"run 'hyperstable references' to create {name}"


def test_default_preset_on_paper_20000_samples_within_1_2():
    sc = find("paper").shortened(20000)
    run = run_scenario(sc, "default", 0, "inprocess")
    assert sc.window == (10000, 20000)
    ratios = [c["ratio_to_floor"] for c in run.metrics["channels"]]
    assert max(ratios) <= 1.2, ratios


@pytest.mark.parametrize("name", [n for n in names() if find(n).step_like])
def test_one_set_of_defaults_keeps_step_like_scenarios_close_to_the_floor(name):
    sc = find(name)
    for seed in range(5):
        run = run_scenario(sc, "default", seed, "inprocess")
        assert not run.diverged, run.message
        worst = max(c["ratio_to_floor"] for c in run.metrics["channels"])
        assert worst <= LIMIT_STEP_LIKE.get(name, 1.5), (name, seed, worst)


#: The issue's target: one set of defaults keeps every step-like scenario within 1.5 of
#: the floor, worst over 5 seeds.  narendra: issue 14's line, max(1.25, 1.05 x the tuned PI's
#: 1.534) (the integral of D21 takes it from 1.48 to 1.56; docs/algorithm.md, D21).
LIMIT_STEP_LIKE = {"narendra": 1.05 * 1.534}


def test_non_step_like_scenarios_stay_bounded():
    for name in names():
        sc = find(name)
        if sc.step_like:
            continue
        run = run_scenario(sc.shortened(2000), "default", 0, "inprocess")
        assert not run.diverged
        assert np.max(np.abs(run.table.channels("y"))) < 10 * np.max(np.abs(sc.reference()))


def test_simulate_cli_writes_every_file(tmp_path):
    out = tmp_path / "sim"
    proc = subprocess.run([sys.executable, "-m", "hyperstable", "simulate", "--samples", "300",
                           "--out", str(out)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    for f in ("result.csv", "metrics.json", "outputs.png", "estimates.png", "control.png",
              "modelling_error.png"):
        assert (out / f).is_file(), f
    header = (out / "result.csv").read_text().splitlines()[0].split(",")
    assert header[:7] == ["time", "r[1]", "r[2]", "y[1]", "y[2]", "u[1]", "u[2]"] and "a_hat[1]" in header
    assert len((out / "result.csv").read_text().splitlines()) == 301
    m = json.loads((out / "metrics.json").read_text())
    assert m["scenario"] == "paper" and m["samples"] == 300 and m["window"] == [150, 300]
    assert m["diverged"] is False and len(m["channels"]) == 2
    assert set(m["channels"][0]) >= {"rms_error", "floor_rms", "ratio_to_floor", "iae",
                                     "max_abs_error_bedding_in"}
    assert "ratio" in proc.stdout


def test_compare_runs_every_variant(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "hyperstable", "compare", "paper", "--samples", "300",
                           "--out", str(tmp_path)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "compare.json").read_text())
    assert set(data["ratio_to_floor"]) == set(VARIANTS)
    assert (tmp_path / "compare_outputs.png").is_file()
    for v in VARIANTS:
        assert v in proc.stdout and (tmp_path / v / "result.csv").is_file()
    # the PI baseline is tuned on the scenario, its gains reported and used
    tuned = data["pi_baseline"]
    assert tuned["tuned"] and tuned["runs"] > 50 and "PI baseline tuned" in proc.stdout
    # the co-simulated PI run is the one the search scored (its cost: the worst channel's ratio)
    assert max(data["ratio_to_floor"]["pi"]) == pytest.approx(tuned["cost"], rel=1e-9)


def test_no_network_variant_has_zero_network_output():
    run = run_scenario(find("paper").shortened(100), "no-network", 0, "inprocess")
    assert np.all(run.table["f0_hat[1]"] == 0.0) and np.all(run.table["f0_hat[2]"] == 0.0)


def test_a_jacobi_scenario_gets_input_delay_two_and_tracks(tmp_path):
    text = (Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml").read_text()
    path = tmp_path / "paper_jacobi.toml"
    path.write_text(text.replace('master = "gauss-seidel"', 'master = "jacobi"'))
    sc = load(path).shortened(1500)
    run = run_scenario(sc, "default", 0, "fmu")
    assert not run.diverged
    ratios = [c["ratio_to_floor"] for c in run.metrics["channels"]]
    # a Jacobi loop has two samples from u to y: its own floor is about 1.41 of the one-step one
    assert max(ratios) < 1.8, ratios
