"""An open-loop unstable first-order plant with a nonlinear drift.

::

    y(t) = a y(t-1) + c sin(y(t-1)) + b u(t-1)

with ``a = 1.15``, ``c = 0.1``, ``b = 0.5``: the pole ``1.15 + 0.1 cos y`` is unstable
everywhere; the sine is a bounded modelling error for the network.

Source: constructed for the zoo of issue 14 (an unstable plant with a
bounded nonlinearity, cf. P. A. Ioannou, J. Sun, *Robust Adaptive Control*,
1996, example 6.3.1).
"""
from __future__ import annotations

import math

import numpy as np

from .base import Plant

__all__ = ["Unstable1Plant", "Unstable1Params"]


class Unstable1Plant(Plant, table="unstable1"):
    """Open-loop unstable first-order SISO plant."""

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:
        ya = float(self._yh[0][0])
        return np.array([p.a * ya + p.c * math.sin(ya) + p.b * float(u[0])])


Unstable1Params = Unstable1Plant.Params
