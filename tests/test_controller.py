"""The controller: one sample in docs/algorithm.md order, bad input, state, determinism."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller_fmu.core import ControllerConfig, HyperstableController
from controller_fmu.core.network import forward, init_params, train
from controller_fmu.core.reference import (ReferenceController, adapt_gains, bound_covariance, control_law, project,
                                           rls_correct, spr_gain)
from scenarios import paper_reference


def test_second_sample_follows_the_algorithm_in_order():
    """Recompute sample t = 1 from the reference's functions, in docs/algorithm.md order."""
    cfg = ControllerConfig.default(2, seed=5)
    c = HyperstableController(cfg)
    r0, y0, r1, y1 = np.array([1.0, 0.8]), np.array([0.1, -0.2]), np.array([1.0, 0.4]), np.array([0.3, 0.1])
    u0 = c.step(r0, y0)
    u1 = c.step(r1, y1)

    W = init_params(np.random.default_rng(5), cfg.inputs, cfg.hidden, 2, cfg.weight_init)
    theta = np.array([[0.0, 1.0], [0.0, 1.0]])
    lam = np.array([cfg.lam1, cfg.lam2, cfg.lam3, cfg.lam4])
    # t = 0: at rest before start, y(-1) = y(0), u(-1) = u(-2) = 0, r(-1) = r(0)
    I0 = np.concatenate([y0, y0, np.zeros(4)])
    f0 = forward(W, I0)[1]
    kp, _ = spr_gain(theta[:, 0], theta[:, 1], cfg.delta, cfg.kp_min, cfg.kp_max, cfg.pole_max)
    e0 = r0 - y0
    phi0 = np.stack([r0, r0, np.zeros(2), f0])
    # causal adaptation (the default): at t = 0 there is no phi(-1): no gain step
    K = adapt_gains(np.zeros((4, 2)), np.zeros((4, 2)), np.zeros(2), np.ones(2), lam, 0.0, 0.0, cfg.k_max,
                    cfg.normalize, cfg.sign_projection, (cfg.k3_min, cfg.k3_max), theta[:, 1], cfg.k_scale)
    np.testing.assert_allclose(u0, np.clip(control_law(kp, e0, K, phi0), -5, 5), atol=1e-15)
    # t = 1, step 1: RLS on x = [y(0), u(0)], nu = y(1) - x'theta - f0hat(1)
    x = np.stack([y0, u0], axis=1)
    nu = y1 - (x * theta).sum(1) - f0
    theta, P = rls_correct(theta, np.broadcast_to(cfg.p0 * np.eye(2), (2, 2, 2)), x, nu, cfg.forgetting)
    P = bound_covariance(P, cfg.p_max, cfg.p0)
    theta = project(theta, cfg.a_max, cfg.b_min, cfg.b_max, np.ones(2))            # step 2
    fd = y1 - theta[:, 0] * y0 - theta[:, 1] * u0                                   # step 3
    W = train(W, I0, fd, cfg.eta, cfg.rho, cfg.train_passes)
    I1 = np.concatenate([y1, y0, u0, np.zeros(2)])                                  # step 4
    f1 = forward(W, I1)[1]
    e1 = r1 - y1                                                                    # step 5
    kp, ok = spr_gain(theta[:, 0], theta[:, 1], cfg.delta, cfg.kp_min, cfg.kp_max, cfg.pole_max)  # step 6
    phi1 = np.stack([r1, r0, u0 - 0.0, f1])                                         # step 7
    # causal gradient step: phi(t-1) = phi0 with eps(t) = r(t-1) - y(t)
    K = adapt_gains(K, phi0, r0 - y1, np.sign(theta[:, 1]), lam, 0.0, 0.0, cfg.k_max, cfg.normalize,
                    cfg.sign_projection, (cfg.k3_min, cfg.k3_max), theta[:, 1], cfg.k_scale)
    # the leaky integral of the causal error r(t-1) - y(t) over b_hat (D21; g = 1, u0 inside the limits)
    z1 = np.clip(cfg.integral * (r0 - y1) / theta[:, 1], -5, 5)
    u_expect = np.clip(control_law(kp, e1, K, phi1) + z1, -5, 5)                     # step 8
    np.testing.assert_allclose(u1, u_expect, atol=1e-14)
    d = c.diagnostics()
    np.testing.assert_allclose(d["a_hat"], theta[:, 0], atol=1e-15)
    np.testing.assert_allclose(d["b_hat"], theta[:, 1], atol=1e-15)
    np.testing.assert_allclose(d["f0_hat"], f1, atol=1e-15)
    np.testing.assert_allclose(d["kp"], kp, atol=1e-15)
    np.testing.assert_allclose(d["k4"], K[3], atol=1e-15)
    np.testing.assert_array_equal(d["spr_ok"], ok)
    np.testing.assert_allclose(d["e"], e1)


