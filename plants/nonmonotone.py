"""A first-order plant behind a non-monotone actuator nonlinearity.

::

    y(t) = a y(t-1) + c1 u(t-1) + c2 sin(u(t-1))

with ``a = 0.5``, ``c1 = 0.5``, ``c2 = 0.6``: the actuator characteristic
``g(u) = c1 u + c2 sin u`` has slope ``c1 + c2 cos u``, positive near zero (1.1) but
negative for ``|u|`` in ``(2.56, 3.73)``, so the sign of the local input gain
reverses there; ``g`` rises again beyond.  Outputs up to ``g(2.56) / (1 - a) = 3.2``
in magnitude are reached on the rising branch through zero, up to
``g(5) / (1 - a) = 3.85`` only beyond the dip.

Source: constructed for the zoo of issue 14 (a non-invertible static input
nonlinearity, cf. Narendra & Parthasarathy 1990, example 3's ``u^3``-type
actuator terms).
"""
from __future__ import annotations

import math

import numpy as np

from .base import Plant

__all__ = ["NonMonotonePlant", "NonMonotoneParams"]


class NonMonotonePlant(Plant, table="nonmonotone"):
    """First-order SISO plant with a non-monotone actuator."""

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:
        v = float(u[0])
        return np.array([p.a * float(self._yh[0][0]) + p.c1 * v + p.c2 * math.sin(v)])


NonMonotoneParams = NonMonotonePlant.Params
