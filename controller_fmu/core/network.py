"""The three-layer back-propagation network that estimates the modelling error.

``L`` inputs, ``m`` sigmoid hidden units with thresholds, ``n`` output units with
thresholds (the paper's eqs. 29-38, with the index swap of eqs. 33-34 corrected).
The sigmoid is evaluated as ``(1 + tanh(x / 2)) / 2``, which is the same function
and cannot overflow for any finite argument.

Parameters are a tuple ``(W1, b1, W2, b2)``: ``W1`` shape ``(m, L)`` (``W_jp``),
``b1`` shape ``(m,)`` (``beta_j``), ``W2`` shape ``(n, m)`` (``W_kj``), ``b2`` shape
``(n,)`` (``beta_k``).

These are the network of the reference implementation (:mod:`.reference`, steps 3 and 4),
against which the fast step's half-weight network (:mod:`.halfnet`) is tested; both
controllers draw their initial weights with :func:`init_params` and clip the training
target to :func:`output_range`.

References
----------
.. [1] The paper, eqs. 26-38; ``docs/algorithm.md``, "The network".
.. [2] D. E. Rumelhart, G. E. Hinton, R. J. Williams, "Learning representations
   by back-propagating errors", *Nature* 323, 1986.
"""
from __future__ import annotations

import numpy as np

__all__ = ["sigmoid", "forward", "output_derivative", "backward", "train", "output_range", "init_params"]


def sigmoid(x: np.ndarray) -> np.ndarray:
    """``1 / (1 + exp(-x))``, written with ``tanh`` so that it never overflows."""
    return 0.5 + 0.5 * np.tanh(0.5 * x)


def _out(net: np.ndarray, kind: str, f_max: float) -> np.ndarray:
    if kind == "bipolar":
        # f = f_max (2 sigma(net) - 1) = f_max tanh(net / 2)
        return f_max * np.tanh(0.5 * net)
    if kind == "sigmoid":
        # f = f_max sigma(net)   -- the paper's eq. 32 (f_max = 1)
        return f_max * sigmoid(net)
    return net  # linear


def output_derivative(f: np.ndarray, kind: str, f_max: float) -> np.ndarray:
    """``df/dnet`` of the output unit, written in terms of its output ``f``."""
    if kind == "bipolar":
        # d/dnet f_max tanh(net/2) = (f_max^2 - f^2) / (2 f_max)
        return (f_max * f_max - f * f) / (2.0 * f_max)
    if kind == "sigmoid":
        # d/dnet f_max sigma = f (1 - f / f_max)   -- eq. 37's f (1 - f)
        return f * (1.0 - f / f_max)
    return np.ones_like(f)


def output_range(kind: str, f_max: float) -> tuple[float, float]:
    """Values the output unit can take (the training target is clipped to them)."""
    if kind == "sigmoid":
        return 0.0, f_max
    return -f_max, f_max


def forward(params: tuple, I: np.ndarray, kind: str = "bipolar",
            f_max: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Network output for the input vector ``I``.

    Parameters
    ----------
    params : tuple
        ``(W1, b1, W2, b2)``.
    I : ndarray, shape (L,)
        Input vector (eq. 26).
    kind : str
        Output unit: ``bipolar``, ``sigmoid`` or ``linear``.
    f_max : float
        Output scale.

    Returns
    -------
    O : ndarray, shape (m,)
        Hidden outputs.
    f : ndarray, shape (n,)
        Network output ``f0hat``.
    """
    W1, b1, W2, b2 = params
    # O_j = sigma(Net_j + beta_j), Net_j = sum_p W_jp I_p   -- eqs. 29-30
    O = sigmoid(W1 @ I + b1)
    # f = out(Net_k + beta_k), Net_k = sum_j W_kj O_j   -- eqs. 31-32
    f = _out(W2 @ O + b2, kind, f_max)
    return O, f


def backward(params: tuple, I: np.ndarray, O: np.ndarray, f: np.ndarray,
             target: np.ndarray, kind: str = "bipolar",
             f_max: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Back-propagated training errors for the loss ``0.5 |target - f|^2``.

    Returns
    -------
    delta_k : ndarray, shape (n,)
        Output-layer errors (eq. 37): ``(target - f) df/dnet``.
    delta_j : ndarray, shape (m,)
        Hidden-layer errors (eq. 38): ``O_j (1 - O_j) sum_k delta_k W_kj``.

    Notes
    -----
    ``-delta_k O_j`` and ``-delta_j I_p`` are the gradients of the loss with
    respect to ``W_kj`` and ``W_jp``; ``-delta`` those with respect to the
    thresholds.
    """
    W2 = params[2]
    # delta_k = f'(net_k) (f_kd - f_k)   -- eq. 37
    delta_k = output_derivative(f, kind, f_max) * (target - f)
    # delta_j = O_j (1 - O_j) sum_k delta_k W_kj   -- eq. 38
    delta_j = O * (1.0 - O) * (delta_k @ W2)
    return delta_k, delta_j


def train(params: tuple, I: np.ndarray, target: np.ndarray, eta: float, rho: float,
          passes: int = 1, kind: str = "bipolar", f_max: float = 1.0) -> tuple:
    """``passes`` back-propagation steps towards ``target`` on input ``I``.

    The target is first clipped into :func:`output_range` (a bounded unit cannot
    reach beyond it, and an unbounded error would drive the weights away).

    Returns
    -------
    tuple
        New parameters ``(W1, b1, W2, b2)``; the inputs are not changed.
    """
    lo, hi = output_range(kind, f_max)
    target = np.clip(target, lo, hi)
    W1, b1, W2, b2 = params
    for _ in range(passes):
        O, f = forward((W1, b1, W2, b2), I, kind, f_max)
        delta_k, delta_j = backward((W1, b1, W2, b2), I, O, f, target, kind, f_max)
        # W_kj += eta delta_k O_j ; beta_k += rho delta_k   -- eqs. 34, 36 (corrected)
        W2 = W2 + eta * np.outer(delta_k, O)
        b2 = b2 + rho * delta_k
        # W_jp += eta delta_j I_p ; beta_j += rho delta_j   -- eqs. 33, 35 (corrected)
        W1 = W1 + eta * np.outer(delta_j, I)
        b1 = b1 + rho * delta_j
    return W1, b1, W2, b2


def init_params(rng: np.random.Generator, L: int, m: int, n: int,
                scale: float) -> tuple:
    """Seeded initial weights, uniform in ``+-scale / sqrt(fan_in)``; thresholds 0."""
    W1 = rng.uniform(-scale, scale, size=(m, L)) / np.sqrt(max(L, 1))
    W2 = rng.uniform(-scale, scale, size=(n, m)) / np.sqrt(m)
    return W1, np.zeros(m), W2, np.zeros(n)
