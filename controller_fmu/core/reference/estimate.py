"""The estimation half of a sample (``docs/algorithm.md`` D19 and steps 1-4): the reference
prediction, the least-squares estimates of ``a``, ``b`` and the network's modelling error.

Arrays hold every channel at once: shape ``(n,)``, ``theta`` ``(n, 2)`` (``[a_hat, b_hat]``),
``P`` ``(n, 2, 2)``; the network itself (eqs. 29-38) is :mod:`controller_fmu.core.network`.
"""
from __future__ import annotations

import numpy as np

from ..network import forward

__all__ = ["smoothness", "predict_reference", "prediction_error", "rls_correct", "bound_covariance", "project",
           "training_target", "network_input", "predict_modelling_error"]


# ----------------------------------------------------------- D19, before step 1
def smoothness(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """D19's factor ``c = clip(num / den, 0, 1)`` (0 while ``den = 0``): near 1 for a smooth
    reference (ramp, sine), 0 for steps."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0.0, np.clip(num / den, 0.0, 1.0), 0.0)


def predict_reference(r: np.ndarray, r1: np.ndarray, r2: np.ndarray, num: np.ndarray, den: np.ndarray,
                      lam: float, d: int) -> tuple:
    """D19, the reference prediction: ``dr(t) = c dr(t-1)`` fitted with forgetting ``lam``,
    ``num = lam num + dr(t) dr(t-1)``, ``den = lam den + dr(t-1)^2``, ``c`` their
    :func:`smoothness`.

    Returns
    -------
    r_hat, num, den : ndarray
        The set-point the control aims at, ``r + d c dr(t)``, and the new sums.
    """
    dr, dr1 = r - r1, r1 - r2
    num = lam * num + dr * dr1
    den = lam * den + dr1 * dr1
    return r + d * smoothness(num, den) * dr, num, den


# ------------------------------------------------------------- step 1 (eqs. 39-44)
def prediction_error(y: np.ndarray, x: np.ndarray, theta: np.ndarray, f0: np.ndarray, nu_prev: np.ndarray,
                     hs_pole: float) -> np.ndarray:
    """Eq. 44: ``nu = Hs[y - x' theta - f0hat(t)]``, with D15's filter
    ``Hs(z) = (1 - c) / (1 - c z^-1)`` (``c = hs_pole``; 0: ``Hs = 1``); ``nu_prev`` its state."""
    nu = y - (x * theta).sum(1) - f0
    if hs_pole:
        nu = hs_pole * nu_prev + (1.0 - hs_pole) * nu
    return nu


def rls_correct(theta: np.ndarray, P: np.ndarray, x: np.ndarray, nu: np.ndarray,
                lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Eqs. 41-43: one RLS correction of ``theta`` (shape ``(..., 2)``: ``[a_hat, b_hat]``) and
    the symmetric ``P`` (``(..., 2, 2)``) on the regressor ``x = [y(t-1), u(t-d)]`` and the
    prediction error ``nu``, with forgetting ``0 < lam <= 1``.

    Eq. 42's ``1 + x'Px`` is a misprint for ``lam + x'Px``.  Returns new arrays.
    """
    # Px = P x  (P is symmetric, so x'P = (P x)')
    Px = (P @ x[..., None])[..., 0]
    # k = P x / (lam + x' P x)   -- the gain vector (eq. 42, corrected)
    k = Px / (lam + (x * Px).sum(-1))[..., None]
    # theta += k nu   -- move the estimates along the gain by the prediction error (eq. 41)
    theta = theta + k * nu[..., None]
    # P = (P - k x' P) / lam   -- eq. 43 with beta1 = lam, beta2 = 1
    P = (P - k[..., :, None] * Px[..., None, :]) / lam
    # keep P exactly symmetric against rounding
    P = 0.5 * (P + np.swapaxes(P, -1, -2))
    return theta, P


def bound_covariance(P: np.ndarray, p_max: float, p0: float) -> np.ndarray:
    """D7: ``trace(P)`` capped at ``p_max`` by scaling (forgetting with poor excitation lets
    ``P`` grow without bound), and a ``P`` that rounding made indefinite (``P11 <= 0`` or
    ``det P <= 0``) or non-finite reset to ``p0 I``."""
    p11 = P[..., 0, 0]
    p22 = P[..., 1, 1]
    tr = p11 + p22
    det = p11 * p22 - P[..., 0, 1] * P[..., 1, 0]
    # scale = min(1, p_max / trace)
    scale = np.minimum(1.0, p_max / np.where(tr > 0, tr, 1.0))
    P = P * scale[..., None, None]
    bad = ~((p11 > 0) & (det > 0) & np.isfinite(tr))
    if bad.any():
        P = np.where(bad[..., None, None], p0 * np.eye(2), P)
    return P


# ------------------------------------------------------------------------- step 2
def project(theta: np.ndarray, a_max: float, b_min: float, b_max: float, sign_b: np.ndarray) -> np.ndarray:
    """Step 2 (the paper's "dead zone" on ``b``): ``a_hat`` into ``[-a_max, a_max]``, ``b_hat``
    into ``b_min <= sign_b b_hat <= b_max``, on the side of the known control direction."""
    a = np.clip(theta[..., 0], -a_max, a_max)
    b = sign_b * np.clip(sign_b * theta[..., 1], b_min, b_max)
    return np.stack([a, b], axis=-1)


# ------------------------------------------------------------ steps 3, 4 (eqs. 26-45)
def training_target(y: np.ndarray, theta: np.ndarray, y1: np.ndarray, ud: np.ndarray) -> np.ndarray:
    """Eqs. 28, 45: the network's target ``fd(t) = y(t) - a_hat y(t-1) - b_hat u(t-d)``, with the
    estimates just updated (:func:`controller_fmu.core.network.train` clips it to the output unit's range, D14)."""
    return y - theta[:, 0] * y1 - theta[:, 1] * ud


def network_input(y: np.ndarray, y_hist: np.ndarray, u_hist: np.ndarray, y_lags: int, u_lags: int) -> np.ndarray:
    """Eq. 26: ``I(t) = [y(t) .. y(t-y_lags+1), u(t-1) .. u(t-u_lags)]`` of every channel
    (``y_hist[j] = y(t-1-j)``, ``u_hist[j] = u(t-1-j)``)."""
    return np.concatenate([y, y_hist[:y_lags - 1].ravel(), u_hist[:u_lags].ravel()])


def predict_modelling_error(W: tuple, I: np.ndarray, kind: str, f_max: float) -> np.ndarray:
    """Step 4 (eq. 26): ``f0hat(t+d)``, the network's output on ``I(t)``, within
    ``[-f_max, f_max]`` (D14: the linear unit is clipped there)."""
    return np.clip(forward(W, I, kind, f_max)[1], -f_max, f_max)


