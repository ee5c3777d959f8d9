"""The back-propagation network (docs/algorithm.md steps 3-4, eqs. 29-38)."""
import math

import numpy as np
import pytest

from controller_fmu.core.network import backward, forward, init_params, sigmoid, train

KINDS = ("bipolar", "sigmoid", "linear")


def _params(seed=0, L=4, m=3, n=2):
    rng = np.random.default_rng(seed)
    return (rng.normal(size=(m, L)), rng.normal(size=m), rng.normal(size=(n, m)), rng.normal(size=n))


def test_forward_by_hand():
    W1 = np.array([[1.0, -1.0]]); b1 = np.array([0.5])
    W2 = np.array([[2.0]]); b2 = np.array([-1.0])
    I = np.array([0.3, 0.1])
    s = lambda z: 1 / (1 + math.exp(-z))
    O = s(0.3 - 0.1 + 0.5)
    net = 2.0 * O - 1.0
    for kind, expect in [("bipolar", 2.0 * (2 * s(net) - 1)), ("sigmoid", 2.0 * s(net)),
                         ("linear", net)]:
        Oc, f = forward((W1, b1, W2, b2), I, kind, 2.0)
        assert Oc[0] == pytest.approx(O, abs=1e-15)
        assert f[0] == pytest.approx(expect, abs=1e-14)


def test_sigmoid_never_overflows():
    with np.errstate(all="raise"):
        out = sigmoid(np.array([-1e308, -800.0, 0.0, 800.0, 1e308]))
    np.testing.assert_allclose(out, [0.0, 0.0, 0.5, 1.0, 1.0])


@pytest.mark.parametrize("kind", KINDS)
def test_backprop_matches_central_differences(kind):
    params = _params(1)
    I = np.array([0.4, -0.3, 0.8, 0.1])
    target = np.array([0.3, 0.6]) if kind == "sigmoid" else np.array([0.3, -0.6])
    f_max = 1.5

    def loss(p):
        return 0.5 * np.sum((target - forward(p, I, kind, f_max)[1]) ** 2)

    O, f = forward(params, I, kind, f_max)
    dk, dj = backward(params, I, O, f, target, kind, f_max)
    analytic = [-np.outer(dj, I), -dj, -np.outer(dk, O), -dk]   # dLoss/d(W1, b1, W2, b2)
    h = 1e-6
    for which, grad in enumerate(analytic):
        num = np.zeros_like(grad)
        for idx in np.ndindex(grad.shape):
            plus = [p.copy() for p in params]; minus = [p.copy() for p in params]
            plus[which][idx] += h; minus[which][idx] -= h
            num[idx] = (loss(plus) - loss(minus)) / (2 * h)
        np.testing.assert_allclose(grad, num, rtol=1e-6, atol=1e-10)


def test_train_applies_the_corrected_rules():
    params = _params(2)
    I, target = np.array([0.1, 0.2, -0.3, 0.4]), np.array([0.2, -0.1])
    eta, rho = 0.05, 0.02
    O, f = forward(params, I)
    dk, dj = backward(params, I, O, f, target)
    W1, b1, W2, b2 = train(params, I, target, eta, rho, passes=1)
    np.testing.assert_allclose(W1, params[0] + eta * np.outer(dj, I), atol=1e-15)  # W_jp += eta d_j I_p
    np.testing.assert_allclose(W2, params[2] + eta * np.outer(dk, O), atol=1e-15)  # W_kj += eta d_k O_j
    np.testing.assert_allclose(b1, params[1] + rho * dj, atol=1e-15)
    np.testing.assert_allclose(b2, params[3] + rho * dk, atol=1e-15)


def test_training_reduces_the_error_and_target_is_clipped():
    params = _params(3)
    I, target = np.array([0.5, -0.5, 0.2, 0.1]), np.array([0.4, -0.2])
    before = np.abs(forward(params, I)[1] - target).sum()
    after = np.abs(forward(train(params, I, target, 0.5, 0.5, passes=20), I)[1] - target).sum()
    assert after < 0.5 * before
    # a target beyond the bipolar range trains exactly as the bound itself
    a = train(params, I, np.array([9.0, -9.0]), 0.1, 0.1, 1, "bipolar", 1.0)
    b = train(params, I, np.array([1.0, -1.0]), 0.1, 0.1, 1, "bipolar", 1.0)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def test_initial_weights_are_seeded():
    p = init_params(np.random.default_rng(7), 4, 3, 2, 0.5)
    again = init_params(np.random.default_rng(7), 4, 3, 2, 0.5)
    for a, b in zip(p, again):
        np.testing.assert_array_equal(a, b)
    assert np.abs(p[0]).max() <= 0.5 / 2 and np.abs(p[2]).max() <= 0.5 / np.sqrt(3)   # +-scale / sqrt(fan_in)
    assert not p[1].any() and not p[3].any()                                           # thresholds 0
    other = init_params(np.random.default_rng(8), 4, 3, 2, 0.5)
    assert not np.array_equal(other[0], p[0])
