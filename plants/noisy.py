"""A first-order plant measured through seeded Gaussian noise.

::

    x(t) = a x(t-1) + b u(t-1)
    y(t) = x(t) + sigma w(t),      w(t) ~ N(0, 1) independent

with ``a = 0.7``, ``b = 0.5``, ``sigma = 0.05``.  The noise is drawn from
``numpy.random.default_rng(seed)`` (reset re-seeds it; the generator's state is part of
the plant state), so every run is reproducible.  The estimator sees a noisy
regressor (an errors-in-variables bias of ``a_hat``), the gains adapt on noise.

Each ``w(t)`` is made by the Box-Muller transform from two doubles ``r1, r2`` of
``Generator.random()`` (uniform on ``[0, 1)``)::

    w = sqrt(-2 ln(1 - r1)) cos(2 pi r2)

(``1 - r1`` lies in ``(0, 1]``, so the logarithm is finite), one ``w`` per sample,
the sine partner left unused.  ``w`` is exactly standard normal; it is not
``Generator.standard_normal()``, whose ziggurat tables a native port would have to
copy: ``random()`` is what the native library's numpy-equal PCG64 reproduces bit for
bit (``controller_fmu/native/src/hs_rng.c``), so the C plant draws the same noise.
The seed is a whole number in ``[0, 1e15]`` (every such number is an exact double);
another value is refused.  A step that fails (a non-finite output) leaves ``x`` and
the generator as they were.

Source: the output-error model with white measurement noise (L. Ljung, *System
Identification*, 2nd ed., 1999, section 4.2); numbers for the zoo of issue 14.
G. E. P. Box, M. E. Muller, "A note on the generation of random normal deviates",
*Ann. Math. Statist.* 29(2), 1958.
"""
from __future__ import annotations

import math

import numpy as np

from .base import Plant, check_whole

__all__ = ["NoisyPlant", "NoisyParams"]


def box_muller(r1: float, r2: float) -> float:
    """A standard normal deviate from two uniform ones on ``[0, 1)`` (Box & Muller 1958)."""
    return math.sqrt(-2.0 * math.log(1.0 - r1)) * math.cos(2.0 * math.pi * r2)


class NoisyPlant(Plant, table="noisy"):
    """First-order SISO plant with measurement noise."""

    def _init_extra(self) -> None:
        check_whole(self.params, "seed", "0, 1, 2, ...")
        self._rng = np.random.default_rng(int(self.params.seed))
        self.x = 0.0

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:
        before = self._rng.bit_generator.state
        x = p.a * self.x + p.b * float(u[0])
        r1, r2 = float(self._rng.random()), float(self._rng.random())
        y = x + p.sigma * box_muller(r1, r2)
        if math.isfinite(y):
            self.x = x
        else:                       # Plant.step raises: leave the state as it was
            self._rng.bit_generator.state = before
        return np.array([y])

    def _extra_state(self):
        return {"x": self.x, "rng": self._rng.bit_generator.state}

    def _set_extra(self, extra) -> None:
        if extra is not None:
            self.x = float(extra["x"])
            self._rng.bit_generator.state = extra["rng"]


NoisyParams = NoisyPlant.Params
