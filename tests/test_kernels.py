"""Each per-channel kernel of the fast step (core/_kernels.py) equals the function of the reference
implementation (core/reference/) for its step, the one it is named after."""
import math

import numpy as np
import pytest

from controller_fmu.core import _kernels as K
from controller_fmu.core.reference import (adapt_gains, backoff_update, boost_update, bound_covariance, control_law,
                                           guarded_gain, integral_update, limit_step, predict_reference,
                                           prediction_error, project, ring_update, rls_correct, spr_gain)

RNG_SEEDS = range(40)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_rls_update_equals_the_reference_rls_step(seed):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=2) * 3
    theta = rng.normal(size=2)
    A = rng.normal(size=(2, 2))
    P = A @ A.T + 0.1 * np.eye(2)
    P *= rng.choice([1.0, 1e3])          # some beyond the trace cap
    y, f0 = rng.normal(), rng.uniform(-1, 1)
    s = K.RLSSettings(lam=rng.uniform(0.9, 1.0), p_max=500.0, p0=100.0, hs=0.0)
    a, b, Pk, nu = K.rls_update(tuple(x), y, f0, tuple(theta), (P[0, 0], P[0, 1], P[1, 1]), s, 0.0)
    nu_ref = prediction_error(np.array([y]), x[None], theta[None], np.array([f0]), np.zeros(1), s.hs)[0]
    th_ref, P_ref = rls_correct(theta, P, x, np.array(nu_ref), s.lam)
    P_ref = bound_covariance(P_ref, s.p_max, s.p0)
    assert nu == pytest.approx(nu_ref, abs=1e-14)
    np.testing.assert_allclose([a, b], th_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose([Pk[0], Pk[1], Pk[2]], [P_ref[0, 0], P_ref[0, 1], P_ref[1, 1]],
                               rtol=1e-10, atol=1e-10)


def test_rls_update_filters_the_prediction_error_with_hs():
    s = K.RLSSettings(lam=1.0, p_max=1e4, p0=100.0, hs=0.25)
    *_, nu = K.rls_update((1.0, 0.5), 2.0, 0.0, (0.0, 0.0), (1.0, 0.0, 1.0), s, 0.8)
    # Hs(z) = (1 - c) / (1 - c z^-1): nu = c nu(t-1) + (1 - c) (y - x'theta - f0)
    assert nu == pytest.approx(0.25 * 0.8 + 0.75 * 2.0)
    want = prediction_error(np.array([2.0]), np.array([[1.0, 0.5]]), np.zeros((1, 2)), np.zeros(1), np.array([0.8]),
                            0.25)
    assert nu == want[0]


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_project_equals_the_reference_projection(sign):
    rng = np.random.default_rng(1)
    for _ in range(50):
        a, b = rng.normal(scale=3, size=2)
        lo, hi = sorted((sign * 0.05, sign * 10.0))
        got = K.project(a, b, 1.5, lo, hi)
        want = project(np.array([a, b]), 1.5, 0.05, 10.0, np.array(sign))
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("pole_max", [0.5, 0.3, math.inf])
@pytest.mark.parametrize("delta", [1.0, 1.8, 0.2])
def test_spr_gain_equals_the_reference_gain(pole_max, delta):
    rng = np.random.default_rng(2)
    spr = K.SPRSettings.of(delta, pole_max)
    for _ in range(100):
        a = rng.uniform(-1.5, 1.5)
        b = rng.choice([-1, 1]) * rng.uniform(0.05, 5)
        kp_min, kp_max = 0.0, 10.0
        lo, hi = (kp_min, kp_max) if b > 0 else (-kp_max, -kp_min)
        got = K.spr_gain(a, b, spr, lo, hi)
        want = spr_gain(np.array([a]), np.array([b]), delta, kp_min, kp_max, pole_max)[0][0]
        assert got == pytest.approx(want, rel=1e-14, abs=1e-14)


@pytest.mark.parametrize("normalize, sign_projection, leakage, dead_zone, k_scale",
                         [(True, True, 0.0, 0.0, 1.5), (False, False, 0.01, 0.05, math.inf),
                          (True, False, 0.0, 0.2, 0.5)])
def test_adapt_gains_equals_the_reference_law(normalize, sign_projection, leakage, dead_zone, k_scale):
    rng = np.random.default_rng(3)
    k_max, k3 = 100.0, (-0.25, 0.5)
    for _ in range(100):
        sign = float(rng.choice([-1, 1]))
        b = sign * rng.uniform(0.05, 3)
        k = rng.normal(size=4)
        q = rng.normal(size=4) * 2
        e = rng.normal() * 0.5
        lam = rng.uniform(0, 1, 4)
        lo, hi = [-k_max, -k_max, k3[0], -k_max], [k_max, k_max, k3[1], k_max]
        if sign_projection:
            lo[0], hi[0] = (0.0, k_max) if sign > 0 else (-k_max, 0.0)
            lo[3], hi[3] = (-k_max, 0.0) if sign > 0 else (0.0, k_max)
        law = K.GainLaw(leakage, dead_zone, normalize, None if math.isinf(k_scale) else k_scale)
        leaked, new = K.adapt_gains(tuple(k), tuple(q), e, b, law, K.GainChannel(sign, tuple(lam), tuple(lo),
                                                                                     tuple(hi)))
        want = adapt_gains(k[:, None], q[:, None], np.array([e]), np.array([sign]), lam[:, None], leakage,
                           dead_zone, k_max, normalize, sign_projection, k3, np.array([b]), k_scale)[:, 0]
        np.testing.assert_allclose(new, want, rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(leaked, (1.0 - leakage) * k, rtol=1e-15)


def test_control_law_equals_the_reference_law_and_limits():
    rng = np.random.default_rng(4)
    for _ in range(100):
        kp, e = rng.normal(size=2)
        k, p = rng.normal(size=4) * 3, rng.normal(size=4) * 3
        u, uc = K.control_law(kp, e, tuple(k), tuple(p), -5.0, 5.0)
        want = control_law(np.array([kp]), np.array([e]), k[:, None], p[:, None])[0]
        assert u == pytest.approx(want, rel=1e-14, abs=1e-14)
        assert uc == min(max(u, -5.0), 5.0)


# ------------------------------------------ the kernels of D17-D24 against the reference
def test_limit_step_kernel_equals_the_reference_anti_windup():
    rng = np.random.default_rng(11)
    seen = set()
    for _ in range(300):
        kp, e = rng.normal(size=2)
        k, new, p = rng.normal(size=4), rng.normal(size=4) * 2, rng.normal(size=4) * 2
        for partial in (True, False):
            gains, u, uc, sat = K.limit_step(kp, e, tuple(k), tuple(new), tuple(p), -1.0, 1.5, partial)
            Kw, uw, satw = limit_step(np.array([kp]), np.array([e]), k[:, None], new[:, None], p[:, None],
                                      np.array([-1.0]), np.array([1.5]), partial)
            np.testing.assert_allclose(gains, Kw[:, 0], rtol=1e-12, atol=1e-13)
            assert uc == pytest.approx(uw[0], rel=1e-12, abs=1e-13) and sat == satw[0]
            assert -1.0 <= uc <= 1.5
            seen.add((partial, sat != 0, abs(uc - 1.5) < 1e-12 or abs(uc + 1.0) < 1e-12))
    assert (True, True, True) in seen and (False, True, False) in seen   # both branches exercised


def test_guard_kernels_equal_the_reference_functions():
    rng = np.random.default_rng(12)
    bo = K.Backoff(0.5, 3.0, 0.01, 0.5)
    g, side, left, rs = 1.0, 0.0, 0.0, 0.0
    ga, sa, la, ra = np.ones(1), np.zeros(1), np.zeros(1), np.zeros(1)
    for sat in [1, 1, 0, -1, 0, 0, 0, 0, 1, -1, 0, 1]:      # a constant set-point: every reversal counts
        g, side, left, rs = K.backoff_update(g, side, left, sat, bo, 0.3, 0.2, rs)
        ga, sa, la, ra = backoff_update(ga, sa, la, np.array([float(sat)]), 0.5, 3, 0.01, np.array([0.3]),
                                        np.array([0.2]), ra, 0.5)
        assert (g, side, left, rs) == pytest.approx((ga[0], sa[0], la[0], ra[0]), rel=1e-15)
    # by hand: reversals at samples 4, 10 and 12 halve g; the saturation at 9 comes after the
    # window expired at 7 (no reversal); each sample without saturation recovers 1 % of 1 - g
    want = 0.5
    for _ in range(4):
        want += 0.01 * (1 - want)
    want *= 0.5
    want += 0.01 * (1 - want)
    assert g == pytest.approx(0.5 * want, rel=1e-14) and side == 1.0 and left == 3.0
    # D24: a reversal the set-point made (it moved towards the new side by more than |e| / 2) leaves
    # g alone; one it did not make (it moved less, or the other way) halves g
    for r_now, e, r_last, sat, cut in [(-1.0, -0.6, 1.0, -1, False), (1.0, 0.6, -1.0, 1, False),
                                       (0.9, -0.6, 1.0, -1, True), (-0.2, -0.6, 0.0, -1, True),
                                       (1.0, -0.6, 0.0, -1, True)]:
        side = -float(sat)
        got = K.backoff_update(0.8, side, 2.0, sat, bo, r_now, e, r_last)
        want = backoff_update(np.array([0.8]), np.array([side]), np.array([2.0]), np.array([float(sat)]), 0.5,
                              3, 0.01, np.array([r_now]), np.array([e]), np.array([r_last]), 0.5)
        assert got == pytest.approx(tuple(w[0] for w in want), rel=1e-15)
        assert got == (0.4 if cut else 0.8, float(sat), 3.0, r_now)
        # reversal_excuse = inf: every reversal counts (D17 as it was), also at e = 0
        for ee in (e, 0.0):
            off = K.backoff_update(0.8, side, 2.0, sat, bo._replace(excuse=math.inf), r_now, ee, r_last)
            assert off[0] == 0.4
            assert backoff_update(np.array([0.8]), np.array([side]), np.array([2.0]), np.array([float(sat)]), 0.5,
                                  3, 0.01, np.array([r_now]), np.array([ee]), np.array([r_last]), math.inf)[0][0] == 0.4
    for _ in range(200):
        a, b, kp, gg = rng.uniform(-2, 2), rng.choice([-1, 1]) * rng.uniform(0.05, 2), rng.normal() * 3, rng.uniform()
        lo, hi = (0.0, 10.0) if b > 0 else (-10.0, 0.0)
        want = guarded_gain(np.array([kp]), np.array([a]), np.array([b]), np.array([gg]), 0.0, 10.0)[0]
        assert K.guarded_gain(kp, a, b, gg, lo, hi) == pytest.approx(want, rel=1e-13, abs=1e-14)
    # an unstable model keeps a stabilising gain however far the guard backs off
    kp = K.guarded_gain(2.0, 1.3, 0.5, 0.0, 0.0, 10.0)
    assert abs(1.3 - 0.5 * kp) <= 1.0 + 1e-12


def test_reference_prediction_kernel_equals_the_reference_function_and_ignores_steps():
    r = np.concatenate([np.sin(np.arange(60) * 0.1), np.repeat([1.0, 0.2, 0.7], 20)])
    num = den = 0.0
    na, da = np.zeros(1), np.zeros(1)
    for t in range(2, len(r)):
        rh, num, den = K.predict_reference(r[t], r[t - 1], r[t - 2], num, den, 0.98, 1)
        rw, na, da = predict_reference(r[t:t + 1], r[t - 1:t], r[t - 2:t - 1], na, da, 0.98, 1)
        assert (rh, num, den) == pytest.approx((rw[0], na[0], da[0]), rel=1e-13, abs=1e-15)
        if t == 59:   # on the sine: close to the linear extrapolation
            assert abs(rh - (2 * r[t] - r[t - 1])) < 0.01
    s = 0.0
    num = den = 0.0
    for t in range(2, 60):    # a square wave alone: c = 0, r_hat = r
        q = np.repeat([1.0, 0.0], 10)[t % 20], np.repeat([1.0, 0.0], 10)[(t - 1) % 20], np.repeat([1.0, 0.0], 10)[(t - 2) % 20]
        rh, num, den = K.predict_reference(*q, num, den, 0.98, 1)
        s = max(s, abs(rh - q[0]))
    assert s == 0.0


def test_integral_kernel_equals_the_reference_function_and_respects_the_limits():
    """D21: the kernel against reference.integral_update, the freeze after a saturation and the bound."""
    rng = np.random.default_rng(13)
    lo, hi = -1.0, 1.5
    frozen = 0
    for _ in range(400):
        z, ec, g = rng.uniform(-1.2, 1.7), rng.normal(), rng.uniform()
        b = rng.choice([-1, 1]) * rng.uniform(0.05, 2)
        sat = float(rng.choice([-1, 0, 1]))
        gain, leak = rng.uniform(0, 1), rng.choice([0.0, 0.02, 0.5])
        for aw in (True, False):
            got = K.integral_update(z, ec, b, g, sat, gain, 1.0 - leak, lo, hi, aw)
            want = integral_update(np.array([z]), np.array([ec]), np.array([b]), np.array([g]), np.array([sat]),
                                   gain, leak, np.array([lo]), np.array([hi]), aw)[0]
            assert got == want
            assert lo <= got <= hi
            if aw and sat * (gain * g * ec / b) > 0:
                frozen += 1
                assert got == min(max((1.0 - leak) * z, lo), hi)
    assert frozen > 50
    # by hand: z = 0.98 * 0.5 + 0.15 * 0.5 * 0.2 / 0.4; frozen after an upper saturation
    assert K.integral_update(0.5, 0.2, 0.4, 0.5, 0.0, 0.15, 0.98, -5.0, 5.0, True) == pytest.approx(0.49 + 0.0375)
    assert K.integral_update(0.5, 0.2, 0.4, 0.5, 1.0, 0.15, 0.98, -5.0, 5.0, True) == pytest.approx(0.49)
    assert K.integral_update(0.5, 0.2, 0.4, 0.5, -1.0, 0.15, 0.98, -5.0, 5.0, True) == pytest.approx(0.5275)


def test_ring_kernel_equals_the_reference_function_and_backs_off_on_alternation():
    """D22: the kernel against reference.ring_update; an alternating error cuts q, noise and smooth errors do not."""
    rng = np.random.default_rng(17)
    rg = K.RingGuard(0.8, 0.002)
    for _ in range(300):
        st = tuple(rng.normal(size=6)) + (rng.uniform(0.05, 1.0),)
        st = (abs(st[0]),) + st[1:]
        got = K.ring_update(*st, rg)
        want = ring_update(*(np.array([v]) for v in st), 0.8, 0.002)
        assert got == tuple(float(w[0]) for w in want)

    def run(errors):
        st = (0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
        for ec in errors:
            st = K.ring_update(ec, *st[:5], st[5], rg)
        return st[5]
    k = np.arange(400)
    assert run(0.1 * (-1.0) ** k * 0.99 ** k) == K.RING_MIN          # ringing: q at its floor
    assert run(0.1 * np.sin(2 * np.pi * k / 50)) > 0.5                 # a smooth error: q recovers
    assert run(rng.normal(size=400)) > 0.3                             # white noise: mostly left alone
    e = rng.normal(size=401)
    assert run(e[1:] - 0.8 * e[:-1]) > 0.3                             # noise through a dead-beat loop (MA(1))


def test_rate_kernels_equal_the_reference_boost_and_follow_the_agreement():
    """D23: the kernels against reference.boost_update; a gradient that keeps its direction raises the
    multiplier by BOOST_UP a sample up to the bound, one that alternates brings it back to 1."""
    rng = np.random.default_rng(21)
    for _ in range(300):
        q, mean, e = tuple(rng.normal(size=4)), tuple(rng.normal(size=4)), rng.normal()
        m, m_max = rng.uniform(1, 9), rng.choice([2.0, 8.0])
        got_mean, got_m = K.rate_update(q, e, mean, m, m_max)
        want_mean, want_m = boost_update(np.array(q)[:, None] * e, np.array(mean)[:, None], np.array([m]), m_max)
        assert got_m == want_m[0] and got_mean == tuple(want_mean[:, 0])
        got = K.integral_rate_update(e, mean[0], m, m_max)
        want = boost_update(np.array([[e]]), np.array([[mean[0]]]), np.array([m]), m_max)
        assert got == (want[0][0, 0], want[1][0])
    mean, m = 0.0, 1.0
    for k in range(100):
        mean, m = K.integral_rate_update(0.1, mean, m, 3.0)
        if k == 10:
            assert m == pytest.approx(1.0 + 10 * K.BOOST_UP)    # the first sample has no mean to agree with
    assert m == 3.0
    for k in range(100):
        mean, m = K.integral_rate_update(0.1 * (-1.0) ** k, mean, m, 3.0)
    assert m == 1.0
