"""The 2x2 nonlinear coupled plant of the paper's section 5.

With ``D(t) = 1 + y1(t-1) y2(t-1) + y1(t-2) y2(t-2)``::

    y1(t) = c11 y1(t-1)^2 / D + c12 y2(t-2) + b1 u1(t-1)
    y2(t) = c22 y2(t-1)^2 / D + c21 y1(t-2) + b2 u2(t-1)

with ``c11 = 0.5, c12 = 0.2, b1 = 0.5, c22 = 0.27, c21 = 0.1, b2 = 0.38``.  ``D``
vanishes when ``y1 y2`` goes negative enough; the plant then raises
:class:`~plants.base.PlantError` instead of returning inf or NaN.

Source: the paper, section 5 (the printed double minus sign cancels).
"""
from __future__ import annotations

import numpy as np

from .base import Plant, PlantError

__all__ = ["PaperPlant", "PaperPlantParams"]


class PaperPlant(Plant, table="paper"):
    """The section-5 plant; ``y`` starts at zero with zero history."""

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:
        (y1a, y2a), (y1b, y2b) = self._yh[0].tolist(), self._yh[1].tolist()  # y(t-1), y(t-2)
        D = 1.0 + y1a * y2a + y1b * y2b
        if abs(D) < p.d_eps:
            raise PlantError(f"PaperPlant: denominator D = {D!r} within {p.d_eps:g} of zero at "
                             f"sample {self.k + 1}; y(t-1) = [{y1a!r}, {y2a!r}], "
                             f"y(t-2) = [{y1b!r}, {y2b!r}]")
        y1 = p.c11 * y1a * y1a / D + p.c12 * y2b + p.b1 * u[0]
        y2 = p.c22 * y2a * y2a / D + p.c21 * y1b + p.b2 * u[1]
        return np.array([y1, y2])


PaperPlantParams = PaperPlant.Params
