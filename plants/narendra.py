"""SISO nonlinear plant of Narendra & Parthasarathy (1990), example 2.

::

    y(t) = y(t-1) y(t-2) (y(t-1) + 2.5) / (1 + y(t-1)^2 + y(t-2)^2) + b u(t-1)

with ``b = 1``.  The autonomous part is a bounded nonlinear function of the last
two outputs; the paper identifies it with a multilayer network, the standard
benchmark of neural adaptive control.

Source: K. S. Narendra, K. Parthasarathy, "Identification and control of
dynamical systems using neural networks", *IEEE Trans. Neural Networks* 1(1),
1990, example 2 (eq. 19).
"""
from __future__ import annotations

import numpy as np

from .base import Plant

__all__ = ["NarendraPlant", "NarendraParams"]


class NarendraPlant(Plant, table="narendra"):
    """Narendra & Parthasarathy example 2 (SISO)."""

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:
        ya, yb = float(self._yh[0][0]), float(self._yh[1][0])
        return np.array([ya * yb * (ya + p.c) / (1.0 + ya * ya + yb * yb) + p.b * float(u[0])])


NarendraParams = NarendraPlant.Params
