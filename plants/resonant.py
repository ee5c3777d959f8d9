"""A lightly damped second-order plant of relative degree one, with a zero.

::

    y(t) = a1 y(t-1) + a2 y(t-2) + b0 u(t-1) + b1 u(t-2)

with poles ``rho e^{+-j w}`` (``a1 = 2 rho cos w``, ``a2 = -rho^2``), ``rho = 0.9``,
``w = 0.3`` rad per sample, and ``b0 = 0.1``, ``b1 = 0.05`` (a zero at ``-b1 / b0 = -0.5``;
static gain ``(b0 + b1) / (1 - a1 - a2) = 1.66``).  The first-order model of the
controller (``docs/algorithm.md``, eq. 2) leaves out the second pole and the zero; on
this plant the default preset of version 1 locked into a limit cycle at the
output limits (issue 14).

Source: the standard sampled second-order system (K. J. Astrom, B. Wittenmark,
*Computer-Controlled Systems*, 3rd ed., 1997, section 2.3, the sampled
oscillator); the numbers are those of issue 14.
"""
from __future__ import annotations

import math

import numpy as np

from .base import Plant

__all__ = ["ResonantPlant", "ResonantParams"]


class ResonantPlant(Plant, table="resonant"):
    """Lightly damped second-order SISO plant with a zero."""

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:
        a1, a2 = 2.0 * p.rho * math.cos(p.w), -p.rho * p.rho
        ya, yb, ub = float(self._yh[0][0]), float(self._yh[1][0]), float(self._uh[0][0])
        return np.array([a1 * ya + a2 * yb + p.b0 * float(u[0]) + p.b1 * ub])


ResonantParams = ResonantPlant.Params
