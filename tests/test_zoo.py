"""The plant zoo of issue 14: plants, scenarios, the tuned PI, the zoo's metrics and table,
and the safeguards D17-D19 against the failures they prevent."""
import json
import math
from dataclasses import replace

import numpy as np
import pytest

import plants
from controller_fmu.core import ControllerConfig, HyperstableController
from scenarios.scenario.spec import find
from scenarios.studies import zoo
from scenarios.studies.pi_tuning import KI_GRID, KP_GRID, make_plant, pi_cost, simulate, tune_pi


# ------------------------------------------------------------------ plants
def test_the_zoo_has_twelve_documented_plants_beside_the_core():
    assert len(plants.ZOO) >= 12
    assert set(plants.names()) == set(plants.CORE) | set(plants.ZOO)
    for name, cls in plants.ZOO.items():
        doc = __import__(cls.__module__, fromlist=["x"]).__doc__
        assert "Source:" in doc and ("(t) =" in doc or "dT/dt" in doc), name
        p = plants.create(name)
        for _ in range(3):
            y = p.step([0.7] * p.n_u)
        assert y.shape == (p.n_y,) and np.isfinite(y).all()


@pytest.mark.parametrize("name", sorted(plants.ZOO))
def test_zoo_plant_state_roundtrip(name):
    a = plants.create(name)
    for u in (0.3, -0.2, 0.5):
        a.step([u] * a.n_u)
    b = plants.create(name)
    b.set_state(json.loads(json.dumps(a.get_state())))
    for u in (0.1, 0.4):
        np.testing.assert_array_equal(a.step([u] * a.n_u), b.step([u] * b.n_u))


def test_resonant_plant_by_hand():
    p = plants.create("resonant")
    a1, a2 = 2 * 0.9 * math.cos(0.3), -0.81
    assert p.step([1.0])[0] == pytest.approx(0.1)                        # b0 u(t-1)
    assert p.step([0.0])[0] == pytest.approx(a1 * 0.1 + 0.05)             # + b1 u(t-2)
    assert p.step([0.0])[0] == pytest.approx(a1 * (a1 * 0.1 + 0.05) + a2 * 0.1)


def test_heater_is_solved_exactly_and_one_sided():
    p = plants.create("heater")
    assert p.y[0] == 20.0
    T = p.step([50.0], 3.0)[0]
    assert T == pytest.approx(60.0 + (20.0 - 60.0) * math.exp(-3.0 / 12.0), rel=1e-14)
    assert plants.create("heater").step([-40.0], 1.0)[0] == 20.0        # cannot cool below ambient
    hot = plants.create("heater")
    for _ in range(400):
        T = hot.step([150.0], 1.0)[0]                                    # power saturates at 100 %
    assert T == pytest.approx(100.0, abs=1e-9)


def test_noisy_plant_is_seeded():
    a, b, c = plants.create("noisy", seed=3.0), plants.create("noisy", seed=3.0), plants.create("noisy", seed=4.0)
    ya = [a.step([1.0])[0] for _ in range(5)]
    assert ya == [b.step([1.0])[0] for _ in range(5)]
    assert ya != [c.step([1.0])[0] for _ in range(5)]
    a.reset()
    assert [a.step([1.0])[0] for _ in range(5)] == ya
    sc = find(str(zoo.ZOO_DIR / "noisy.toml"))
    assert make_plant(sc, 7).params.seed == 7.0


def test_nonmonotone_and_drifting_plants_by_hand():
    g = [plants.create("nonmonotone").step([u])[0] for u in (2.6, 3.0, 3.6)]
    assert g[0] == pytest.approx(0.5 * 2.6 + 0.6 * math.sin(2.6))
    assert g[0] > g[1] > g[2]                                          # the falling branch
    d = plants.create("drifting_gain")
    assert d.step([1.0])[0] == pytest.approx(1.0)                       # k = 0: a = 0.6, b = 1.0
    w = 2 * math.pi / 1000
    assert d.step([1.0])[0] == pytest.approx((0.6 + 0.25 * math.sin(w)) * 1.0 + 0.6 + 0.4 * math.cos(w))


# ------------------------------------------------------------------ scenarios
def test_zoo_scenarios_load_and_cover_the_reference_kinds():
    scs = zoo.zoo_scenarios()
    kinds = {r.kind for sc in scs for r in sc.references}
    assert {"square", "random_steps", "sine", "step", "csv"} <= kinds
    assert {sc.plant for sc in scs} >= set(plants.ZOO)
    for name in zoo.UNREACHABLE:
        assert name in {sc.name for sc in scs}


def test_the_ramp_csv_is_the_generated_ramp():
    from scenarios.scenario.reference import ramp
    r = find(str(zoo.ZOO_DIR / "resonant_ramp.toml")).reference()[:, 0]
    np.testing.assert_array_equal(r, zoo.ramp_reference())
    np.testing.assert_allclose(ramp(8, [0.0, 1.0], 2, 1), [0.5, 1.0, 1.0, 0.5, 0.0, 0.0, 0.5, 1.0])
    with pytest.raises(ValueError, match="levels"):
        ramp(5, [1.0], 2, 0)


# ------------------------------------------------------------------ the tuned PI
def test_tuned_pi_beats_every_grid_point_and_is_deterministic():
    sc = find(str(zoo.ZOO_DIR / "lead_zero.toml")).shortened(400)
    t = tune_pi(sc)
    grid = min(pi_cost(sc, kp, ki) for kp in KP_GRID[::2] for ki in KI_GRID[::2])
    assert t.cost <= grid and t.runs > len(KP_GRID) * len(KI_GRID)
    assert pi_cost(sc, t.kp, t.ki) == t.cost
    assert tune_pi(sc) == t


