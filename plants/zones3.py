"""Three heating zones of a furnace whose heaters warm their neighbours nearly as much as their own zone.

::

    y_i(t) = a_i y_i(t-1) + b_i1 u1(t-1) + b_i2 u2(t-1) + b_i3 u3(t-1),   i = 1, 2, 3

with ``a = (0.8, 0.8, 0.8)`` and ``B = 0.2 [[1, 0.85, 0.7], [0.85, 1, 0.85], [0.7, 0.85, 1]]``:
the static gain ``G = diag(1 / (1 - a)) B`` has singular values 2.53, 0.30 and 0.095,
condition number 26.6 (relative gains 3.6, 6.7, 3.6 on the diagonal).  Moving all
zones together is easy; moving one zone against its neighbours takes large, opposed
heater powers, and each channel's ``u`` is to the decoupling controller a large
modelling error in the same sample.

Source: ill-conditioned, strongly directional plants (S. Skogestad,
I. Postlethwaite, *Multivariable Feedback Control*, 2nd ed., 2005, sections 3.3
and 3.4, condition number and relative gain array); numbers for the zoo of issue 21.
"""
from __future__ import annotations

import numpy as np

from .base import Plant

__all__ = ["Zones3Plant", "Zones3Params"]


class Zones3Plant(Plant, table="zones3"):
    """Linear 3x3 plant with an ill-conditioned input matrix."""

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:
        y1, y2, y3 = self._yh[0].tolist()
        u1, u2, u3 = (float(v) for v in u)
        return np.array([p.a1 * y1 + p.b11 * u1 + p.b12 * u2 + p.b13 * u3,
                         p.a2 * y2 + p.b21 * u1 + p.b22 * u2 + p.b23 * u3,
                         p.a3 * y3 + p.b31 * u1 + p.b32 * u2 + p.b33 * u3])


Zones3Params = Zones3Plant.Params
