"""A 2x2 coupled plant whose gains change abruptly mid-run.

::

    y1(t) = a1 y1(t-1) + c12 y2(t-1) + b1 u1(t-1)
    y2(t) = a2 y2(t-1) + c21 y1(t-1) + b2 u2(t-1)

with ``(a1, a2, b1, b2, c12, c21) = (0.6, 0.5, 0.8, 0.6, 0.15, 0.1)`` before sample
``switch_at`` and ``(0.85, 0.3, 0.35, 1.1, -0.1, 0.2)`` from then on: the input
gain of channel 1 drops to less than half, that of channel 2 nearly doubles,
the coupling changes sign.  It tests how quickly the estimator and gains
re-adapt (the forgetting factor and covariance bound matter here).

Source: constructed for this project (an abrupt parameter change, the classic
test of adaptive control; cf. Astrom & Wittenmark, *Adaptive Control*, 1995,
ch. 1).
"""
from __future__ import annotations

import numpy as np

from .base import Plant

__all__ = ["SwitchingPlant", "SwitchingParams"]


class SwitchingPlant(Plant, table="switching"):
    """Linear coupled 2x2 plant with an abrupt change of its coefficients."""

    #: Known events (sample or parameter name, label): the figures mark them.
    EVENTS = (("switch_at", "gains and coupling change"),)

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:
        s = "1" if self.k + 1 >= p.switch_at else "0"
        g = {k: getattr(p, f"{k}_{s}") for k in ("a1", "a2", "b1", "b2", "c12", "c21")}
        y1, y2 = self._yh[0]
        return np.array([g["a1"] * y1 + g["c12"] * y2 + g["b1"] * u[0],
                         g["a2"] * y2 + g["c21"] * y1 + g["b2"] * u[1]])


SwitchingParams = SwitchingPlant.Params
