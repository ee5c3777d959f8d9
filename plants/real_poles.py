"""A second-order plant with two real poles and a zero (an overdamped lag).

::

    y(t) = (p1 + p2) y(t-1) - p1 p2 y(t-2) + b0 u(t-1) + b1 u(t-2)

with poles ``p1 = 0.9``, ``p2 = 0.6``, ``b0 = 0.05``, ``b1 = 0.03`` (a zero at ``-0.6``;
static gain ``(b0 + b1) / ((1 - p1) (1 - p2)) = 2``).  The slow pole dominates; the
fast one and the zero are what the first-order model leaves out.

Source: the sampled series connection of two first-order lags (K. J. Astrom,
B. Wittenmark, *Computer-Controlled Systems*, 3rd ed., 1997, example 2.6 with other
numbers); constructed for the zoo of issue 14.
"""
from __future__ import annotations

import numpy as np

from .base import Plant

__all__ = ["RealPolesPlant", "RealPolesParams"]


class RealPolesPlant(Plant, table="real_poles"):
    """Second-order SISO plant with real poles and a zero."""

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:
        ya, yb, ub = float(self._yh[0][0]), float(self._yh[1][0]), float(self._uh[0][0])
        return np.array([(p.p1 + p.p2) * ya - p.p1 * p.p2 * yb + p.b0 * float(u[0]) + p.b1 * ub])


RealPolesParams = RealPolesPlant.Params
