"""Three equal thermal capacities in series, sampled fast: a zero outside the unit circle.

The continuous plant ``K / (1 + s tau)^3`` (a jacket, a wall and the contents of a
vessel, say) with its input held over each sample, solved exactly: with the lags'
states ``x1 -> x2 -> x3``, ``c = 1 / tau`` (``tau`` in samples), ``g = exp(-c)`` and the
input ``v = K u(t-1)``::

    x1(t) = v + g (x1(t-1) - v)
    x2(t) = v + g ((x2(t-1) - v) + c (x1(t-1) - v))
    x3(t) = v + g ((x3(t-1) - v) + c (x2(t-1) - v) + c^2 / 2 (x1(t-1) - v))
    y(t)  = x3(t)

(the matrix exponential of the chain ``-(I - N) / tau``, ``N`` the shift, is
``g (I + c N + c^2 N^2 / 2)``).  With ``tau = 3`` samples the sampled transfer
function has the zeros -2.91 and -0.21: the first lies outside the unit circle, a
sampling zero of relative degree three (non-minimum phase although the continuous
plant is not), and a step of ``u`` shows in ``y`` only by 0.5 % after one sample.

Source: K. J. Astrom, P. Hagander, J. Sternby, "Zeros of sampled systems",
*Automatica* 20(1), 1984 (the sampling zeros of ``1 / s^3`` tend to -3.73 and
-0.27); numbers for the zoo of issue 21.
"""
from __future__ import annotations

import math

import numpy as np

from .base import Plant

__all__ = ["ThreeLagsPlant", "ThreeLagsParams"]


class ThreeLagsPlant(Plant, table="three_lags"):
    """Third-order lag sampled with a zero-order hold (a sampling zero outside the unit circle)."""

    def _init_extra(self) -> None:
        self.x = [0.0, 0.0, 0.0]

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:
        c = 1.0 / p.tau
        g = math.exp(-c)
        v = p.K * float(u[0])
        d1, d2, d3 = self.x[0] - v, self.x[1] - v, self.x[2] - v
        self.x = [v + g * d1, v + g * (d2 + c * d1), v + g * (d3 + c * d2 + c * c / 2.0 * d1)]
        return np.array([self.x[2]])

    def _extra_state(self):
        return {"x": list(self.x)}

    def _set_extra(self, extra) -> None:
        if extra is not None:
            self.x = [float(v) for v in extra["x"]]


ThreeLagsParams = ThreeLagsPlant.Params
