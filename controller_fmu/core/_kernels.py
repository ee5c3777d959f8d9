"""The per-channel kernels of :class:`~controller_fmu.core.controller.HyperstableController`.

One kernel per step of the algorithm, each named after the function of the reference
implementation (:mod:`.reference`) whose numbers it computes for one channel in Python
floats (a numpy call costs more than these dozen multiplications): :func:`rls_update`
(:func:`.reference.prediction_error`, :func:`.reference.rls_correct` and
:func:`.reference.bound_covariance`), :func:`project`, :func:`spr_gain`,
:func:`adapt_gains`, :func:`control_law` (with the output limits), :func:`limit_step`
(the anti-windup), :func:`guarded_gain` and :func:`backoff_update` (the limit-cycle
guard), :func:`predict_reference`, :func:`smoothness`, :func:`integral_update` (the
integral of D21), :func:`ring_update` (D22) and :func:`rate_update`,
:func:`integral_rate_update` (:func:`.reference.boost_update`, the adaptive rates of D23).
``tests/test_kernels.py`` checks each against its reference function.  The network
steps (training and prediction) are in :mod:`.halfnet`.  Equation numbers are the
paper's; see ``docs/algorithm.md``.
"""
from __future__ import annotations

import math
from typing import NamedTuple

# the constants of D22 and D23, declared once (in the reference)
from .reference.control import BOOST_DOWN, BOOST_FORGETTING, BOOST_UP, RING_FORGETTING, RING_LAG1, RING_LAG2, RING_MIN

__all__ = ["RLSSettings", "SPRSettings", "GainLaw", "GainChannel", "Backoff", "rls_update", "project",
           "spr_gain", "adapt_gains", "control_law", "limit_step", "guarded_gain", "backoff_update",
           "predict_reference", "integral_update", "RingGuard", "RING_FORGETTING", "RING_LAG1", "RING_LAG2",
           "RING_MIN", "ring_update", "smoothness", "rate_update", "integral_rate_update", "BOOST_UP", "BOOST_DOWN",
           "BOOST_FORGETTING"]


class RLSSettings(NamedTuple):
    """What the RLS kernel needs of the settings: forgetting ``lam``, trace cap, reset
    value and the pole ``c`` of ``Hs`` (0: no filter)."""

    lam: float
    p_max: float
    p0: float
    hs: float


def rls_update(x: tuple, y: float, f0: float, theta: tuple, P: tuple, rls: RLSSettings,
               nu_prev: float) -> tuple:
    """Step 1 for one channel: RLS with forgetting on ``y - f0hat = a x1 + b x2`` (eqs. 39-44).

    Parameters
    ----------
    x : tuple
        Regressor ``(y(t-1), u(t-d))``.
    y, f0 : float
        Measured ``y(t)`` and the network's prediction ``f0hat(t)`` made for it.
    theta : tuple
        ``(a_hat, b_hat)`` before the update.
    P : tuple
        ``(p11, p12, p22)``, the distinct entries of the symmetric covariance.
    rls : RLSSettings
    nu_prev : float
        The filtered prediction error of the previous sample (state of ``Hs``).

    Returns
    -------
    a, b : float
        Updated estimates (not yet projected: that is :func:`project`).
    P : tuple
        Updated, bounded covariance.
    nu : float
        The (filtered) prediction error used.
    """
    x1, x2 = x
    a, b = theta
    p11, p12, p22 = P
    # Px = P x;  k = Px / (lam + x'Px)   -- eq. 42 (its 1 + x'Px is a misprint)
    px1, px2 = p11 * x1 + p12 * x2, p12 * x1 + p22 * x2
    den = (px1 * x1 + px2 * x2) + rls.lam
    # nu = Hs[y - x'theta - f0hat]   -- eq. 44, Hs(z) = (1 - c) / (1 - c z^-1)
    nu = y - a * x1 - b * x2 - f0
    if rls.hs:
        nu = rls.hs * nu_prev + (1.0 - rls.hs) * nu
    g = nu / den
    # theta += k nu   -- eq. 41
    a += px1 * g
    b += px2 * g
    # P = (P - k x'P) / lam   -- eq. 43 with beta1 = lam, beta2 = 1
    lam = rls.lam
    p11 = (p11 - px1 * px1 / den) / lam
    p12 = (p12 - px2 * px1 / den) / lam
    p22 = (p22 - px2 * px2 / den) / lam
    # bounded covariance: trace cap; reset where rounding made P indefinite
    tr = p11 + p22
    if tr > rls.p_max:
        sc = rls.p_max / tr
        p11, p12, p22 = p11 * sc, p12 * sc, p22 * sc
    if not (p11 > 0.0 and p11 * p22 - p12 * p12 > 0.0):
        p11, p12, p22 = rls.p0, 0.0, rls.p0
    return a, b, (p11, p12, p22), nu


