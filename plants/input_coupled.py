"""A 2x2 linear plant whose inputs each drive both outputs.

::

    y1(t) = a1 y1(t-1) + b11 u1(t-1) + b12 u2(t-1)
    y2(t) = a2 y2(t-1) + b21 u1(t-1) + b22 u2(t-1)

with ``a = (0.7, 0.5)``, ``B = [[0.5, 0.25], [0.2, 0.6]]`` (diagonally dominant,
``det B = 0.25``).  Unlike the output coupling of the paper's plant, the coupling
acts in the same sample as the control: to the decoupling controller the other
channel's ``u`` is a modelling error that only the network can predict.

Source: the input-coupled discrete two-input two-output system, constructed for
the zoo of issue 14 (cf. S. Skogestad, I. Postlethwaite, *Multivariable Feedback
Control*, 2nd ed., 2005, section 3.3, the interaction of inputs).
"""
from __future__ import annotations

import numpy as np

from .base import Plant

__all__ = ["InputCoupledPlant", "InputCoupledParams"]


class InputCoupledPlant(Plant, table="input_coupled"):
    """Linear 2x2 plant with input coupling."""

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:
        y1, y2 = self._yh[0].tolist()
        u1, u2 = float(u[0]), float(u[1])
        return np.array([p.a1 * y1 + p.b11 * u1 + p.b12 * u2, p.a2 * y2 + p.b21 * u1 + p.b22 * u2])


InputCoupledParams = InputCoupledPlant.Params