def _run(c, n=50, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        out.append(c.step(rng.uniform(0, 1, 2), rng.uniform(-1, 1, 2)))
    return np.array(out)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 2e6])
@pytest.mark.parametrize("which", ["r", "y"])
def test_bad_value_raises_and_leaves_state_untouched(bad, which):
    c = HyperstableController()
    _run(c, 10)
    before = json.dumps(c.get_state())
    args = {"r": [0.5, 0.5], "y": [0.1, 0.2]}
    args[which] = [0.5, bad]
    with pytest.raises(ValueError) as exc:
        c.step(args["r"], args["y"])
    msg = str(exc.value)
    assert f"{which}[2]" in msg and "allowed" in msg and repr(float(bad)) in msg
    assert json.dumps(c.get_state()) == before


def test_wrong_length_raises():
    c = HyperstableController()
    before = json.dumps(c.get_state())
    with pytest.raises(ValueError, match=r"y has shape \(3,\)"):
        c.step([1.0, 1.0], [0.0, 0.0, 0.0])
    assert json.dumps(c.get_state()) == before


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6),
                          st.floats(-1e6, 1e6), st.floats(-1e6, 1e6)), min_size=1, max_size=40),
       st.sampled_from(["default", "paper"]))
def test_output_always_finite_and_within_limits(seq, preset):
    cfg = ControllerConfig.preset(preset, 2)
    c = HyperstableController(cfg)
    for r1, r2, y1, y2 in seq:
        u = c.step([r1, r2], [y1, y2])
        assert np.all(np.isfinite(u))
        assert np.all(u >= np.array(cfg.u_min)) and np.all(u <= np.array(cfg.u_max))
    assert all(np.all(np.isfinite(v)) for v in c.diagnostics().values())


def test_state_json_roundtrip_continues_bit_identically():
    a = HyperstableController(ControllerConfig.default(2, seed=3))
    _run(a, 40, seed=1)
    snap = json.loads(json.dumps(a.get_state()))
    ref = _run(a, 60, seed=2)
    b = HyperstableController(ControllerConfig.default(2, seed=3))
    b.set_state(snap)
    np.testing.assert_array_equal(_run(b, 60, seed=2), ref)


def test_set_state_rejects_foreign_state_and_changes_nothing():
    a = HyperstableController()
    _run(a, 5)
    snap = a.get_state()
    b = HyperstableController()
    before = json.dumps(b.get_state())
    bad = dict(snap); bad["W1h"] = [[0.0]]
    with pytest.raises(ValueError, match="W1h"):
        b.set_state(bad)
    other = HyperstableController(ControllerConfig.default(2, seed=9))
    with pytest.raises(ValueError, match="config"):
        other.set_state(snap)
    assert json.dumps(b.get_state()) == before


def test_same_seed_bit_identical_other_seed_differs():
    a = _run(HyperstableController(ControllerConfig.default(2, seed=11)), 80)
    b = _run(HyperstableController(ControllerConfig.default(2, seed=11)), 80)
    c = _run(HyperstableController(ControllerConfig.default(2, seed=12)), 80)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_reset_returns_to_initial_state():
    c = HyperstableController()
    initial = json.dumps(c.get_state())
    first = _run(c, 30)
    c.reset()
    assert json.dumps(c.get_state()) == initial
    np.testing.assert_array_equal(_run(c, 30), first)