def project(a: float, b: float, a_max: float, b_lo: float, b_hi: float) -> tuple:
    """Step 2: ``|a_hat| <= a_max`` and ``b_hat`` in ``[b_lo, b_hi]`` (the box of
    ``b_min <= sign_b b_hat <= b_max``)."""
    return min(max(a, -a_max), a_max), min(max(b, b_lo), b_hi)


class SPRSettings(NamedTuple):
    """What the proportional-gain kernel needs: ``delta - 1``, the pole bound (None:
    none) and whether that bound can bind for ``a_hat >= 0`` (only when
    ``|delta - 1| > pole_max``: for ``a >= 0`` the pole is ``1 - delta``)."""

    delta1: float
    pole_max: float | None
    pole_always: bool

    @classmethod
    def of(cls, delta: float, pole_max: float) -> "SPRSettings":
        """The settings for ``delta`` and ``pole_max`` (``inf``: no pole bound)."""
        pole = pole_max if math.isfinite(pole_max) else None
        return cls(delta - 1.0, pole, pole is not None and abs(delta - 1.0) > pole)


def spr_gain(a: float, b: float, spr: SPRSettings, kp_lo: float, kp_hi: float) -> float:
    """Step 6: ``kp = (|a_hat| - 1 + delta) / b_hat`` (eq. 17), kept stabilising and bounded.

    ``kp_lo, kp_hi`` are the bounds of ``sign(b) kp`` turned into bounds of ``kp``.
    """
    kp = (abs(a) + spr.delta1) / b
    pole = spr.pole_max
    if pole is not None and (a < 0.0 or spr.pole_always):
        # |a - b kp| <= pole_max  <=>  kp between (a - pole_max) / b and (a + pole_max) / b
        lo, hi = (a - pole) / b, (a + pole) / b
        kp = min(max(kp, lo), hi) if lo <= hi else min(max(kp, hi), lo)
    return min(max(kp, kp_lo), kp_hi)


class GainLaw(NamedTuple):
    """The settings of the adaptive law shared by every channel (``k_scale``: None
    for no bound)."""

    leakage: float
    dead_zone: float
    normalize: bool
    k_scale: float | None


class GainChannel(NamedTuple):
    """One channel's part of the adaptive law: ``l = sign(b)``, the rates
    ``lam1..lam4`` and, per gain, every bound at once (``k_max``, the ``k3`` range, the
    sign projection of ``k1`` and ``k4``)."""

    sign: float
    lam: tuple
    lo: tuple
    hi: tuple


