"""Proportional gain, adaptive feed-forward gains and the control law.

All functions are pure and work per channel on arrays of shape ``(n,)``; the
adaptive gains are stacked as ``K`` of shape ``(4, n)`` (rows ``k1 .. k4``) and
their regressors as ``phi`` of shape ``(4, n)``:
``phi = [r(t), r(t-1), du(t-1), f0hat(t+1)]``.

References
----------
.. [1] The paper, eqs. 7-10 and 16-22; ``docs/algorithm.md`` steps 5-8.
.. [2] P. A. Ioannou, J. Sun, *Robust Adaptive Control*, 1996, section 8.5
   (leakage, dead zone, projection).
"""
from __future__ import annotations

import numpy as np

__all__ = ["spr_gain", "adapt_gains", "control_law", "integral_update", "ring_update", "limit_step", "guarded_gain",
           "backoff_update", "predict_reference", "smoothness", "boost_update", "boosted",
           "RING_FORGETTING", "RING_LAG1", "RING_LAG2", "RING_MIN", "BOOST_UP", "BOOST_DOWN", "BOOST_FORGETTING",
           ]


def spr_gain(a_hat: np.ndarray, b_hat: np.ndarray, delta: float, kp_min: float,
             kp_max: float, pole_max: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
    """Proportional gain from the SPR condition (eqs. 16-17), kept stabilising.

    ``H(z) = 1 / ((1 + b kp) - a z^-1)`` is strictly positive real iff
    ``1 + b kp > |a|``.  ``kp = (|a_hat| - 1 + delta) / b_hat`` meets it with margin
    ``delta``.  The paper's error equation (eq. 13) puts ``u(t)`` into ``y(t)``; in
    the causal loop ``y(t+1) = a y(t) + b u(t)`` the proportional term places the
    model's closed-loop pole at ``a - b kp``, which for ``a < -1/2`` and
    ``delta = 1`` lies outside the unit circle (``2a``).  So ``kp`` is then clipped
    to keep ``|a_hat - b_hat kp| <= pole_max`` (no change for ``a_hat >= 0`` with
    ``delta = 1``: the pole is 0), and last ``sign(b_hat) kp`` to
    ``[kp_min, kp_max]``.

    Returns
    -------
    kp : ndarray
        Proportional gain per channel.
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


def adapt_gains(K: np.ndarray, phi: np.ndarray, e: np.ndarray, l: np.ndarray,
                lam: np.ndarray, leakage: float, dead_zone: float,
                k_max: float, normalize: bool = False, sign_projection: bool = False,
                k3_range: tuple = (-np.inf, np.inf), b_hat: np.ndarray | None = None,
                k_scale: float = np.inf, rate: np.ndarray | None = None) -> np.ndarray:
    """One step of the adaptive laws (eqs. 18-22) with robustness modifications.

    ``k_i += l lam_i phi_i e`` for ``i = 1..4`` (``l = sign(b_hat)``, eq. 22), after
    leakage ``k_i *= 1 - leakage``; no change on channels with ``|e| <= dead_zone``;
    every gain bounded to ``[-k_max, k_max]``.

    Parameters
    ----------
    K : ndarray, shape (4, n)
    phi : ndarray, shape (4, n)
    e : ndarray, shape (n,)
    l : ndarray, shape (n,)
    lam : ndarray, shape (4, n)
    leakage, dead_zone, k_max : float
    normalize : bool
        Divide the step by ``m^2 = 1 + |phi|^2`` (per channel): the normalised
        adaptive law, whose step stays bounded for any signal size.
    sign_projection : bool
        Keep ``k1`` and ``k4`` on the side of their ideal values: substituting the
        control law into eq. 6 (eq. 11) makes the error vanish for
        ``k1 = 1/b`` and ``k4 = -1/b``, so ``l k1 >= 0`` and ``l k4 <= 0`` are known a
        priori; projecting onto them stops the bursting in which ``k4`` changes
        sign and the modelling-error compensation turns into positive feedback.
    k3_range : tuple
        ``(k3_min, k3_max)``.  ``k3`` feeds ``du(t-1)`` back into ``u(t)``: the control
        law holds the recursion ``u(t) = k3 (u(t-1) - u(t-2)) + ..``, whose poles,
        the roots of ``z^2 - k3 z + k3``, lie inside the unit circle only for
        ``-0.5 < k3 < 1`` (at ``k3 = -0.5`` one sits at ``z = -1``: a period-2
        oscillation of ``u``).  The bound is dimensionless, so one range serves every
        plant.
    b_hat : ndarray, optional
        Current estimates of ``b``, for ``k_scale``.
    k_scale : float
        ``|k1|, |k4| <= k_scale / |b_hat|``: the ideal values are ``1/b`` and ``-1/b``
        (eq. 11), so this projects onto a set that contains them with a factor
        ``k_scale`` to spare, in the plant's own units (``k_max`` is the same bound
        for every plant).  ``k1`` and ``k2`` are told apart only by the reference
        steps, so they drift along ``k1 - k2`` (and ``k4`` with them) until a step
        overshoots: on ``y(t+1) = 0.5 y(t) + 5 u(t)`` ``k4`` drifted to 15 times
        ``-1/b`` and the loop ended in a limit cycle at the output limits (ratio to
        the floor 56); with ``k_scale = 1.5`` it stays at 1.6.
    rate : ndarray, shape (n,), optional
        A factor on the step per channel (D23's :func:`boosted` rate), applied after the
        dead zone and the normalisation.

    Returns
    -------
    ndarray, shape (4, n)
        New gains.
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


def control_law(kp: np.ndarray, e: np.ndarray, K: np.ndarray,
                phi: np.ndarray, z: np.ndarray | None = None) -> np.ndarray:
    """Unlimited control ``u = kp e + k1 r + k2 r(t-1) + k3 du(t-1) + k4 f0hat`` (eqs. 8-10),
    plus the integral ``z`` of D21 where it is given and nonzero."""
    u = kp * e + (K * phi).sum(0)
    return u if z is None else np.where(z != 0.0, u + z, u)


def integral_update(z: np.ndarray, e_c: np.ndarray, b_hat: np.ndarray, g: np.ndarray, sat: np.ndarray,
                    gain: float, leak: float, u_min: np.ndarray, u_max: np.ndarray,
                    anti_windup: bool) -> np.ndarray:
    """The leaky integral of the causal error (``docs/algorithm.md`` D21), per channel.

    ``dz = gain g e_c / b_hat`` (``e_c = r_aim(t-d) - y(t)``, ``g`` the guard's scale of
    D17); with ``anti_windup`` ``dz = 0`` where the last sample saturated on the side
    ``dz`` pushes to (``sat dz > 0``, ``sat`` the last :func:`limit_step`'s); then
    ``z = clip((1 - leak) z + dz, u_min, u_max)``.
    """
    dz = gain * g * e_c / b_hat
    if anti_windup:
        dz = np.where(sat * dz > 0.0, 0.0, dz)
    return np.clip((1.0 - leak) * z + dz, u_min, u_max)


def limit_step(kp: np.ndarray, e: np.ndarray, K_old: np.ndarray, K_new: np.ndarray, phi: np.ndarray,
               u_min: np.ndarray, u_max: np.ndarray, partial: bool, z: np.ndarray | None = None) -> tuple:
    """The limited control law with anti-windup (``docs/algorithm.md`` D13, D18).

    Where ``u`` with the stepped gains ``K_new`` leaves ``[u_min, u_max]`` the step is
    undone (back to ``K_old``, the gains after leakage), unless ``partial`` and ``u``
    with ``K_old`` lies within the limits: then ``K_old + s (K_new - K_old)`` with
    ``s = (u_lim - u_old) / (u_new - u_old)``, the part of the step that takes ``u``
    to the limit it crossed.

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


def guarded_gain(kp: np.ndarray, a_hat: np.ndarray, b_hat: np.ndarray, g: np.ndarray, kp_min: float,
                 kp_max: float) -> np.ndarray:
    """The proportional gain under the limit-cycle guard (``docs/algorithm.md`` D17).

    ``kp_s + g (kp - kp_s)`` with ``kp_s = sign(a_hat) max(0, |a_hat| - 1) / b_hat``, the
    gain of least magnitude that keeps the model's pole ``a_hat - b_hat kp`` inside the
    unit circle; then ``sign(b_hat) kp`` bounded to ``[kp_min, kp_max]``.
    """
    ks = np.sign(a_hat) * np.maximum(np.abs(a_hat) - 1.0, 0.0) / b_hat
    l = np.sign(b_hat)
    return l * np.clip(l * (ks + g * (kp - ks)), kp_min, kp_max)


def backoff_update(g: np.ndarray, side: np.ndarray, left: np.ndarray, sat: np.ndarray, factor: float,
                   window: int, recovery: float, r: np.ndarray, e: np.ndarray, r_sat: np.ndarray,
                   excuse: float) -> tuple:
    """The limit-cycle guard (``docs/algorithm.md`` D17, with D24), per channel.

    ``g`` scales ``kp``.  A saturation (``sat`` = +-1) on the side opposite to ``side``,
    the side of the last saturation within ``window`` samples, is a reversal, the
    signature of a limit cycle at the output limits: ``g *= factor``, unless the
    set-point made it (D24): ``sat (r - r_sat) > excuse |e|``, the set-point ``r`` moved
    from ``r_sat``, its value at the last saturation, towards the new side by more than
    ``excuse`` times the error ``e = r - y`` (``excuse = inf``: never).  A saturation sets ``side = sat``,
    ``left = window`` and ``r_sat = r``.  A sample without saturation moves ``g`` towards 1,
    ``g += recovery (1 - g)``, and counts ``left`` down; at 0 ``side`` is forgotten.

    Returns
    -------
    g, side, left, r_sat : ndarray, shape (n,)
    """
    hit = sat != 0
    with np.errstate(invalid="ignore"):      # inf * 0 is nan: not excused
        reversal = (sat == -side) & ~(sat * (r - r_sat) > excuse * np.abs(e))
    g = np.where(hit, np.where(reversal, g * factor, g), g + recovery * (1.0 - g))
    left_next = np.where(left > 0, left - 1.0, left)
    side = np.where(hit, sat, np.where((left > 0) & (left_next <= 0), 0.0, side))
    left = np.where(hit, float(window), left_next)
    return g, side, left, np.where(hit, r, r_sat)


def smoothness(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """D19's factor ``c = clip(num / den, 0, 1)`` (0 while ``den = 0``), per channel: near 1 for
    a smooth reference (ramp, sine), 0 for steps."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0.0, np.clip(num / den, 0.0, 1.0), 0.0)


def predict_reference(r: np.ndarray, r1: np.ndarray, r2: np.ndarray, num: np.ndarray, den: np.ndarray,
                      lam: float, d: int) -> tuple:
    """The reference prediction of ``docs/algorithm.md`` D19, per channel.

    ``dr(t) = c dr(t-1)`` fitted with forgetting ``lam``: ``num = lam num + dr(t) dr(t-1)``,
    ``den = lam den + dr(t-1)^2``, ``c = clip(num / den, 0, 1)`` (0 while ``den = 0``);
    returns ``(r + d c dr(t), num, den)``.
    """
    dr, dr1 = r - r1, r1 - r2
    num = lam * num + dr * dr1
    den = lam * den + dr1 * dr1
    return r + d * smoothness(num, den) * dr, num, den


#: The ringing guard (D22): forgetting of its correlation sums, the thresholds on the lag-1
#: and lag-2 correlations of the causal error (in units of its energy) and the floor of the scale.
RING_FORGETTING, RING_LAG1, RING_LAG2, RING_MIN = 0.9, 0.1, 0.5, 0.1


def ring_update(e_c: np.ndarray, c0: np.ndarray, c1: np.ndarray, c2: np.ndarray, e1: np.ndarray,
                e2: np.ndarray, q: np.ndarray, factor: float, recovery: float) -> tuple:
    """The ringing guard (``docs/algorithm.md`` D22), per channel.

    ``c1 = f c1 + e_c e1``, ``c2 = f c2 + e_c e2``, ``c0 = f c0 + (e_c^2 + e1^2) / 2`` with
    ``f = RING_FORGETTING`` (``e1``, ``e2``: the causal errors of the two samples before); where
    ``c0 > 0``, ``c1 < -RING_LAG1 c0`` and ``c2 > RING_LAG2 c0`` (the error alternates from
    sample to sample) ``q = max(RING_MIN, factor q)``, else ``q += recovery (1 - q)``.

    Returns
    -------
    c0, c1, c2, e1, e2, q : ndarray, shape (n,)
    """
    f = RING_FORGETTING
    c1 = f * c1 + e_c * e1
    c2 = f * c2 + e_c * e2
    c0 = f * c0 + 0.5 * (e_c * e_c + e1 * e1)
    ring = (c0 > 0.0) & (c1 < -RING_LAG1 * c0) & (c2 > RING_LAG2 * c0)
    q = np.where(ring, np.maximum(RING_MIN, factor * q), q + recovery * (1.0 - q))
    return c0, c1, c2, e_c, e1, q


#: The adaptive rates (D23): the rise of a multiplier per sample while the gradient agrees with
#: its running mean, the factor on it when they disagree, and the forgetting of the mean.
BOOST_UP, BOOST_DOWN, BOOST_FORGETTING = 0.05, 0.8, 0.8


def boost_update(grad: np.ndarray, mean: np.ndarray, m: np.ndarray, m_max: float) -> tuple:
    """The adaptive rate of ``docs/algorithm.md`` D23 (a delta-bar-delta rule), per channel.

    ``grad`` and ``mean``, shape ``(k, n)``: the gradient of the adaptation this sample
    (``phi_j eps`` for the gains, ``k = 4``; the causal error for the integral, ``k = 1``)
    and its running mean.  Where ``grad . mean > 0`` (the adaptation keeps pushing the same
    way: it lags a moving target) ``m = min(m_max, m + BOOST_UP)``; where ``< 0`` (it
    oscillates) ``m = max(1, BOOST_DOWN m)``; then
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
    """The rate D23 applies: ``1 + c (m - 1)``, with ``c`` the :func:`smoothness` of the
    reference (steps, ``c = 0``: the rate stays 1)."""
    return 1.0 + c * (m - 1.0)
