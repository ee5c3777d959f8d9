"""A first-order plant behind a monotone saturating actuator (a Hammerstein model).

::

    y(t) = a y(t-1) + k tanh(u(t-1) / s)

with ``a = 0.6``, ``k = 1``, ``s = 2``: the local input gain ``k / s (1 - tanh^2)``
falls from 0.5 at ``u = 0`` to 0.035 at ``u = 5`` (the default output limit).  The
reachable outputs are ``|y| < k tanh(5 / s) / (1 - a) = 2.46``.

Source: the Hammerstein model (a static nonlinearity before linear dynamics),
E. Eskinat, S. H. Johnson, W. L. Luyben, "Use of Hammerstein models in
identification of nonlinear systems", *AIChE Journal* 37(2), 1991.
"""
from __future__ import annotations

import math

import numpy as np

from .base import Plant

__all__ = ["TanhActuatorPlant", "TanhActuatorParams"]


class TanhActuatorPlant(Plant, table="tanh_actuator"):
    """First-order SISO plant with a tanh actuator."""

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:
        return np.array([p.a * float(self._yh[0][0]) + p.k * math.tanh(float(u[0]) / p.s)])


TanhActuatorParams = TanhActuatorPlant.Params