def test_adapt_switch_freezes_estimates_network_and_gains():
    c = HyperstableController()
    _run(c, 20)
    c.adapt = False
    s0 = c.get_state()
    _run(c, 20, seed=4)
    s1 = c.get_state()
    for key in ("a", "b", "p11", "p12", "p22", "W1h", "W2h", "k1", "k2", "k3", "k4"):
        assert s0[key] == s1[key], key
    assert s0["Ia"] != s1["Ia"]           # the histories still advance
    c.adapt = True
    _run(c, 5, seed=5)
    assert c.get_state()["k1"] != s1["k1"]


@pytest.mark.parametrize("field,value,fragment", [
    ("forgetting", 1.2, "forgetting = 1.2 is out of range; allowed: [0.5, 1]"),
    ("hidden", 0, "hidden = 0 is out of range; allowed: [1, 256]"),
    ("lam1", (0.1, -1.0), "lam1[2] = -1.0 is out of range"),
    ("lam2", (0.1,), "lam2 = (0.1,): needs one value per channel"),
    ("output", "tanh", "output = 'tanh'"),
    ("eta", float("nan"), "eta = nan is out of range"),
    ("b_min", 20.0, "b_min = 20.0 must be below b_max"),
    ("sign_b", (1, 0), "sign_b[2] = 0; allowed: -1 or 1"),
    ("u_min", (-1.0, 6.0), "u_min[2] = 6.0 must be below u_max[2] = 5.0"),
    ("seed", 1.5, "seed = 1.5: must be a whole number"),
])
def test_config_validation_names_field_value_and_range(field, value, fragment):
    with pytest.raises(ValueError) as exc:
        ControllerConfig.default(2, **{field: value})
    assert fragment in str(exc.value)


def test_presets_and_broadcast():
    d, p = ControllerConfig.default(3), ControllerConfig.paper(3)
    assert d.lam1 == (0.415,) * 3 and p.lam1 == (0.0083,) * 3
    assert d.normalize and not p.normalize
    assert p.eta == 0.0025 and p.hidden == 9 and p.train_passes == 2 and p.forgetting == 0.97
    assert ControllerConfig.paper(2).inputs == 8   # the paper's L = 8
    assert ControllerConfig.from_dict(d.to_dict()) == d
    with pytest.raises(ValueError, match="unknown controller setting"):
        ControllerConfig.from_dict({"n": 2, "bogus": 1})


