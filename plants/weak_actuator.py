"""A first-order plant whose actuator cannot reach every set-point.

::

    y(t) = a y(t-1) + b u(t-1)

with ``a = 0.6``, ``b = 0.08``: with the default output limits ``|u| <= 5`` the
steady outputs are ``|y| <= 5 b / (1 - a) = 1``; a set-point beyond that is
unreachable, and the best a controller can do is to hold ``u`` at the limit in the
right direction and resume tracking as soon as the set-point is reachable again
(issue 14: the anti-windup of version 1 left ``u`` at 0 for ever there).

Source: constructed for the zoo of issue 14 (an undersized actuator,
K. J. Astrom, T. Hagglund, *Advanced PID Control*, ISA, 2006, section 3.5,
integrator windup).
"""
from __future__ import annotations

import numpy as np

from .base import Plant

__all__ = ["WeakActuatorPlant", "WeakActuatorParams"]


class WeakActuatorPlant(Plant, table="weak_actuator"):
    """First-order SISO plant with a weak actuator."""

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:
        return np.array([p.a * float(self._yh[0][0]) + p.b * float(u[0])])


WeakActuatorParams = WeakActuatorPlant.Params
