"""A boiler drum level under feed-water flow (shrink and swell): an inverse response.

Two first-order paths of opposite sign from the feed-water flow ``u`` to the level ``y``:
a fast one that lowers the level (cold water collapses steam bubbles) and a slow one
that raises it (the water added)::

    x1(t) = p1 x1(t-1) + k1 u(t-1)          fast, opposing
    x2(t) = p2 x2(t-1) + k2 u(t-1)          slow, main
    y(t)  = x2(t) - x1(t)

with ``p1 = 0.5``, ``k1 = 0.4`` (static 0.8), ``p2 = 0.9``, ``k2 = 0.18`` (static 1.8):
static gain 1, but the first sample of a step response is ``k2 - k1 = -0.22``.  As one
transfer function ``y = (b0 + b1 q^-1) q^-1 / ((1 - p1 q^-1)(1 - p2 q^-1)) u`` with
``b0 = k2 - k1``, ``b1 = k1 p2 - k2 p1``: a zero at ``-b1 / b0 = 1.23``, outside the
unit circle (non-minimum phase; outside the paper's assumptions).

Source: inverse response from two opposing first-order processes (D. E. Seborg,
T. F. Edgar, D. A. Mellichamp, *Process Dynamics and Control*, 2nd ed., 2004,
section 6.1); the drum-level example of K. J. Astrom, R. D. Bell, "Drum-boiler
dynamics", *Automatica* 36(3), 2000; numbers for the zoo of issue 21.
"""
from __future__ import annotations

import numpy as np

from .base import Plant

__all__ = ["InverseResponsePlant", "InverseResponseParams"]


class InverseResponsePlant(Plant, table="inverse_response"):
    """SISO plant with a zero outside the unit circle (two opposing paths)."""

    def _init_extra(self) -> None:
        self.x1 = self.x2 = 0.0

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:
        v = float(u[0])
        self.x1, self.x2 = p.p1 * self.x1 + p.k1 * v, p.p2 * self.x2 + p.k2 * v
        return np.array([self.x2 - self.x1])

    def _extra_state(self):
        return {"x1": self.x1, "x2": self.x2}

    def _set_extra(self, extra) -> None:
        if extra is not None:
            self.x1, self.x2 = float(extra["x1"]), float(extra["x2"])


InverseResponseParams = InverseResponsePlant.Params