def test_core_imports_numpy_only():
    code = ("import sys, controller_fmu.core; "
            "bad = [m for m in ('pythonfmu', 'fmpy', 'matplotlib') if m in sys.modules]; "
            "print(bad); sys.exit(1 if bad else 0)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_state_does_not_alias_the_callers_buffers():
    """An FMU adapter passes its live input arrays; later writes must not reach the state."""
    a, b = HyperstableController(), HyperstableController()
    r, y = np.array([1.0, 0.5]), np.array([0.1, 0.2])
    a.step(r, y)
    b.step(r.copy(), y.copy())
    r[:] = 7.0
    y[:] = -3.0
    assert json.dumps(a.get_state()) == json.dumps(b.get_state())


CONFIGS = [
    dict(),
    dict(output="sigmoid", hs_pole=0.3, leakage=0.01, dead_zone=0.05, causal_adaptation=False),
    # the next two are chaotic in a loop (unnormalised linear unit; wrong control direction),
    # where rounding differences grow: checked on the random inputs only
    dict(output="linear", f_max=2.0, normalize=False, sign_projection=False, anti_windup=False, loop=False),
    dict(sign_b=(-1, 1), b0=(-1.0, 0.5), y_lags=3, u_lags=1, hidden=5, rho=0.0, loop=False),
    dict(u_lags=0, y_lags=1, eta=0.0, rho=0.0, k3_min=-math.inf, k3_max=math.inf, p0=20.0, p_max=50.0),
    dict(n=6),
    dict(input_delay=2, loop=False),
    dict(input_delay=3, causal_adaptation=False, u_lags=1, loop=False),
    # tight limits: the anti-windup's partial step (D18) and the limit-cycle guard (D17) at work
    dict(u_min=-0.6, u_max=0.7, backoff=0.6, backoff_window=6, backoff_recovery=0.05),
    dict(u_min=-0.6, u_max=0.7, windup_partial=False, anti_windup=True, leakage=0.01),
    dict(u_min=-0.6, u_max=0.7, anti_windup=False, backoff=0.8, loop=False),
    # the integral (D21): off, strong and leaky at tight limits, with the delay and the literal law
    dict(integral=0.0),
    dict(u_min=-0.6, u_max=0.7, integral=0.8, integral_leak=0.1, backoff=0.6, backoff_window=6),
    dict(u_min=-0.6, u_max=0.7, integral=0.5, anti_windup=False, loop=False),
    dict(input_delay=2, causal_adaptation=False, integral=0.4, integral_leak=0.0, loop=False),
    # the ringing guard (D22): off, without D17, strong with a gain that rings, with the delay
    dict(ring_backoff=1.0),
    dict(backoff=1.0, ring_backoff=0.5, ring_recovery=0.05),
    dict(b0=0.1, a0=0.9, b_min=0.01, forgetting=0.999, ring_backoff=0.3, ring_recovery=0.01),
    dict(input_delay=2, ring_backoff=0.5, loop=False),
]


def open_loop_inputs(n: int, samples: int):
    """The open-loop protocol of the equivalence tests (here and in test_native_controller.py):
    per sample ``(k, r, y, adapt)``, seeded random ``r`` (held for 30 samples after the first 5)
    and ``y``, and ``adapt`` False at sample 80, True at sample 100, else None (unchanged)."""
    rng = np.random.default_rng(9)
    r = rng.uniform(-1, 1.5, n)
    for k in range(samples):
        r = rng.uniform(-1, 1.5, n) if k % 30 == 0 or k < 5 else r
        y = rng.uniform(-2, 2, n)
        yield k, r, y, {80: False, 100: True}.get(k)


@pytest.mark.parametrize("kw", CONFIGS)
def test_optimised_controller_equals_the_reference_composition(kw):
    """The fused step against the reference implementation (the plain composition of its functions).

    Random inputs (no plant) for 150 samples, switching adaptation off and on,
    then 1500 samples of the closed loop on the paper plant.  Agreement is to
    rounding: the two order some sums differently.
    """
    import plants
    kw = dict(kw)
    n = kw.pop("n", 2)
    loop = kw.pop("loop", True)
    cfg = ControllerConfig.default(n, seed=4, **kw)
    fast, ref = HyperstableController(cfg), ReferenceController(cfg)
    for k, r, y, adapt in open_loop_inputs(n, 150):
        if adapt is not None:
            fast.adapt = ref.adapt = adapt
        np.testing.assert_allclose(fast.step(r, y), ref.step(r, y), rtol=1e-9, atol=1e-9,
                                   err_msg=f"sample {k}")
    if n != 2 or not loop:
        return
    fast, ref = HyperstableController(cfg), ReferenceController(cfg)
    pf, pr = plants.create("paper"), plants.create("paper")
    R = paper_reference(1500) * 0.8
    for k in range(1500):
        uf, ur = fast.step(R[k], pf.y), ref.step(R[k], pr.y)
        np.testing.assert_allclose(uf, ur, rtol=1e-8, atol=1e-9, err_msg=f"loop sample {k}")
        pf.step(uf)
        pr.step(ur)
    df, dr = fast.diagnostics(), ref.diagnostics()
    for key in dr:
        np.testing.assert_allclose(df[key].astype(float), dr[key].astype(float), rtol=1e-8, atol=1e-9,
                                   err_msg=key)
    W = fast.network_params()
    for a, b in zip(W, (ref._s["W1"], ref._s["b1"], ref._s["W2"], ref._s["b2"])):
        np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-10)