# ------------------------------------------------------------------ metrics
def test_limit_mask_and_longest_run_by_hand():
    u = np.array([[5.0], [4.9], [5.0], [5.0], [-5.0], [0.0]])
    m = zoo.limit_mask(u, [-5.0], [5.0])
    assert m[:, 0].tolist() == [True, False, True, True, True, False]
    assert zoo.longest_run(m[:, 0]) == 3 and zoo.longest_run(np.zeros(4, bool)) == 0


def test_unreachable_metrics_on_a_made_up_run():
    sc = find(str(zoo.ZOO_DIR / "weak_actuator.toml"))
    r = np.array([0.5] * 20 + [2.0] * 30 + [0.5] * 20)[:, None]
    u = np.where(r > 1.0, 5.0, 0.3)
    u[35] = 4.0                                          # one sample off the limit (after the grace)
    y = np.where(r > 1.0, 1.0, 0.5)
    y[50:55] = 0.9                                       # tracking resumes 5 samples after the return
    m = zoo.unreachable_metrics(sc, r, y, u)
    assert m["right_limit_share"] == pytest.approx(19 / 20)
    assert m["recovery"] == 5.0


# ------------------------------------------------------------------ the failures D17-D19 prevent
def _run(sc, samples, **overrides):
    sc = sc.shortened(samples)
    cfg = ControllerConfig.default(sc.n, **dict(sc.overrides, **overrides))
    return simulate(HyperstableController(cfg), make_plant(sc, 0), sc.reference(0), sc.Ts)


def test_limit_cycle_guard_d17_keeps_the_resonant_plant_off_the_limits():
    sc = find(str(zoo.ZOO_DIR / "resonant.toml"))
    share = {}
    for backoff in (0.5, 1.0):
        r, y, u, diverged = _run(sc, 1500, backoff=backoff)
        assert not diverged
        share[backoff] = zoo.limit_mask(u, [-5.0], [5.0])[300:].mean()
    assert share[1.0] > 0.3          # without the guard: the limit cycle of issue 14
    assert share[0.5] < 0.02


def test_partial_anti_windup_d18_drives_u_to_the_limit_on_an_unreachable_set_point():
    sc = find(str(zoo.ZOO_DIR / "paper_unreachable_start.toml"))
    _, _, u, _ = _run(sc, 400, windup_partial=False, integral=0.0)
    assert np.all(u[:300] == 0.0)                     # issue 14: u stays at exactly 0
    # the integral (D21) alone also leaves 0: it is frozen only after a saturation on its side
    r, y, u, diverged = _run(sc, 400, windup_partial=False)
    assert not diverged and np.mean(u[20:300] == 5.0) > 0.9
    r, y, u, diverged = _run(sc, 400)
    assert not diverged and np.all(u[20:300] == 5.0)  # at the limit in the right direction
    m = zoo.unreachable_metrics(sc, r, y, u)
    assert m["right_limit_share"] == 1.0 and m["recovery"] <= zoo.RECOVERY_SAMPLES


def test_reference_prediction_d19_beats_the_one_step_floor_on_a_sine():
    sc = find(str(zoo.ZOO_DIR / "lead_zero_sine.toml"))
    rms = {}
    for on in (True, False):
        r, y, _, _ = _run(sc, 1500, ref_predict=on)
        rms[on] = float(np.sqrt(np.mean((r - y)[750:] ** 2)))
    floor = float(np.sqrt(np.mean(np.diff(r[750:, 0]) ** 2)))
    assert rms[False] > 0.9 * floor and rms[True] < 0.5 * rms[False]


def test_reference_prediction_leaves_step_responses_unchanged():
    sc = find("paper").shortened(600)
    a = _run(sc, 600)
    b = _run(sc, 600, ref_predict=False)
    np.testing.assert_array_equal(a[2], b[2])


# ------------------------------------------------------------------ the table
def test_zoo_results_are_current_and_the_readme_table_is_theirs():
    data = json.loads(zoo.RESULTS.read_text())
    results = {r["scenario"]: r for r in data["results"]}
    assert set(results) == {sc.name for sc in zoo.zoo_scenarios()}
    # the stored figures are this code's: recompute seed 0 of one scenario
    sc = find(str(zoo.ZOO_DIR / "lead_zero.toml"))
    res = results[sc.name]
    assert data["backend"] in zoo.BACKENDS
    hs = zoo.run_metrics(sc, *zoo.run_controller(sc, "default", 0, backend=data["backend"]))
    pi = zoo.run_metrics(sc, *zoo.run_controller(sc, "pi", 0, (res["pi"]["kp"], res["pi"]["ki"]),
                                                 backend=data["backend"]))
    for key in ("ratio", "rms", "limit_share", "max_e"):
        assert hs[key] == pytest.approx(res["hyperstable"][0][key], rel=1e-9, abs=1e-12), key
        assert pi[key] == pytest.approx(res["tuned_pi"][0][key], rel=1e-9, abs=1e-12), key
    text = zoo.README.read_text()
    if zoo.MARKERS[0] not in text:
        pytest.skip("README.md has no zoo table yet (markers <!-- zoo-table -->)")
    assert zoo.readme_table(text) == zoo.render(data["results"], data["seeds"], data["backend"])
