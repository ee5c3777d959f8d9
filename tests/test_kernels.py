"""Each per-channel kernel of the fast step equals the pure function it is named after."""
import math

import numpy as np
import pytest

from controller_fmu.core import _kernels as K
from controller_fmu.core.gains import adapt_gains, control_law, spr_gain
from controller_fmu.core.rls import bound_covariance, project, rls_correct

RNG_SEEDS = range(40)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_rls_update_equals_rls_correct_and_bound_covariance(seed):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=2) * 3
    theta = rng.normal(size=2)
    A = rng.normal(size=(2, 2))
    P = A @ A.T + 0.1 * np.eye(2)
    P *= rng.choice([1.0, 1e3])          # some beyond the trace cap
    y, f0 = rng.normal(), rng.uniform(-1, 1)
    s = K.RLSSettings(lam=rng.uniform(0.9, 1.0), p_max=500.0, p0=100.0, hs=0.0)
    a, b, Pk, nu = K.rls_update(tuple(x), y, f0, tuple(theta), (P[0, 0], P[0, 1], P[1, 1]), s, 0.0)
    th_ref, P_ref = rls_correct(theta, P, x, np.array(y - x @ theta - f0), s.lam)
    P_ref = bound_covariance(P_ref, s.p_max, s.p0)
    assert nu == pytest.approx(y - x @ theta - f0, abs=1e-14)
    np.testing.assert_allclose([a, b], th_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose([Pk[0], Pk[1], Pk[2]], [P_ref[0, 0], P_ref[0, 1], P_ref[1, 1]],
                               rtol=1e-10, atol=1e-10)


def test_rls_update_filters_the_prediction_error_with_hs():
    s = K.RLSSettings(lam=1.0, p_max=1e4, p0=100.0, hs=0.25)
    *_, nu = K.rls_update((1.0, 0.5), 2.0, 0.0, (0.0, 0.0), (1.0, 0.0, 1.0), s, 0.8)
    # Hs(z) = (1 - c) / (1 - c z^-1): nu = c nu(t-1) + (1 - c) (y - x'theta - f0)
    assert nu == pytest.approx(0.25 * 0.8 + 0.75 * 2.0)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_project_equals_the_pure_projection(sign):
    rng = np.random.default_rng(1)
    for _ in range(50):
        a, b = rng.normal(scale=3, size=2)
        lo, hi = sorted((sign * 0.05, sign * 10.0))
        got = K.project(a, b, 1.5, lo, hi)
        want = project(np.array([a, b]), 1.5, 0.05, 10.0, np.array(sign))
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("pole_max", [0.5, 0.3, math.inf])
@pytest.mark.parametrize("delta", [1.0, 1.8, 0.2])
def test_spr_gain_equals_the_pure_gain(pole_max, delta):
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
def test_adapt_gains_equals_the_pure_law(normalize, sign_projection, leakage, dead_zone, k_scale):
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


def test_control_law_equals_the_pure_law_and_limits():
    rng = np.random.default_rng(4)
    for _ in range(100):
        kp, e = rng.normal(size=2)
        k, p = rng.normal(size=4) * 3, rng.normal(size=4) * 3
        u, uc = K.control_law(kp, e, tuple(k), tuple(p), -5.0, 5.0)
        want = control_law(np.array([kp]), np.array([e]), k[:, None], p[:, None])[0]
        assert u == pytest.approx(want, rel=1e-14, abs=1e-14)
        assert uc == min(max(u, -5.0), 5.0)