def test_rho_without_eta_is_refused():
    with pytest.raises(ValueError, match="rho = 0.05 needs eta > 0"):
        ControllerConfig.default(2, eta=0.0)


class _DelayedPlant:
    """The paper plant receiving u(t-1): the loop a Jacobi co-simulation master makes."""

    def __init__(self):
        import plants
        self.p, self.prev = plants.create("paper"), np.zeros(2)

    @property
    def y(self):
        return self.p.y

    def step(self, u, dt=None):
        y = self.p.step(self.prev)
        self.prev = np.array(u, dtype=float)
        return y


def test_input_delay_two_controls_the_jacobi_loop():
    from scenarios import floor_ratio, run_loop
    R = paper_reference(5000)
    bad = run_loop(HyperstableController(ControllerConfig.default(2, delay_max=0)), _DelayedPlant(), R)
    good = run_loop(HyperstableController(ControllerConfig.default(2, input_delay=2)), _DelayedPlant(), R)
    # the default (the supervisor on, D25) told input_delay = 1 finds the extra sample on its own
    found = run_loop(HyperstableController(ControllerConfig.default(2)), _DelayedPlant(), R)
    assert not good.diverged and not found.diverged
    worst_bad = floor_ratio(bad.channels("r"), bad.channels("y"), (2500, 5000)).max() if not bad.diverged else np.inf
    worst_good = floor_ratio(good.channels("r"), good.channels("y"), (2500, 5000)).max()
    worst_found = floor_ratio(found.channels("r"), found.channels("y"), (2500, 5000)).max()
    # with two samples of delay the floor itself is about sqrt(2) = 1.41 of the one-step floor
    assert worst_good < 1.6 and worst_found < 1.6 and worst_bad > 10.0, (worst_good, worst_found, worst_bad)


