"""Recursive least squares with forgetting, one 2-parameter model per channel.

Every function works on a batch of channels: ``theta`` has shape ``(n, 2)``
(``[a_hat, b_hat]`` per channel), ``P`` shape ``(n, 2, 2)``, ``x`` shape ``(n, 2)``.
A single channel (shapes ``(2,)``, ``(2, 2)``, ``(2,)``) works as well.

References
----------
.. [1] The paper, eqs. 39-44; ``docs/algorithm.md`` step 1 (eq. 42's ``1 + x'Px`` is a
   misprint for ``lam + x'Px``).
.. [2] L. Ljung, T. Soderstrom, *Theory and Practice of Recursive
   Identification*, MIT Press, 1983, ch. 2.
"""
from __future__ import annotations

import numpy as np

__all__ = ["rls_update", "rls_correct", "bound_covariance", "project", "RLSEstimator"]


def rls_correct(theta: np.ndarray, P: np.ndarray, x: np.ndarray, nu: np.ndarray,
                lam: float) -> tuple[np.ndarray, np.ndarray]:
    """One RLS correction with a given (possibly filtered) prediction error.

    Parameters
    ----------
    theta : ndarray, shape (..., 2)
        Current estimates.
    P : ndarray, shape (..., 2, 2)
        Current covariance (symmetric).
    x : ndarray, shape (..., 2)
        Regressor ``[y(t-1), u(t-1)]``.
    nu : ndarray, shape (...)
        Prediction error ``nu = Hs[y - x' theta - f0hat]`` (eq. 44).
    lam : float
        Forgetting factor, ``0 < lam <= 1``.

    Returns
    -------
    theta, P : ndarray
        Updated estimates and covariance (new arrays; the inputs are not changed).
    """
    # Px = P x  (P is symmetric, so x'P = (P x)')
    Px = (P @ x[..., None])[..., 0]
    # k = P x / (lam + x' P x)   -- the gain vector (eq. 42, corrected)
    k = Px / (lam + (x * Px).sum(-1))[..., None]
    # theta += k nu   -- move the estimates along the gain by the prediction error
    theta = theta + k * nu[..., None]
    # P = (P - k x' P) / lam   -- eq. 43 with beta1 = lam, beta2 = 1
    P = (P - k[..., :, None] * Px[..., None, :]) / lam
    # keep P exactly symmetric against rounding
    P = 0.5 * (P + np.swapaxes(P, -1, -2))
    return theta, P


def rls_update(theta: np.ndarray, P: np.ndarray, x: np.ndarray, y: np.ndarray,
               lam: float) -> tuple[np.ndarray, np.ndarray]:
    """One RLS step on the model ``y = x' theta`` (unfiltered error).

    Parameters
    ----------
    theta, P, x, lam
        As in :func:`rls_correct`.
    y : ndarray, shape (...)
        Target; for the controller ``y(t) - f0hat(t)``.

    Returns
    -------
    theta, P : ndarray
        Updated estimates and covariance.
    """
    # nu = y - x' theta   -- a-priori prediction error
    nu = y - (x * theta).sum(-1)
    return rls_correct(theta, P, x, nu, lam)


def bound_covariance(P: np.ndarray, p_max: float, p0: float) -> np.ndarray:
    """Keep ``P`` positive definite and bounded.

    ``trace(P)`` is capped at ``p_max`` by scaling (so that forgetting with poor
    excitation cannot blow ``P`` up), and a ``P`` that rounding has made
    indefinite (``P11 <= 0`` or ``det P <= 0``) or non-finite is reset to ``p0 I``.

    Parameters
    ----------
    P : ndarray, shape (..., 2, 2)
    p_max : float
        Trace cap.
    p0 : float
        Reset value of the diagonal.

    Returns
    -------
    ndarray
        The bounded covariance (a new array).
    """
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


def project(theta: np.ndarray, a_max: float, b_min: float, b_max: float,
            sign_b: np.ndarray) -> np.ndarray:
    """Project the estimates into the admissible set (``docs/algorithm.md`` step 2).

    ``a_hat`` into ``[-a_max, a_max]``; ``b_hat`` into ``[b_min, b_max]`` on the side
    of the known control direction: ``b_min <= sign_b * b_hat <= b_max``.  This
    keeps ``b_hat`` away from zero (the paper's "dead zone").

    Parameters
    ----------
    theta : ndarray, shape (n, 2)
    a_max, b_min, b_max : float
    sign_b : ndarray, shape (n,)
        +1 or -1 per channel.

    Returns
    -------
    ndarray
        Projected estimates (a new array).
    """
    a = np.clip(theta[..., 0], -a_max, a_max)
    b = sign_b * np.clip(sign_b * theta[..., 1], b_min, b_max)
    return np.stack([a, b], axis=-1)


class RLSEstimator:
    """Stateful per-channel RLS estimator of ``[a, b]`` with projection.

    Parameters
    ----------
    theta0 : array_like, shape (n, 2)
        Initial estimates.
    p0 : float
        Initial covariance ``p0 I``.
    lam : float
        Forgetting factor.
    p_max : float
        Trace cap of ``P``.
    bounds : tuple
        ``(a_max, b_min, b_max, sign_b)`` for :func:`project`.
    """

    def __init__(self, theta0, p0: float, lam: float, p_max: float, bounds: tuple):
        self.theta0 = np.array(theta0, dtype=float)
        self.p0 = float(p0)
        self.lam = float(lam)
        self.p_max = float(p_max)
        self.a_max, self.b_min, self.b_max, sign_b = bounds
        self.sign_b = np.asarray(sign_b, dtype=float)
        self.reset()

    def reset(self) -> None:
        """Back to the initial estimates and covariance."""
        self.theta = self.theta0.copy()
        self.P = np.broadcast_to(self.p0 * np.eye(2), self.theta.shape[:-1] + (2, 2)).copy()

    def step(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Update on one sample and return the projected estimates."""
        theta, P = rls_update(self.theta, self.P, np.asarray(x, float), np.asarray(y, float), self.lam)
        self.P = bound_covariance(P, self.p_max, self.p0)
        self.theta = project(theta, self.a_max, self.b_min, self.b_max, self.sign_b)
        return self.theta
