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


def test_dead_time_plant_delays_by_whole_samples():
    for d in range(1, 9):
        p = plants.create("dead_time", delay=float(d))
        y = [p.step([1.0 if k == 0 else 0.0])[0] for k in range(12)]
        assert y[d - 1] == pytest.approx(0.3) and not any(y[:d - 1])           # u(0) shows in y(d)
        assert y[d] == pytest.approx(0.7 * 0.3)
    with pytest.raises(ValueError, match=r"DeadTimeParams.delay = 2.5 is not a whole number; allowed: 1, 2, ..., 8"):
        plants.create("dead_time", delay=2.5)
    with pytest.raises(ValueError, match="out of range"):
        plants.create("dead_time", delay=9.0)


def test_inverse_response_is_the_second_order_plant_with_a_zero_outside_the_unit_circle():
    p1, k1, p2, k2 = 0.5, 0.4, 0.9, 0.18
    b0, b1 = k2 - k1, k1 * p2 - k2 * p1
    assert b0 < 0 and -b1 / b0 == pytest.approx(1.227, abs=1e-3)                # the zero, outside
    assert k2 / (1 - p2) - k1 / (1 - p1) == pytest.approx(1.0)                   # static gain 1
    p, rng = plants.create("inverse_response"), np.random.default_rng(1)
    yh, u_prev = [0.0, 0.0], 0.0
    for u in rng.uniform(-1, 1, 300):
        y = (p1 + p2) * yh[0] - p1 * p2 * yh[1] + b0 * u + b1 * u_prev           # the ARX form
        assert p.step([u])[0] == pytest.approx(y, abs=1e-12)
        yh, u_prev = [y, yh[0]], u
    step = plants.create("inverse_response")
    ys = [step.step([1.0])[0] for _ in range(200)]
    assert ys[0] == pytest.approx(b0) and min(ys) < -0.25 and ys[-1] == pytest.approx(1.0, abs=1e-6)


def test_three_lags_is_the_exact_sampled_cascade_with_a_sampling_zero_outside():
    p, tau = plants.create("three_lags"), 3.0
    x, rng = np.zeros(3), np.random.default_rng(2)
    f = lambda x, u: np.array([u - x[0], x[0] - x[1], x[1] - x[2]]) / tau
    for u in rng.uniform(-1, 1, 40):
        h = 1.0 / 400                                    # RK4 over one sample, the input held
        for _ in range(400):
            a = f(x, u); b = f(x + h / 2 * a, u); c = f(x + h / 2 * b, u); d = f(x + h * c, u)
            x = x + h / 6 * (a + 2 * b + 2 * c + d)
        assert p.step([u])[0] == pytest.approx(x[2], abs=1e-12)
    # the sampled transfer function's zeros: from the plant's first 3 Markov parameters and poles
    g = math.exp(-1 / tau)
    imp = plants.create("three_lags")
    h = [imp.step([1.0 if k == 0 else 0.0])[0] for k in range(3)]
    den = np.poly([g, g, g])                                                    # (z - g)^3
    num = np.convolve(den, h)[:3]                                               # h(z) (z - g)^3, first terms
    zeros = np.roots(num)
    assert min(zeros.real) == pytest.approx(-2.913, abs=1e-3) and max(abs(zeros)) > 1


def test_zones3_gain_matrix_is_ill_conditioned():
    pr = plants.create("zones3").params
    B = np.array([[pr.b11, pr.b12, pr.b13], [pr.b21, pr.b22, pr.b23], [pr.b31, pr.b32, pr.b33]])
    G = np.diag(1 / (1 - np.array([pr.a1, pr.a2, pr.a3]))) @ B
    assert np.linalg.cond(G) >= 20 and np.linalg.cond(G) == pytest.approx(26.55, abs=0.01)
    assert (np.diag(G * np.linalg.inv(G).T) > 0).all()                         # relative gains positive
    p = plants.create("zones3")
    np.testing.assert_allclose(p.step([1.0, 0.0, 0.0]), B[:, 0], rtol=0, atol=1e-15)


def test_integrating_load_and_gain_jump_plants_by_hand():
    p = plants.create("integrating")
    assert [p.step([0.5])[0] for _ in range(3)] == [0.0, 0.0, 0.0]             # u = q holds the level
    assert p.step([1.5])[0] == pytest.approx(0.1)                              # slope b (u - q)
    ld = plants.create("load_step", period=3.0)
    y = [ld.step([1.0])[0] for _ in range(7)]
    want, yy = [], 0.0
    for k in range(7):
        yy = 0.9 * yy + 0.2 * (1.0 - (1.5 if k in (3, 4, 5) else 0.0))         # on in the 2nd period
        want.append(yy)
    np.testing.assert_allclose(y, want, rtol=0, atol=1e-15)
    gj = plants.create("gain_jumps", period=2.0, a=0.0)
    assert [gj.step([1.0])[0] for _ in range(6)] == [0.9, 0.9, 0.15, 0.15, 0.9, 0.9]


