"""A 3-channel nonlinear coupled plant, the 3x3 analogue of the paper's plant.

With ``D(t) = 1 + y1 y2 + y2 y3 + y3 y1`` (all at ``t-1``)::

    y1(t) = 0.4 y1(t-1)^2 / D + 0.15 y2(t-2) + 0.05 y3(t-2) + 0.6 u1(t-1)
    y2(t) = 0.3 y2(t-1)^2 / D + 0.10 y3(t-2) + 0.10 y1(t-2) + 0.5 u2(t-1)
    y3(t) = 0.2 y3(t-1)^2 / D + 0.10 y1(t-2) + 0.10 y2(t-2) + 0.4 u3(t-1)

Like the paper's plant, ``D`` vanishes for outputs of mixed sign and large
magnitude; the model then raises :class:`~plants.base.PlantError`.

Source: constructed for this project after the paper's section-5 plant.
"""
from __future__ import annotations

import numpy as np

from .base import Plant, PlantError

__all__ = ["Coupled3Plant", "Coupled3Params"]


class Coupled3Plant(Plant, table="coupled3"):
    """3x3 nonlinear coupled plant."""

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:
        (y1, y2, y3), (z1, z2, z3) = self._yh[0].tolist(), self._yh[1].tolist()
        D = 1.0 + y1 * y2 + y2 * y3 + y3 * y1
        if abs(D) < p.d_eps:
            raise PlantError(f"Coupled3Plant: denominator D = {D!r} within {p.d_eps:g} of zero at sample "
                             f"{self.k + 1}; y(t-1) = {[y1, y2, y3]}")
        return np.array([
            p.c1 * y1 * y1 / D + p.g12 * z2 + p.g13 * z3 + p.b1 * u[0],
            p.c2 * y2 * y2 / D + p.g23 * z3 + p.g21 * z1 + p.b2 * u[1],
            p.c3 * y3 * y3 / D + p.g31 * z1 + p.g32 * z2 + p.b3 * u[2],
        ])


Coupled3Params = Coupled3Plant.Params