def adapt_gains(k: tuple, q: tuple, e: float, b: float, law: GainLaw, ch: GainChannel, rate: float = 1.0) -> tuple:
    """Step 7 for one channel: ``k_j += l lam_j phi_j e`` (eqs. 18-22) with the safeguards.

    Parameters
    ----------
    k : tuple
        ``(k1, k2, k3, k4)`` before the step.
    q : tuple
        The regressor of the step (``phi(t-d)`` for the causal law, ``phi(t)`` for
        the paper's).
    e : float
        The error paired with it.
    b : float
        ``b_hat``, for ``k_scale``.
    law : GainLaw
    ch : GainChannel
    rate : float
        D23's factor on the step (after the dead zone and the normalisation).

    Returns
    -------
    leaked : tuple
        The gains after leakage only (what anti-windup falls back to).
    new : tuple
        The gains after the whole step.
    """
    k1, k2, k3, k4 = k
    if law.leakage:
        s = 1.0 - law.leakage
        k1, k2, k3, k4 = s * k1, s * k2, s * k3, s * k4
    q1, q2, q3, q4 = q
    gain = ch.sign * e if abs(e) > law.dead_zone else 0.0
    if law.normalize:
        # m^2 = 1 + phi'phi   -- the normalised law (Ioannou & Sun, section 4.3)
        gain /= 1.0 + (q1 * q1 + q2 * q2 + q3 * q3 + q4 * q4)
    gain *= rate
    lam, lo, hi = ch.lam, ch.lo, ch.hi
    n1 = min(max(k1 + lam[0] * q1 * gain, lo[0]), hi[0])
    n2 = min(max(k2 + lam[1] * q2 * gain, lo[1]), hi[1])
    n3 = min(max(k3 + lam[2] * q3 * gain, lo[2]), hi[2])
    n4 = min(max(k4 + lam[3] * q4 * gain, lo[3]), hi[3])
    ks = law.k_scale
    if ks is not None and (abs(n1 * b) > ks or abs(n4 * b) > ks):
        # |k1|, |k4| <= k_scale / |b_hat|, around their ideal values 1/b and -1/b
        bound = ks / abs(b)
        n1, n4 = min(max(n1, -bound), bound), min(max(n4, -bound), bound)
    return (k1, k2, k3, k4), (n1, n2, n3, n4)


def control_law(kp: float, e: float, k: tuple, p: tuple, u_lo: float, u_hi: float, z: float = 0.0) -> tuple:
    """Step 8: ``u = kp e + k1 r + k2 r(t-1) + k3 du(t-1) + k4 f0hat (+ z)`` (eqs. 8-10), limited.

    ``z`` is the integral of D21, added only when it is nonzero (so that with the
    integral off, or still at 0, ``u`` is the paper's sum to the bit).

    Returns
    -------
    u : float
        The unlimited control.
    uc : float
        ``u`` limited to ``[u_lo, u_hi]``.
    """
    u = kp * e + (k[0] * p[0] + k[1] * p[1] + k[2] * p[2] + k[3] * p[3])
    if z != 0.0:
        u += z
    return u, min(max(u, u_lo), u_hi)


def limit_step(kp: float, e: float, k: tuple, new: tuple, p: tuple, u_lo: float, u_hi: float,
               partial: bool, z: float = 0.0) -> tuple:
    """Step 8 with anti-windup (D13, D18) for one channel.

    ``z`` (the integral of D21) is part of every ``u`` computed here, a fixed term
    like ``kp e``.

    ``new`` are the gains after the adaptive step, ``k`` those before it (after the
    leakage).  If ``u`` with ``new`` lies within the limits it is applied.  If not,
    the step is undone (D13, conditional integration), unless ``partial`` and ``u``
    with ``k`` lies within the limits: then the fraction
    ``s = (u_lim - u_k) / (u_new - u_k)`` of the step is kept (D18), which takes
    ``u`` exactly to the limit it crossed.

    Returns
    -------
    gains : tuple
        The gains kept.
    u, uc : float
        The unlimited and the limited control with them.
    sat : int
        ``+1`` (``-1``) if ``u`` with ``new`` lay above (below) the limits, else 0:
        the input of :func:`backoff_update`.
    """
    u, uc = control_law(kp, e, new, p, u_lo, u_hi, z)
    if uc == u:
        return new, u, uc, 0
    sat = 1 if u > uc else -1
    u0, uc0 = control_law(kp, e, k, p, u_lo, u_hi, z)
    if partial and u0 == uc0:
        # keep the part of the step that takes u to the limit
        s = (uc - u0) / (u - u0)
        k = (k[0] + s * (new[0] - k[0]), k[1] + s * (new[1] - k[1]),
             k[2] + s * (new[2] - k[2]), k[3] + s * (new[3] - k[3]))
        u0, uc0 = control_law(kp, e, k, p, u_lo, u_hi, z)
    return k, u0, uc0, sat


