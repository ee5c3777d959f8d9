"""The quadruple-tank process (continuous time, 2x2, coupled), integrated in the model.

Four tanks; pump ``i`` (voltage ``v_i``) feeds a fraction ``gamma_i`` of its flow to a
lower tank and the rest to the upper tank on the other side::

    dh1/dt = (-a1 sqrt(2 g h1) + a3 sqrt(2 g h3) + gamma1 k1 v1) / A1
    dh2/dt = (-a2 sqrt(2 g h2) + a4 sqrt(2 g h4) + gamma2 k2 v2) / A2
    dh3/dt = (-a3 sqrt(2 g h3) + (1 - gamma2) k2 v2) / A3
    dh4/dt = (-a4 sqrt(2 g h4) + (1 - gamma1) k1 v1) / A4
    y = kc [h1, h2]

Levels are kept at or above zero (an empty tank stays empty) and the pump
voltages are limited to ``[0, v_max]`` (a pump cannot run backwards).  Between
samples the model is integrated with classical Runge-Kutta (RK4) in sub-steps of
at most ``max_step`` seconds, the input held.  It starts at the operating point
of ``v = (3, 3)`` V.

Parameters are those of the minimum-phase setting of the source (cm, s, V).

Source: K. H. Johansson, "The quadruple-tank process: a multivariable laboratory
process with an adjustable zero", *IEEE Trans. Control Systems Technology* 8(3),
2000, table I and eqs. 1-2.
"""
from __future__ import annotations

import math

import numpy as np

from .base import Plant

__all__ = ["QuadrupleTank", "QuadrupleTankParams"]


class QuadrupleTank(Plant, table="quadruple_tank"):
    """Johansson's quadruple-tank process; outputs ``kc h1``, ``kc h2`` (V)."""

    def _init_extra(self) -> None:
        self.h = self.equilibrium(np.array([3.0, 3.0]))
        self._yh[:] = self.params.kc * self.h[:2]

    def equilibrium(self, v: np.ndarray) -> np.ndarray:
        """Steady levels for constant pump voltages ``v``."""
        p = self.params
        q3 = (1 - p.gamma2) * p.k2 * v[1]
        q4 = (1 - p.gamma1) * p.k1 * v[0]
        h3 = (q3 / p.a3) ** 2 / (2 * p.g)
        h4 = (q4 / p.a4) ** 2 / (2 * p.g)
        h1 = ((p.gamma1 * p.k1 * v[0] + q3) / p.a1) ** 2 / (2 * p.g)
        h2 = ((p.gamma2 * p.k2 * v[1] + q4) / p.a2) ** 2 / (2 * p.g)
        return np.array([h1, h2, h3, h4])

    def _f(self, h: np.ndarray, v: np.ndarray) -> np.ndarray:
        p = self.params
        s = np.sqrt(2 * p.g * np.maximum(h, 0.0))
        return np.array([
            (-p.a1 * s[0] + p.a3 * s[2] + p.gamma1 * p.k1 * v[0]) / p.A1,
            (-p.a2 * s[1] + p.a4 * s[3] + p.gamma2 * p.k2 * v[1]) / p.A2,
            (-p.a3 * s[2] + (1 - p.gamma2) * p.k2 * v[1]) / p.A3,
            (-p.a4 * s[3] + (1 - p.gamma1) * p.k1 * v[0]) / p.A4,
        ])

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:
        dt = 1.0 if dt is None else float(dt)
        v = np.clip(u, 0.0, p.v_max)
        steps = max(1, math.ceil(dt / p.max_step - 1e-9))
        hs = dt / steps
        h = self.h.copy()
        for _ in range(steps):
            k1 = self._f(h, v)
            k2 = self._f(h + 0.5 * hs * k1, v)
            k3 = self._f(h + 0.5 * hs * k2, v)
            k4 = self._f(h + hs * k3, v)
            h = np.maximum(h + hs / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4), 0.0)
        self.h = h
        return p.kc * h[:2]

    def _extra_state(self):
        return self.h.tolist()

    def _set_extra(self, extra) -> None:
        if extra is not None:
            self.h = np.array(extra, dtype=float)


QuadrupleTankParams = QuadrupleTank.Params
