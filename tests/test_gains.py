"""The reference's proportional gain, adaptive gains and control law (docs/algorithm.md steps 6-8)."""
import numpy as np

from controller_fmu.core.reference import adapt_gains, control_law, spr_gain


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


def test_normalised_step_is_divided_by_one_plus_phi_squared():
    K = np.zeros((4, 1))
    phi = np.array([[1.0], [2.0], [0.0], [2.0]])          # |phi|^2 = 9
    lam = np.full((4, 1), 0.5)
    out = adapt_gains(K, phi, np.array([1.0]), np.ones(1), lam, 0.0, 0.0, 100.0, normalize=True)
    np.testing.assert_allclose(out[:, 0], 0.5 * phi[:, 0] / 10.0)


def test_sign_projection_keeps_k1_and_k4_on_the_side_of_their_ideal_values():
    K = np.array([[0.01, -0.01], [0.0, 0.0], [0.0, 0.0], [-0.01, 0.01]])
    phi = np.array([[1.0, 1.0], [0.0, 0.0], [0.0, 0.0], [-1.0, -1.0]])
    lam = np.ones((4, 2))
    e, l = np.array([-1.0, -1.0]), np.array([1.0, -1.0])
    free = adapt_gains(K, phi, e, l, lam, 0.0, 0.0, 100.0)
    proj = adapt_gains(K, phi, e, l, lam, 0.0, 0.0, 100.0, sign_projection=True)
    # b > 0 (l = 1): k1 would go to -0.99 and k4 to +0.99; projected onto k1 >= 0, k4 <= 0
    assert free[0, 0] < 0 and free[3, 0] > 0
    assert proj[0, 0] == 0.0 and proj[3, 0] == 0.0
    # b < 0 (l = -1): l k1 >= 0 means k1 <= 0, l k4 <= 0 means k4 >= 0
    assert free[0, 1] == -0.01 + 1.0 and proj[0, 1] == 0.0
    assert free[3, 1] == 0.01 - 1.0 and proj[3, 1] == 0.0


def test_pole_bound_keeps_the_proportional_gain_stabilising():
    # a = -0.6, b = 0.8, delta = 1: the SPR formula gives kp = 0.75 and the pole a - b kp = -1.2
    kp_free, _ = spr_gain(np.array([-0.6]), np.array([0.8]), 1.0, -10.0, 10.0)
    assert abs(-0.6 - 0.8 * kp_free[0]) > 1.0
    kp, ok = spr_gain(np.array([-0.6]), np.array([0.8]), 1.0, -10.0, 10.0, pole_max=0.5)
    assert kp[0] == (-0.6 + 0.5) / 0.8 and abs(-0.6 - 0.8 * kp[0]) <= 0.5 + 1e-15
    assert ok[0]                                   # 1 + b kp = 0.9 > 0.6: still SPR
    # a >= 0 with delta = 1: dead-beat pole 0, the bound changes nothing
    same, _ = spr_gain(np.array([0.5, 0.9]), np.array([0.5, -2.0]), 1.0, 0.0, 10.0, pole_max=0.5)
    np.testing.assert_allclose(same, [1.0, -0.45])
