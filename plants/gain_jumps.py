"""A steam valve on a header whose pressure is switched between two levels: a jumping gain.

::

    y(t) = a y(t-1) + b(t-1) u(t-1),   b(k) = b_lo if floor(k / period) is odd, else b_hi

with ``a = 0.7``, ``b_hi = 0.9``, ``b_lo = 0.15`` (the gain falls by a factor of 6 and
comes back) and ``period = 400`` samples.  Unlike the drifting gain's slow sine, the
input gain jumps: the estimate ``b_hat`` is wrong by the factor 6 at once and must
be re-learnt, each time.

Source: the time-varying plant of adaptive control (P. A. Ioannou, J. Sun, *Robust
Adaptive Control*, 1996, section 9.6, jumps in the parameters); numbers for the zoo
of issue 21.
"""
from __future__ import annotations

import numpy as np

from .base import Plant, odd_period

__all__ = ["GainJumpsPlant", "GainJumpsParams"]


class GainJumpsPlant(Plant, table="gain_jumps"):
    """First-order SISO plant whose input gain jumps between two values."""

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:
        b = p.b_lo if odd_period(self.k, p.period) else p.b_hi      # b(t-1), t - 1 = k
        return np.array([p.a * float(self._yh[0][0]) + b * float(u[0])])


GainJumpsParams = GainJumpsPlant.Params
