"""A first-order lag behind a transport delay: a heat exchanger fed through a long pipe.

::

    y(t) = a y(t-1) + b u(t-d)

with ``a = 0.7``, ``b = 0.3`` (static gain 1) and the dead time ``d = 3`` samples, a
whole number in ``1 .. 8``.  ``d = 1`` is the controller's own model; for ``d > 1``
the input acts ``d - 1`` samples later than the controller's ``input_delay = 1``
assumes (issue 21: the period-2 limit cycle between ``u_min`` and ``u_max``).  The
plant keeps the last seven inputs; a ``d`` that is not whole is refused.

Source: the first-order-plus-dead-time model (K. J. Astrom, T. Hagglund, *Advanced
PID Control*, ISA, 2006, section 2.7, ``K e^{-sL} / (1 + s T)``), sampled with a
delay of whole samples; numbers for the zoo of issue 21.
"""
from __future__ import annotations

import numpy as np

from .base import Plant, check_whole

__all__ = ["DeadTimePlant", "DeadTimeParams"]


class DeadTimePlant(Plant, table="dead_time", u_len=7):
    """First-order SISO plant with an input dead time of ``delay`` samples."""

    def _init_extra(self) -> None:
        check_whole(self.params, "delay", "1, 2, ..., 8")

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:
        d = int(p.delay)
        ud = float(u[0]) if d == 1 else float(self._uh[d - 2][0])   # u(t+1-d); _uh[j] = u(t-1-j)
        return np.array([p.a * float(self._yh[0][0]) + p.b * ud])


DeadTimeParams = DeadTimePlant.Params
