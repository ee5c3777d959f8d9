"""A discrete PI controller: the baseline of ``hyperstable compare``.

``u(t) = kp e(t) + ki sum_{j <= t} e(j)``, limited to ``[u_min, u_max]``, with
conditional integration (the sum does not grow while the output is limited).
"""
from __future__ import annotations

import numpy as np

__all__ = ["DiscretePI"]


class DiscretePI:
    """Per-channel discrete PI with the ``step(r, y) -> u`` interface of the controller.

    Parameters
    ----------
    kp, ki, u_min, u_max : array_like, shape (n,)
    """

    def __init__(self, kp, ki, u_min, u_max):
        self.kp, self.ki = np.array(kp, dtype=float), np.array(ki, dtype=float)
        self.u_min, self.u_max = np.array(u_min, dtype=float), np.array(u_max, dtype=float)
        self.reset()

    def reset(self) -> None:
        self.integral = np.zeros_like(self.kp)
        self.e = np.zeros_like(self.kp)

    def step(self, r, y) -> np.ndarray:
        """One sample; ``ValueError`` for a non-finite input (state unchanged)."""
        r, y = np.array(r, dtype=float), np.array(y, dtype=float)
        for name, v in (("r", r), ("y", y)):
            bad = ~np.isfinite(v)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise ValueError(f"{name}[{i + 1}] = {float(v[i])!r} is not finite; allowed: finite values")
        e = r - y
        integral = self.integral + e
        u = self.kp * e + self.ki * integral
        limited = (u > self.u_max) | (u < self.u_min)
        self.integral = np.where(limited, self.integral, integral)
        self.e = e
        return np.clip(self.kp * e + self.ki * self.integral, self.u_min, self.u_max)

    def diagnostics(self) -> dict:
        return {"e": self.e.copy()}
