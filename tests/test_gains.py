"""Proportional gain, adaptive gains and control law (ALGORITHM.md steps 5-8)."""
import numpy as np

from controller_fmu.core.gains import adapt_gains, control_law, spr_gain


def test_spr_gain_by_hand():
    kp, ok = spr_gain(np.array([0.5, -0.8, 0.2]), np.array([0.5, 2.0, -0.4]), 1.0, 0.0, 10.0)
    # (|a| - 1 + delta) / b = |a| / b with delta = 1
    np.testing.assert_allclose(kp, [1.0, 0.4, -0.5])
    assert ok.all()


def test_spr_gain_clips_in_the_control_direction_and_reports_spr():
    # a = 0.9, b = 0.01 -> kp = 90, clipped to 10: 1 + 0.1 = 1.1 > 0.9 still SPR
    kp, ok = spr_gain(np.array([0.9]), np.array([0.01]), 1.0, 0.0, 10.0)
    assert kp[0] == 10.0 and ok[0]
    # negative b: sign(b) kp = 0.5 / 0.1 = 5 -> clipped to 2 -> kp = -2; 1 + 0.2 < 1.5: not SPR
    kp, ok = spr_gain(np.array([1.5]), np.array([-0.1]), 1.0, 0.0, 2.0)
    assert kp[0] == -2.0 and not ok[0]


def test_adapt_gains_by_hand():
    K = np.zeros((4, 2))
    phi = np.array([[1.0, 2.0], [0.5, 1.0], [0.1, -0.2], [0.3, 0.4]])
    lam = np.array([[0.1, 0.1], [0.01, 0.01], [0.2, 0.2], [1.0, 1.0]])
    e, l = np.array([0.5, -1.0]), np.array([1.0, -1.0])
    out = adapt_gains(K, phi, e, l, lam, leakage=0.0, dead_zone=0.0, k_max=100.0)
    # k_i += l lam_i phi_i e
    np.testing.assert_allclose(out[:, 0], [0.05, 0.0025, 0.01, 0.15])
    np.testing.assert_allclose(out[:, 1], [0.2, 0.01, -0.04, 0.4])


def test_leakage_dead_zone_and_bound():
    K = np.full((4, 2), 2.0)
    phi, lam = np.ones((4, 2)), np.full((4, 2), 10.0)
    out = adapt_gains(K, phi, np.array([0.05, 1.0]), np.ones(2), lam, 0.1, 0.1, 5.0)
    np.testing.assert_allclose(out[:, 0], 1.8)    # dead zone: leakage only
    np.testing.assert_allclose(out[:, 1], 5.0)    # 1.8 + 10 bounded to k_max


def test_control_law_by_hand():
    K = np.array([[1.0], [2.0], [3.0], [4.0]])
    phi = np.array([[0.5], [0.25], [-0.1], [0.2]])
    u = control_law(np.array([2.0]), np.array([0.3]), K, phi)
    assert u[0] == 2.0 * 0.3 + 0.5 + 0.5 - 0.3 + 0.8
