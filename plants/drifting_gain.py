"""A first-order plant whose pole and input gain vary continuously in time.

::

    y(t) = a(t) y(t-1) + b(t) u(t-1)
    a(t) = a0 + a1 sin(2 pi t / T)
    b(t) = b0 + b1 cos(2 pi t / T)

with ``a0 = 0.6``, ``a1 = 0.25``, ``b0 = 0.6``, ``b1 = 0.4``, ``T = 1000`` samples: the
input gain sweeps between 0.2 and 1.0 and the pole between 0.35 and 0.85, slowly
enough to track, fast enough that a forgetting-free estimate would lag.

Source: the slowly time-varying plant of adaptive control (P. A. Ioannou,
J. Sun, *Robust Adaptive Control*, 1996, section 9.6); numbers for the zoo of
issue 14.
"""
from __future__ import annotations

import math

import numpy as np

from .base import Plant

__all__ = ["DriftingGainPlant", "DriftingGainParams"]


class DriftingGainPlant(Plant, table="drifting_gain"):
    """First-order SISO plant with a time-varying pole and gain."""

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:
        w = 2.0 * math.pi * self.k / p.T          # t - 1 = k: the coefficients of this sample
        a, b = p.a0 + p.a1 * math.sin(w), p.b0 + p.b1 * math.cos(w)
        return np.array([a * float(self._yh[0][0]) + b * float(u[0])])


DriftingGainParams = DriftingGainPlant.Params