class Backoff(NamedTuple):
    """Settings of the limit-cycle guard (D17): the factor applied to the gain scale at
    each reversal, the window (samples) in which a saturation on the other side
    counts as one, the recovery rate per sample, and D24's ``reversal_excuse``."""

    factor: float
    window: float
    recovery: float
    excuse: float


def guarded_gain(kp: float, a: float, b: float, g: float, kp_lo: float, kp_hi: float) -> float:
    """Step 6's gain under the guard (D17): ``kp_s + g (kp - kp_s)``, bounded.

    ``kp_s = sign(a_hat) max(0, |a_hat| - 1) / b_hat`` is the gain of least magnitude
    that keeps the model's closed-loop pole ``a_hat - b_hat kp`` within the unit circle
    (0 for a stable model), so backing off never leaves the model unstable.
    """
    ks = 0.0
    if a > 1.0:
        ks = (a - 1.0) / b
    elif a < -1.0:
        ks = (a + 1.0) / b
    return min(max(ks + g * (kp - ks), kp_lo), kp_hi)


def backoff_update(g: float, side: float, left: float, sat: int, bo: Backoff, r: float, e: float,
                   r_sat: float) -> tuple:
    """The limit-cycle guard (D17, with D24) for one channel, at the end of step 8.

    ``g`` scales ``kp`` (step 6, :func:`guarded_gain`); ``side`` is the side of the last
    saturation (+1, -1, or 0 when none within the window), ``left`` the samples left
    of the window, ``r_sat`` the set-point at the last saturation.  A saturation on the
    side opposite to the last one (a reversal: the signature of a limit cycle at the
    output limits) multiplies ``g`` by ``factor``, unless the set-point ``r`` moved
    towards the new side by more than ``excuse |e|`` since (D24: the reference
    asked for both limits, as a fast sine does of a slow plant); each sample without
    saturation moves ``g`` towards 1 by ``recovery (1 - g)`` and shortens the window.

    Returns
    -------
    g, side, left, r_sat : float
    """
    if sat:
        if sat == -side and not sat * (r - r_sat) > bo.excuse * abs(e):      # inf * 0 = nan: counted
            g *= bo.factor
        return g, float(sat), bo.window, r
    g += bo.recovery * (1.0 - g)
    if left > 0.0:
        left -= 1.0
        if left <= 0.0:
            side = 0.0
    return g, side, left, r_sat


def smoothness(num: float, den: float) -> float:
    """D19's factor ``c = num / den`` clipped to ``[0, 1]`` (0 while ``den = 0``): near 1 on a
    smooth reference, 0 on steps."""
    return min(max(num / den, 0.0), 1.0) if den > 0.0 else 0.0


def predict_reference(r: float, r1: float, r2: float, num: float, den: float, lam: float, d: int) -> tuple:
    """Step 5's reference prediction (D19) for one channel.

    The reference's increments ``dr(t) = r(t) - r(t-1)`` are fitted by
    ``dr(t) = c dr(t-1)`` with exponential forgetting ``lam`` (a scalar recursive least
    squares: ``num = lam num + dr(t) dr(t-1)``, ``den = lam den + dr(t-1)^2``,
    ``c = num / den`` clipped to ``[0, 1]``; ``c = 0`` while ``den = 0``), and the set-point
    the control aims at is ``r_hat = r(t) + d c dr(t)``.  Steps give ``c = 0``
    (``dr(t) dr(t-1) = 0``: no change to a step response); a smooth reference
    (sine, ramp) gives ``c`` near 1, a linear extrapolation over the ``d`` samples
    before ``u(t)`` shows in ``y``.

    Returns
    -------
    r_hat, num, den : float
    """
    dr, dr1 = r - r1, r1 - r2
    num = lam * num + dr * dr1
    den = lam * den + dr1 * dr1
    return r + d * smoothness(num, den) * dr, num, den


