"""The reference's RLS (docs/algorithm.md steps 1-2): hand-computed values and a least-squares cross-check."""
import numpy as np

from controller_fmu.core.reference import bound_covariance, prediction_error, project, rls_correct


def rls_update(theta, P, x, y, lam):
    """One RLS step on ``y = x' theta``: the correction with the a-priori error ``y - x' theta``."""
    return rls_correct(theta, P, x, y - (x * theta).sum(-1), lam)


def test_one_step_by_hand():
    theta, P = rls_update(np.zeros(2), np.eye(2), np.array([1.0, 2.0]), np.array(3.0), 1.0)
    # Px = [1, 2], x'Px = 5, k = Px / (1 + 5) = [1/6, 1/3], nu = 3
    np.testing.assert_allclose(theta, [0.5, 1.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(P, np.eye(2) - np.array([[1, 2], [2, 4]]) / 6, atol=1e-15)


def test_forgetting_divides_by_lambda():
    lam = 0.9
    theta, P = rls_update(np.zeros(2), np.eye(2), np.array([1.0, 0.0]), np.array(1.0), lam)
    # k = [1, 0] / (0.9 + 1); P = (I - k x'P) / lam
    k0 = 1 / 1.9
    np.testing.assert_allclose(theta, [k0, 0.0], atol=1e-15)
    np.testing.assert_allclose(P, np.diag([(1 - k0) / lam, 1 / lam]), atol=1e-15)


def test_prediction_error_subtracts_the_network_and_filters_with_hs():
    y, x = np.array([0.4, 1.0]), np.array([[0.7, -1.1], [1.0, 0.5]])
    theta, f0 = np.array([[0.3, -0.2], [0.0, 0.0]]), np.array([0.1, -0.5])
    raw = prediction_error(y, x, theta, f0, np.zeros(2), 0.0)
    np.testing.assert_allclose(raw, [0.4 - 0.21 - 0.22 - 0.1, 1.5], rtol=0, atol=1e-15)
    # Hs(z) = (1 - c) / (1 - c z^-1): nu = c nu(t-1) + (1 - c) (y - x'theta - f0)
    np.testing.assert_allclose(prediction_error(y, x, theta, f0, np.array([0.8, 2.0]), 0.25),
                               0.25 * np.array([0.8, 2.0]) + 0.75 * raw, rtol=0, atol=1e-15)


def test_forgetting_one_equals_regularised_least_squares():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(60, 2))
    y = X @ np.array([0.7, -0.4]) + 0.05 * rng.normal(size=60)
    theta0, p0 = np.array([0.1, 0.2]), 10.0
    theta, P = theta0.copy(), p0 * np.eye(2)
    for xk, yk in zip(X, y):
        theta, P = rls_update(theta, P, xk, np.array(yk), 1.0)
    # RLS from (theta0, p0 I) minimises |y - X th|^2 + |th - theta0|^2 / p0 exactly
    A = np.vstack([X, np.eye(2) / np.sqrt(p0)])
    b = np.concatenate([y, theta0 / np.sqrt(p0)])
    ls = np.linalg.lstsq(A, b, rcond=None)[0]
    np.testing.assert_allclose(theta, ls, rtol=0, atol=1e-8)
    np.testing.assert_allclose(P, np.linalg.inv(A.T @ A), rtol=1e-8)


def test_batched_channels_match_single_channel():
    rng = np.random.default_rng(1)
    th, x, y = rng.normal(size=(3, 2)), rng.normal(size=(3, 2)), rng.normal(size=3)
    P = np.stack([np.eye(2) * (i + 1) for i in range(3)])
    tb, Pb = rls_update(th, P, x, y, 0.95)
    for i in range(3):
        ti, Pi = rls_update(th[i], P[i], x[i], y[i], 0.95)
        np.testing.assert_allclose(tb[i], ti, atol=1e-15)
        np.testing.assert_allclose(Pb[i], Pi, atol=1e-15)


def test_bound_covariance_caps_trace_and_resets_indefinite():
    P = np.stack([np.diag([300.0, 100.0]), np.array([[1.0, 2.0], [2.0, 1.0]]), np.eye(2)])
    out = bound_covariance(P, p_max=200.0, p0=5.0)
    np.testing.assert_allclose(out[0], np.diag([150.0, 50.0]))   # trace 400 -> 200
    np.testing.assert_allclose(out[1], 5.0 * np.eye(2))          # det < 0 -> reset
    np.testing.assert_allclose(out[2], np.eye(2))                # untouched
    assert bound_covariance(np.full((1, 2, 2), np.nan), 10.0, 2.0)[0, 0, 0] == 2.0


def test_projection_keeps_b_on_the_known_side():
    theta = np.array([[2.0, -0.3], [-3.0, 0.01], [0.2, 50.0]])
    out = project(theta, a_max=1.5, b_min=0.1, b_max=10.0, sign_b=np.array([1.0, -1.0, 1.0]))
    np.testing.assert_allclose(out, [[1.5, 0.1], [-1.5, -0.1], [0.2, 10.0]])