# ------------------------------------------------------------------ scenarios
def test_zoo_scenarios_load_and_cover_the_reference_kinds():
    scs = zoo.zoo_scenarios()
    kinds = {r.kind for sc in scs for r in sc.references}
    assert {"square", "random_steps", "sine", "step", "csv"} <= kinds
    assert {sc.plant for sc in scs} >= set(plants.ZOO)
    for name in zoo.UNREACHABLE:
        assert name in {sc.name for sc in scs}


def test_the_zoo_covers_the_classes_of_issue_21():
    scs = {sc.name: sc for sc in zoo.zoo_scenarios()}
    delays = {sc.plant_params.get("delay") for sc in scs.values() if sc.plant == "dead_time"}
    assert delays == {2.0, 3.0, 4.0, 5.0}                                      # beyond input_delay = 1
    assert {sc.plant_params.get("rho") for sc in scs.values() if sc.plant == "resonant"} >= {0.95, 0.97}
    for plant in ("dead_time", "inverse_response", "three_lags", "zones3", "integrating", "load_step",
                  "gain_jumps", "resonant"):
        kinds = {r.kind for sc in scs.values() if sc.plant == plant for r in sc.references}
        assert "sine" in kinds and kinds - {"sine"}, plant                     # step-like and sine
    slow = [sc for sc in scs.values() if sc.plant == "heater" and sc.plant_params.get("tau", 0) >= 150]
    assert {r.kind for sc in slow for r in sc.references} >= {"sine", "random_steps"}
    assert all(sc.samples >= 20 * sc.plant_params["tau"] for sc in slow)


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


def _res(scenario, figure, hs, pi, hs_limits=0.0, pi_limits=0.0):
    run = lambda v, share: {"diverged": False, figure: v, "limit_share": share}
    return {"scenario": scenario, "figure": figure, "hyperstable": [run(hs, hs_limits)],
            "tuned_pi": [run(pi, pi_limits)]}


def test_the_verdict_holds_a_plant_outside_the_papers_class_to_issue_21s_line():
    """Every plant: issue 14's lines (ratio <= max(1.25, 1.05 x PI), rms <= 1.5 x PI, limits <= PI
    + 1 point); a non-minimum-phase plant: <= 2 x PI with limits <= PI + 5 points."""
    assert zoo.verdict(_res("zoo_resonant97", "ratio", 2.7, 2.6)) == "ok"
    assert zoo.verdict(_res("zoo_resonant97", "ratio", 2.7, 2.6, 0.02)) == "limits"
    assert zoo.verdict(_res("zoo_resonant97", "ratio", 3.0, 2.6)) == "ratio 1.15 x PI"
    assert zoo.verdict(_res("zoo_resonant97_sine", "rms", 0.5, 0.3)) == "rms 1.67 x PI"
    assert zoo.verdict(_res("zoo_inverse_response", "ratio", 6.8, 3.44, 0.049)) == "ok"
    assert zoo.verdict(_res("zoo_inverse_response", "ratio", 7.0, 3.44, 0.051)) == "limits, ratio 2.03 x PI"
    assert zoo.verdict(_res("zoo_inverse_response_sine", "rms", 0.29, 0.149)) == "ok"
    assert zoo.verdict(_res("zoo_inverse_response_sine", "rms", 0.3, 0.149)) == "rms 2.01 x PI"


# ------------------------------------------------------------------ the failures D17-D19 prevent
def _run(sc, samples, **overrides):
    sc = sc.shortened(samples)
    cfg = ControllerConfig.default(sc.n, **dict(sc.overrides, **overrides))
    return simulate(HyperstableController(cfg), make_plant(sc, 0), sc.reference(0), sc.Ts)


def test_limit_cycle_guard_d17_keeps_the_resonant_plant_off_the_limits():
    sc = find(str(zoo.ZOO_DIR / "resonant.toml"))
    share = {}
    for backoff in (0.5, 1.0):         # D17 alone: the supervisor (D25) off
        r, y, u, diverged = _run(sc, 1500, backoff=backoff, delay_max=0)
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