def integral_update(z: float, ec: float, b: float, g: float, sat: float, gain: float, keep: float,
                    u_lo: float, u_hi: float, aw: bool) -> float:
    """The leaky integral of the causal error (D21) for one channel, before step 8's law.

    ``dz = gain g ec / b_hat`` with ``ec = r_aim(t-d) - y(t)`` (0 under perfect dead-beat
    tracking, so step responses are left alone) and ``g`` the guard's scale (D17: on a
    plant where the guard backs ``kp`` off, the integral backs off with it).  With
    anti-windup (``aw``) ``dz = 0`` if the last sample saturated (``sat``, +1 above,
    -1 below, 0 not: the ``sat`` of :func:`limit_step`) on the side ``dz`` pushes to,
    ``sat dz > 0``.  ``keep = 1 - integral_leak``.

    Returns
    -------
    z : float
        ``min(max(keep z + dz, u_lo), u_hi)``.
    """
    dz = gain * g * ec / b
    if aw and sat * dz > 0.0:
        dz = 0.0
    return min(max(keep * z + dz, u_lo), u_hi)


class RingGuard(NamedTuple):
    """Settings of the ringing guard (D22): the factor on the scale ``q`` per ringing sample
    and its recovery rate per other sample."""

    factor: float
    recovery: float


def ring_update(ec: float, c0: float, c1: float, c2: float, e1: float, e2: float, q: float,
                rg: RingGuard) -> tuple:
    """The ringing guard (D22) for one channel, at the start of step 6 (``t > 0``, adapting).

    With ``f = RING_FORGETTING``: ``c1 = f c1 + ec e1``, ``c2 = f c2 + ec e2``,
    ``c0 = f c0 + (ec^2 + e1^2) / 2`` (``e1``, ``e2`` the causal errors of the two
    samples before); the error rings (alternates from sample to sample: the signature of a
    closed-loop pole near -1, a proportional gain too high for the plant) where
    ``c0 > 0``, ``c1 < -RING_LAG1 c0`` and ``c2 > RING_LAG2 c0``: then
    ``q = max(RING_MIN, factor q)``, else ``q += recovery (1 - q)``.  The lag-2 test tells
    ringing from measurement noise, whose causal error has a negative lag-1 but no lag-2
    correlation.

    Returns
    -------
    c0, c1, c2, e1, e2, q : float
        ``e1, e2`` shifted: ``(ec, e1)``.
    """
    f = RING_FORGETTING
    c1 = f * c1 + ec * e1
    c2 = f * c2 + ec * e2
    c0 = f * c0 + 0.5 * (ec * ec + e1 * e1)
    if c0 > 0.0 and c1 < -RING_LAG1 * c0 and c2 > RING_LAG2 * c0:
        q = max(RING_MIN, rg.factor * q)
    else:
        q += rg.recovery * (1.0 - q)
    return c0, c1, c2, ec, e1, q


def _boost(agree: float, m: float, m_max: float) -> float:
    """D23's multiplier after one sample: up by ``BOOST_UP`` while the gradient agrees with its
    mean, times ``BOOST_DOWN`` (not below 1) when it disagrees."""
    if agree > 0.0:
        return min(m_max, m + BOOST_UP)
    if agree < 0.0:
        return max(1.0, BOOST_DOWN * m)
    return m


def rate_update(q: tuple, e: float, mean: tuple, m: float, m_max: float) -> tuple:
    """D23 for the adaptive gains of one channel (step 7, while adapting): the gradient
    ``phi_j(t-d) eps`` against its running ``mean`` (:func:`.reference.boost_update`).

    Returns
    -------
    mean : tuple of 4 floats
    m : float
    """
    g1, g2, g3, g4 = q[0] * e, q[1] * e, q[2] * e, q[3] * e
    m1, m2, m3, m4 = mean
    m = _boost(g1 * m1 + g2 * m2 + g3 * m3 + g4 * m4, m, m_max)
    f, h = BOOST_FORGETTING, 1.0 - BOOST_FORGETTING
    return (f * m1 + h * g1, f * m2 + h * g2, f * m3 + h * g3, f * m4 + h * g4), m


def integral_rate_update(ec: float, mean: float, m: float, m_max: float) -> tuple:
    """D23 for the integral of one channel (step 7b): the causal error against its running mean.

    Returns
    -------
    mean, m : float
    """
    m = _boost(ec * mean, m, m_max)
    return BOOST_FORGETTING * mean + (1.0 - BOOST_FORGETTING) * ec, m
