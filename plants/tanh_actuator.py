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
from dataclasses import dataclass, field

import numpy as np

from .base import Plant

__all__ = ["TanhActuatorPlant", "TanhActuatorParams"]


@dataclass(frozen=True)
class TanhActuatorParams:
    """Pole, actuator gain and scale."""

    a: float = field(default=0.6, metadata={"description": "pole"})
    k: float = field(default=1.0, metadata={"description": "actuator gain"})
    s: float = field(default=2.0, metadata={"description": "actuator input scale", "low": 1e-9})


class TanhActuatorPlant(Plant):
    """First-order SISO plant with a tanh actuator."""

    n_u = 1
    n_y = 1
    discrete = True
    Params = TanhActuatorParams
    y_len = 2
    u_len = 1

    def _advance(self, u: np.ndarray, dt: float | None) -> np.ndarray:
        p = self.params
        return np.array([p.a * float(self._yh[0][0]) + p.k * math.tanh(float(u[0]) / p.s)])
