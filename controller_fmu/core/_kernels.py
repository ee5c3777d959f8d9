"""The per-channel kernels of :class:`~controller_fmu.core.controller.HyperstableController`.

One kernel per step of the algorithm, each named after the pure function whose
numbers it computes for one channel in Python floats (a numpy call costs more than
these dozen multiplications): :func:`rls_update` (:func:`.rls.rls_correct` and
:func:`.rls.bound_covariance`), :func:`project` (:func:`.rls.project`),
:func:`spr_gain` (:func:`.gains.spr_gain`), :func:`adapt_gains`
(:func:`.gains.adapt_gains`) and :func:`control_law` (:func:`.gains.control_law`
with the output limits and anti-windup).  ``tests/test_kernels.py`` checks each
against its pure function.  The network steps (training and prediction) are in
:mod:`.halfnet`.  Equation numbers are the paper's; see ``docs/algorithm.md``.
"""
from __future__ import annotations

from typing import NamedTuple

__all__ = ["RLSSettings", "SPRSettings", "GainLaw", "GainChannel", "rls_update", "project", "spr_gain",
           "adapt_gains", "control_law"]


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


def adapt_gains(k: tuple, q: tuple, e: float, b: float, law: GainLaw, ch: GainChannel) -> tuple:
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


def control_law(kp: float, e: float, k: tuple, p: tuple, u_lo: float, u_hi: float) -> tuple:
    """Step 8: ``u = kp e + k1 r + k2 r(t-1) + k3 du(t-1) + k4 f0hat`` (eqs. 8-10), limited.

    Returns
    -------
    u : float
        The unlimited control.
    uc : float
        ``u`` limited to ``[u_lo, u_hi]``.
    """
    u = kp * e + (k[0] * p[0] + k[1] * p[1] + k[2] * p[2] + k[3] * p[3])
    return u, min(max(u, u_lo), u_hi)
