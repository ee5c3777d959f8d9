"""A first-order plant with a zero (numerator of degree one), relative degree one.

::

    y(t) = a y(t-1) + b0 u(t-1) + b1 u(t-2)

with ``a = 0.8``, ``b0 = 0.6``, ``b1 = -0.4``: a minimum-phase zero at ``0.667`` near
the pole, so the response to a step of ``u`` jumps to ``b0`` and then creeps to the
static gain ``(b0 + b1) / (1 - a) = 1``.  The term ``b1 u(t-2)`` is modelling error
for the controller's first-order model.

Source: constructed for the zoo of issue 14 (a lead-lag network, K. Ogata,
*Discrete-Time Control Systems*, 2nd ed., 1995, section 4.5).
"""
from __future__ import annotations

import numpy as np

from .base import Plant

__all__ = ["LeadZeroPlant", "LeadZeroParams"]


class LeadZeroPlant(Plant, table="lead_zero"):
    """First-order SISO plant with a zero."""

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:
        ya, ub = float(self._yh[0][0]), float(self._uh[0][0])
        return np.array([p.a * ya + p.b0 * float(u[0]) + p.b1 * ub])


LeadZeroParams = LeadZeroPlant.Params
