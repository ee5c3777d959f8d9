"""The speed of a motor whose load torque is switched on and off: load step disturbances.

::

    y(t) = a y(t-1) + b (u(t-1) - L(t-1)),   L(k) = load if floor(k / period) is odd, else 0

with ``a = 0.9``, ``b = 0.2`` (static gain 2), ``load = 1.5`` (in units of ``u``) and
``period = 250`` samples: the load comes on at sample 250, goes off at 500, and so
on; each change is a step of ``-b load = -0.3`` at the plant's input that no
controller sees coming (the floor of the reference says nothing about it).

Source: the load disturbance at the process input (K. J. Astrom, T. Hagglund,
*Advanced PID Control*, ISA, 2006, section 4.2, load disturbance attenuation);
numbers for the zoo of issue 21.
"""
from __future__ import annotations

import numpy as np

from .base import Plant, odd_period

__all__ = ["LoadStepPlant", "LoadStepParams"]


class LoadStepPlant(Plant, table="load_step"):
    """First-order SISO plant with a switched load at its input."""

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:
        load = p.load if odd_period(self.k, p.period) else 0.0     # L(t-1), t - 1 = k
        return np.array([p.a * float(self._yh[0][0]) + p.b * (float(u[0]) - load)])


LoadStepParams = LoadStepPlant.Params
