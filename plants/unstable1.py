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
from dataclasses import dataclass, field

import numpy as np

from .base import Plant

__all__ = ["Unstable1Plant", "Unstable1Params"]


@dataclass(frozen=True)
class Unstable1Params:
    """Pole, amplitude of the drift and input gain."""

    a: float = field(default=1.15, metadata={"description": "linear pole"})
    c: float = field(default=0.1, metadata={"description": "amplitude of sin(y(t-1))"})
    b: float = field(default=0.5, metadata={"description": "input gain"})


class Unstable1Plant(Plant):
    """Open-loop unstable first-order SISO plant."""

    n_u = 1
    n_y = 1
    discrete = True
    Params = Unstable1Params
    y_len = 2
    u_len = 1

    def _advance(self, u: np.ndarray, dt: float | None) -> np.ndarray:
        p = self.params
        ya = float(self._yh[0][0])
        return np.array([p.a * ya + p.c * math.sin(ya) + p.b * float(u[0])])
