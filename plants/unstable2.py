"""An open-loop unstable second-order plant.

::

    y(t) = (p1 + p2) y(t-1) - p1 p2 y(t-2) + b u(t-1)

with poles ``p1 = 1.05`` (unstable) and ``p2 = 0.5``, ``b = 0.4``.  Left alone it
diverges like ``1.05^t``; with the output limits of +-5 the controller can hold it
only while ``|y|`` stays small enough for ``u`` to pull it back
(``|y| <= 5 b / |(1 - p1)(1 - p2)| = 80`` in steady state, far less in transients).

Source: constructed for the zoo of issue 14 (the sampled unstable lag, cf.
K. J. Astrom, B. Wittenmark, *Computer-Controlled Systems*, 3rd ed., 1997,
section 5.8).
"""
from __future__ import annotations

import numpy as np

from .base import Plant

__all__ = ["Unstable2Plant", "Unstable2Params"]


class Unstable2Plant(Plant, table="unstable2"):
    """Open-loop unstable second-order SISO plant."""

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:
        ya, yb = float(self._yh[0][0]), float(self._yh[1][0])
        return np.array([(p.p1 + p.p2) * ya - p.p1 * p.p2 * yb + p.b * float(u[0])])


Unstable2Params = Unstable2Plant.Params
