"""The level of a tank filled by a pump and drained at a constant rate: an integrator.

::

    y(t) = y(t-1) + b (u(t-1) - q)

with ``b = 0.1`` (level per unit of inflow and sample) and the draw-off ``q = 0.5``:
the level holds only at ``u = q`` and drifts away at any other constant inflow (a
pole at 1, no static gain).  The controller's model, pole ``a`` estimated, has no
intercept for ``-b q``; a PI needs its integral to hold the level.

Source: the liquid-storage tank with a pump on the outlet (D. E. Seborg,
T. F. Edgar, D. A. Mellichamp, *Process Dynamics and Control*, 2nd ed., 2004,
section 5.3, integrating processes); numbers for the zoo of issue 21.
"""
from __future__ import annotations

import numpy as np

from .base import Plant

__all__ = ["IntegratingPlant", "IntegratingParams"]


class IntegratingPlant(Plant, table="integrating"):
    """Integrating SISO plant with a constant draw-off."""

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:
        return np.array([float(self._yh[0][0]) + p.b * (float(u[0]) - p.q)])


IntegratingParams = IntegratingPlant.Params