def test_ring_guard_off_in_the_paper_preset_and_state_is_kept():
    assert ControllerConfig.paper(2).ring_backoff == 1.0 and ControllerConfig.default(2).ring_backoff < 1.0
    c = HyperstableController(ControllerConfig.default(1, b0=0.1, a0=0.9, b_min=0.01, forgetting=0.999))
    for k in range(60):
        c.step([1.0 if (k // 20) % 2 else 0.0], [0.8 * (-1.0) ** k])
    st = c.get_state()
    c2 = HyperstableController(c.config)
    c2.set_state(st)
    assert c2.get_state() == st


def test_integral_state_is_kept_and_off_in_the_paper_preset():
    assert ControllerConfig.paper(2).integral == 0.0 and ControllerConfig.default(2).integral > 0.0
    c = HyperstableController(ControllerConfig.default(2, seed=2))
    _run(c, 30)
    assert any(z != 0.0 for z in c.get_state()["z"])
    off = HyperstableController(ControllerConfig.default(2, seed=2, integral=0.0))
    _run(off, 30)
    assert off.get_state()["z"] == [0.0, 0.0]


def _closed_loop(ctrl, plant, R, watch=()):
    """Run ``ctrl`` on ``plants.create(plant)`` for the rows of the reference ``R``.

    Returns ``(U, Y, seen)``: ``u`` and the measured ``y`` per sample, and for each state key
    in ``watch`` its values after every sample (a list of lists)."""
    import plants
    plant = plants.create(plant)
    U, Y, seen = np.zeros((len(R), ctrl.config.n)), np.zeros((len(R), ctrl.config.n)), {k: [] for k in watch}
    for k in range(len(R)):
        Y[k] = plant.y
        U[k] = ctrl.step(R[k], Y[k])
        plant.step(U[k], 1.0)
        if watch:
            st = ctrl.get_state()
            for key in watch:
                seen[key].append(st[key])
    return U, Y, seen


def sine_reference(samples, period=60.0):
    """The two-channel sine reference of the D23 tests (here and in test_native_controller.py;
    amplitudes 0.8 and 0.56)."""
    return 0.8 * np.sin(2 * np.pi * np.arange(samples) / period)[:, None] * np.array([1.0, 0.7])


@pytest.mark.parametrize("kw", [dict(), dict(u_min=-0.3, u_max=0.3),
                                dict(rate_boost=3.0, integral_boost=1.0), dict(input_delay=2, integral_boost=5.0)])
def test_optimised_controller_equals_the_reference_composition_on_a_smooth_reference(kw):
    """The adaptive rates (D23) act only on a smooth reference and D24 only where the set-point
    moves: the fast step against the reference in the closed loop on a sine, with both at work."""
    cfg = ControllerConfig.default(2, seed=5, **kw)
    fast, ref = HyperstableController(cfg), ReferenceController(cfg)
    U, _, seen = _closed_loop(fast, "paper", sine_reference(800), watch=("bm", "bz"))
    np.testing.assert_allclose(U, _closed_loop(ref, "paper", sine_reference(800))[0], rtol=1e-8, atol=1e-9)
    peak = {key: max(max(row) for row in rows) for key, rows in seen.items()}
    assert peak["bm"] > 1.5 if cfg.rate_boost > 1 else peak["bm"] == 1.0
    assert peak["bz"] > 1.2 if cfg.integral_boost > 1 else peak["bz"] == 1.0
    df, dr = fast.diagnostics(), ref.diagnostics()      # e is r - y, not r_hat - y (D19)
    for key in dr:
        np.testing.assert_allclose(df[key].astype(float), dr[key].astype(float), rtol=1e-8, atol=1e-9, err_msg=key)
    st = fast.get_state()
    for key in ("bm", "bg", "bz", "be", "rsat"):
        np.testing.assert_allclose(np.array(st[key], dtype=float).ravel(), np.asarray(ref._s[key]).ravel(),
                                   rtol=1e-8, atol=1e-10, err_msg=key)


def test_adaptive_rates_leave_step_references_alone_and_are_off_in_the_paper_preset():
    """On steps D19's smoothness is 0: rate_boost and integral_boost change nothing (bit for bit);
    on a sine they change u.  The paper preset has both off."""
    assert ControllerConfig.paper(2).rate_boost == 1.0 and ControllerConfig.paper(2).integral_boost == 1.0

    def pair():
        return (HyperstableController(ControllerConfig.default(2, seed=3, **kw))
                for kw in (dict(), dict(rate_boost=1.0, integral_boost=1.0)))
    on, off = pair()
    U_on = _closed_loop(on, "paper", paper_reference(1200))[0]
    assert np.array_equal(U_on, _closed_loop(off, "paper", paper_reference(1200))[0])
    assert max(on.get_state()["bm"]) > 1.0       # the multiplier moved, its effect was gated off
    on, off = pair()
    R = sine_reference(600)
    assert np.abs(_closed_loop(on, "paper", R)[0] - _closed_loop(off, "paper", R)[0]).max() > 1e-3


def test_a_reference_that_asks_for_both_limits_keeps_the_gain():
    """D24 on the case that motivated it: the zoo's heater (0 to 100 % power) on a sine of period 50
    samples, 36 to 84 degrees, which needs both limits in turn.  With the excuse the guard's scale
    g stays at 1 and the error at 0.8 degrees rms over the second half (a PI tuned on a like sine:
    about 0.24); with reversal_excuse = inf (D17 as it was) every swing of the sine halves g, kp
    falls to the model's least stabilising gain and the error is tens of degrees."""
    R = (60.0 + 24.0 * np.sin(2 * np.pi * np.arange(3000) / 50.0))[:, None]
    out = {}
    for excuse in (0.5, math.inf):
        ctrl = HyperstableController(ControllerConfig.default(1, seed=0, u_min=0.0, u_max=100.0,
                                                              reversal_excuse=excuse))
        _, Y, seen = _closed_loop(ctrl, "heater", R, watch=("g",))
        out[excuse] = (float(np.sqrt(np.mean(np.square(R[1500:] - Y[1500:])))), min(g[0] for g in seen["g"][30:]))
    assert out[0.5][0] < 1.5 and out[0.5][1] > 0.5, out
    assert out[math.inf][0] > 5.0 and out[math.inf][1] < 0.1, out
