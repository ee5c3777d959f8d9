"""The control half of a sample (``docs/algorithm.md`` steps 5-8) with its guards (D17, D21-D24).

Per channel, on arrays of shape ``(n,)``; the adaptive gains stacked as ``K`` and their
regressors as ``phi``, shape ``(4, n)``: rows ``k1 .. k4`` and
``phi = [r(t), r(t-1), du(t-1), f0hat(t+1)]``.
"""
from __future__ import annotations

import numpy as np

__all__ = ["control_errors", "spr_gain", "ring_update", "guarded_gain", "adapt_gains", "boost_update", "boosted",
           "integral_update", "control_law", "limit_step", "backoff_update",
           "RING_FORGETTING", "RING_LAG1", "RING_LAG2", "RING_MIN", "BOOST_UP", "BOOST_DOWN", "BOOST_FORGETTING"]

#: The ringing guard (D22): forgetting of its correlation sums, the thresholds on the lag-1
#: and lag-2 correlations of the causal error (in units of its energy) and the floor of the scale.
RING_FORGETTING, RING_LAG1, RING_LAG2, RING_MIN = 0.9, 0.1, 0.5, 0.1

#: The adaptive rates (D23): the rise of a multiplier per sample while the gradient agrees with
#: its running mean, the factor on it when they disagree, and the forgetting of the mean.
BOOST_UP, BOOST_DOWN, BOOST_FORGETTING = 0.05, 0.8, 0.8


# ------------------------------------------------------------------ step 5 (eq. 7)
def control_errors(r_in: np.ndarray, r: np.ndarray, y: np.ndarray, theta: np.ndarray, u_hist: np.ndarray,
                   f0_buf: np.ndarray, d: int) -> tuple:
    """Eq. 7 with D2 and D19: the errors of step 5.

    Returns
    -------
    e : ndarray
        The tracking error ``r(t) - y(t)`` (the reported one).
    e_aim : ndarray
        ``r_aim(t) - y(t)``, ``r_aim`` the aimed set-point (``r_hat`` with D19, else ``r``).
    e_p : ndarray
        The error the proportional term acts on, ``r_aim(t) - y_hat(t+d-1)``: with ``d > 1``
        ``y(t+d-1)`` predicted by the model from the inputs already applied
        (``y_hat(t+j) = a_hat y_hat(t+j-1) + b_hat u(t+j-d) + f0hat(t+j)``); ``= e_aim`` for ``d = 1``.
    """
    a_hat, b_hat = theta[:, 0], theta[:, 1]
    y_pred = y
    for j in range(1, d):
        y_pred = a_hat * y_pred + b_hat * u_hist[d - 1 - j] + f0_buf[j]
    return r_in - y, r - y, r - y_pred


