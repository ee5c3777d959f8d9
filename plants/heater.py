"""An electric heater in physical units: power in percent, temperature in degrees Celsius.

A lumped thermal mass heated by ``u`` percent of the rated power and losing heat to
the ambient::

    tau dT/dt = -(T - T_amb) + K sat(u),     sat(u) = min(max(u, 0), 100)

with ``tau = 12`` s, ``K = 0.8`` degC per %, ``T_amb = 20`` degC: full power holds
100 degC, zero power lets the mass cool to 20 degC, so the reachable temperatures are
``[20, 100]`` and the actuator is one-sided (a heater cannot cool).  The input is held
over a step ``dt`` and the model solved exactly:
``T(t + dt) = T_inf + (T(t) - T_inf) exp(-dt / tau)``, ``T_inf = T_amb + K sat(u)``.
It starts at ``T_amb``.  Sampled at ``Ts = 1`` s it is
``T(t) = a T(t-1) + b u(t-1) + (1 - a) T_amb`` with ``a = exp(-1/12) = 0.920``,
``b = K (1 - a) = 0.064``: a constant modelling error of 1.6 degC per sample for
the controller's model, which has no intercept.

Source: the first-order thermal process (K. J. Astrom, T. Hagglund, *Advanced PID
Control*, ISA, 2006, section 2.7, the first-order model ``K / (1 + s T)``);
numbers for the zoo of issue 14.
"""
from __future__ import annotations

import math

import numpy as np

from .base import Plant

__all__ = ["HeaterPlant", "HeaterParams"]


class HeaterPlant(Plant, table="heater"):
    """Heater with a one-sided actuator; output the temperature in degC."""

    def _init_extra(self) -> None:
        self._yh[:] = self.params.T_amb

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:
        dt = 1.0 if dt is None else float(dt)
        T_inf = p.T_amb + p.K * min(max(float(u[0]), 0.0), p.u_max)
        return np.array([T_inf + (float(self._yh[0][0]) - T_inf) * math.exp(-dt / p.tau)])


HeaterParams = HeaterPlant.Params