# ------------------------------------------------------------ step 6 (eqs. 16-17)
def spr_gain(a_hat: np.ndarray, b_hat: np.ndarray, delta: float, kp_min: float,
             kp_max: float, pole_max: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
    """Eqs. 16-17 with D5, D6: ``kp = (|a_hat| - 1 + delta) / b_hat``, which makes
    ``H(z) = 1 / ((1 + b kp) - a z^-1)`` strictly positive real (``1 + b kp > |a|``) with margin
    ``delta``; clipped to keep the model's closed-loop pole ``|a_hat - b_hat kp| <= pole_max``
    (D5), then ``sign(b_hat) kp`` to ``[kp_min, kp_max]`` (D6).

    Returns
    -------
    kp : ndarray
    spr_ok : ndarray of bool
        Whether ``1 + b_hat kp > |a_hat|`` holds with the clipped gain.
    """
    l = np.sign(b_hat)
    # kp = (|a| - 1 + delta) / b   -- eq. 17 with margin delta
    kp = (np.abs(a_hat) - 1.0 + delta) / b_hat
    if np.isfinite(pole_max):
        # |a - b kp| <= pole_max  <=>  kp between (a - pole_max) / b and (a + pole_max) / b
        k1, k2 = (a_hat - pole_max) / b_hat, (a_hat + pole_max) / b_hat
        kp = np.clip(kp, np.minimum(k1, k2), np.maximum(k1, k2))
    kp = l * np.clip(l * kp, kp_min, kp_max)
    spr_ok = 1.0 + b_hat * kp > np.abs(a_hat)
    return kp, spr_ok


def ring_update(e_c: np.ndarray, c0: np.ndarray, c1: np.ndarray, c2: np.ndarray, e1: np.ndarray,
                e2: np.ndarray, q: np.ndarray, factor: float, recovery: float) -> tuple:
    """D22, the ringing guard (first in step 6): with ``f = RING_FORGETTING``
    ``c1 = f c1 + e_c e1``, ``c2 = f c2 + e_c e2``, ``c0 = f c0 + (e_c^2 + e1^2) / 2`` (``e1``, ``e2``
    the causal errors of the two samples before); where ``c0 > 0``, ``c1 < -RING_LAG1 c0`` and
    ``c2 > RING_LAG2 c0`` (the error alternates) ``q = max(RING_MIN, factor q)``, else
    ``q += recovery (1 - q)``.

    Returns
    -------
    c0, c1, c2, e1, e2, q : ndarray
        ``e1, e2`` shifted: ``(e_c, e1)``.
    """
    f = RING_FORGETTING
    # the energy and the lag-1, lag-2 correlations of the causal error, with forgetting
    c0 = f * c0 + 0.5 * (e_c * e_c + e1 * e1)
    c1 = f * c1 + e_c * e1
    c2 = f * c2 + e_c * e2
    ring = (c0 > 0.0) & (c1 < -RING_LAG1 * c0) & (c2 > RING_LAG2 * c0)
    q = np.where(ring, np.maximum(RING_MIN, factor * q), q + recovery * (1.0 - q))
    return c0, c1, c2, e_c, e1, q


def guarded_gain(kp: np.ndarray, a_hat: np.ndarray, b_hat: np.ndarray, g: np.ndarray, kp_min: float,
                 kp_max: float) -> np.ndarray:
    """D17 (and D22) in step 6: ``kp_s + g (kp - kp_s)`` with
    ``kp_s = sign(a_hat) max(0, |a_hat| - 1) / b_hat``, the gain of least magnitude that keeps
    the model's pole ``a_hat - b_hat kp`` inside the unit circle; ``g`` the guards' scale
    (D17's ``g`` times D22's ``q``); then ``sign(b_hat) kp`` bounded to ``[kp_min, kp_max]``."""
    ks = np.sign(a_hat) * np.maximum(np.abs(a_hat) - 1.0, 0.0) / b_hat
    l = np.sign(b_hat)
    return l * np.clip(l * (ks + g * (kp - ks)), kp_min, kp_max)


# ------------------------------------------------------------ step 7 (eqs. 18-22)
def adapt_gains(K: np.ndarray, phi: np.ndarray, e: np.ndarray, l: np.ndarray,
                lam: np.ndarray, leakage: float, dead_zone: float,
                k_max: float, normalize: bool = False, sign_projection: bool = False,
                k3_range: tuple = (-np.inf, np.inf), b_hat: np.ndarray | None = None,
                k_scale: float = np.inf, rate: np.ndarray | None = None) -> np.ndarray:
    """Eqs. 18-22 with the safeguards D8-D12: ``k_j = (1 - leakage) k_j + l lam_j phi_j e``
    (``l = sign(b_hat)``, eq. 22), no step where ``|e| <= dead_zone``; the step divided by
    ``1 + |phi|^2`` with ``normalize`` (D8) and multiplied by D23's ``rate`` where given; every
    gain within ``[-k_max, k_max]``, ``k3`` within ``k3_range`` (D10), ``l k1 >= 0`` and
    ``l k4 <= 0`` with ``sign_projection`` (D9), ``|k1|, |k4| <= k_scale / |b_hat|`` (D11).

    Returns
    -------
    ndarray, shape (4, n)
        The new gains.
    """
    # k(t) = (1 - sigma) k(t-1) + l lam phi e   -- eqs. 18-21 with sigma-modification
    gain = l * e * (np.abs(e) > dead_zone)
    if normalize:
        # m^2 = 1 + phi' phi   -- normalisation (Ioannou & Sun, section 4.3)
        gain = gain / (1.0 + (phi * phi).sum(0))
    if rate is not None:
        gain = gain * rate
    K_new = np.clip((1.0 - leakage) * K + lam * phi * gain, -k_max, k_max)
    # k3 inside the range that keeps the u-recursion stable
    K_new[2] = np.clip(K_new[2], k3_range[0], k3_range[1])
    if sign_projection:
        # l k1 >= 0 and l k4 <= 0   -- the signs of k1* = 1/b and k4* = -1/b
        K_new[0] = l * np.maximum(l * K_new[0], 0.0)
        K_new[3] = l * np.minimum(l * K_new[3], 0.0)
    if b_hat is not None and np.isfinite(k_scale):
        # |k1|, |k4| <= k_scale / |b_hat|   -- around the ideal 1/b and -1/b
        bound = k_scale / np.abs(b_hat)
        K_new[0] = np.clip(K_new[0], -bound, bound)
        K_new[3] = np.clip(K_new[3], -bound, bound)
    return K_new


def boost_update(grad: np.ndarray, mean: np.ndarray, m: np.ndarray, m_max: float) -> tuple:
    """D23, the adaptive rate (a delta-bar-delta rule): ``grad`` and ``mean``, shape ``(k, n)``,
    the gradient of the adaptation this sample (``phi_j(t-d) eps`` for the gains, ``k = 4``; the
    causal error for the integral, ``k = 1``) and its running mean.  Where ``grad . mean > 0``
    ``m = min(m_max, m + BOOST_UP)``, where ``< 0`` ``m = max(1, BOOST_DOWN m)``; then
    ``mean = BOOST_FORGETTING mean + (1 - BOOST_FORGETTING) grad``.

    Returns
    -------
    mean : ndarray, shape (k, n)
    m : ndarray, shape (n,)
    """
    agree = (grad * mean).sum(0)
    m = np.where(agree > 0.0, np.minimum(m_max, m + BOOST_UP),
                 np.where(agree < 0.0, np.maximum(1.0, BOOST_DOWN * m), m))
    return BOOST_FORGETTING * mean + (1.0 - BOOST_FORGETTING) * grad, m


def boosted(m: np.ndarray, c: np.ndarray) -> np.ndarray:
    """D23, the rate applied: ``1 + c (m - 1)``, ``c`` the :func:`smoothness` of the reference
    (on steps ``c = 0``: the rate stays 1)."""
    return 1.0 + c * (m - 1.0)


def integral_update(z: np.ndarray, e_c: np.ndarray, b_hat: np.ndarray, g: np.ndarray, sat: np.ndarray,
                    gain: float, leak: float, u_min: np.ndarray, u_max: np.ndarray,
                    anti_windup: bool) -> np.ndarray:
    """D21 (step 7b), the leaky integral of the causal error: ``dz = gain g e_c / b_hat``
    (``e_c = r_aim(t-d) - y(t)``, ``g`` D17's scale); with ``anti_windup`` ``dz = 0`` where the
    last sample saturated on the side ``dz`` pushes to (``sat dz > 0``); then
    ``z = clip((1 - leak) z + dz, u_min, u_max)``."""
    dz = gain * g * e_c / b_hat
    if anti_windup:
        dz = np.where(sat * dz > 0.0, 0.0, dz)
    return np.clip((1.0 - leak) * z + dz, u_min, u_max)


# ------------------------------------------------------------- step 8 (eqs. 8-10)
def control_law(kp: np.ndarray, e: np.ndarray, K: np.ndarray,
                phi: np.ndarray, z: np.ndarray | None = None) -> np.ndarray:
    """Eqs. 8-10: the unlimited ``u = kp e + k1 r + k2 r(t-1) + k3 du(t-1) + k4 f0hat``, plus
    D21's integral ``z`` where it is given and nonzero."""
    u = kp * e + (K * phi).sum(0)
    return u if z is None else np.where(z != 0.0, u + z, u)


def limit_step(kp: np.ndarray, e: np.ndarray, K_old: np.ndarray, K_new: np.ndarray, phi: np.ndarray,
               u_min: np.ndarray, u_max: np.ndarray, partial: bool, z: np.ndarray | None = None) -> tuple:
    """D13, D18: the limited control law with anti-windup.  Where ``u`` with the stepped gains
    ``K_new`` leaves ``[u_min, u_max]`` the step is undone (back to ``K_old``, the gains after
    leakage), unless ``partial`` and ``u`` with ``K_old`` lies within the limits: then
    ``K_old + s (K_new - K_old)`` with ``s = (u_lim - u_old) / (u_new - u_old)``, the part of the
    step that takes ``u`` to the limit it crossed.

    Returns
    -------
    K : ndarray, shape (4, n)
        The gains kept.
    u : ndarray, shape (n,)
        The control with them, limited.
    sat : ndarray, shape (n,)
        +1 (-1) where ``u`` with ``K_new`` lay above (below) the limits, else 0.
    """
    u_new = control_law(kp, e, K_new, phi, z)
    lim_new = np.clip(u_new, u_min, u_max)
    sat = np.sign(u_new - lim_new)
    u_old = control_law(kp, e, K_old, phi, z)
    inside = (u_old >= u_min) & (u_old <= u_max)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(partial & inside & (sat != 0), (lim_new - u_old) / (u_new - u_old), 0.0)
    K = np.where(sat != 0, K_old + s * (K_new - K_old), K_new)
    return K, np.clip(control_law(kp, e, K, phi, z), u_min, u_max), sat


def backoff_update(g: np.ndarray, side: np.ndarray, left: np.ndarray, sat: np.ndarray, factor: float,
                   window: int, recovery: float, r: np.ndarray, e: np.ndarray, r_sat: np.ndarray,
                   excuse: float) -> tuple:
    """D17 with D24 (end of step 8), the limit-cycle guard: a saturation (``sat`` = +-1) on the
    side opposite to ``side`` (the last one's, within ``window`` samples) is a reversal:
    ``g *= factor``, unless the set-point made it (D24: ``sat (r - r_sat) > excuse |e|``,
    ``r_sat`` the set-point at the last saturation; ``excuse = inf``: never).  A saturation sets
    ``side = sat``, ``left = window``, ``r_sat = r``; a sample without one moves ``g`` towards 1,
    ``g += recovery (1 - g)``, and counts ``left`` down, forgetting ``side`` at 0.

    Returns
    -------
    g, side, left, r_sat : ndarray
    """
    hit = sat != 0
    with np.errstate(invalid="ignore"):      # inf * 0 is nan: not excused
        reversal = (sat == -side) & ~(sat * (r - r_sat) > excuse * np.abs(e))
    g = np.where(hit, np.where(reversal, g * factor, g), g + recovery * (1.0 - g))
    left_next = np.where(left > 0, left - 1.0, left)
    side = np.where(hit, sat, np.where((left > 0) & (left_next <= 0), 0.0, side))
    left = np.where(hit, float(window), left_next)
    return g, side, left, np.where(hit, r, r_sat)
