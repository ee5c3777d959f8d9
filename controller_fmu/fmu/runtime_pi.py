"""The runtime of the discrete PI baseline FMU (python backend)."""
from __future__ import annotations

import numpy as np
from pythonfmu.enums import Fmi2Status

from controller_fmu.core.pi import DiscretePI

from .runtime import Runtime

__all__ = ["PIRuntime"]


class PIRuntime(Runtime):
    """The discrete PI baseline (:class:`~controller_fmu.core.pi.DiscretePI`) with the
    controller's interface, for comparisons."""

    FAST_INPUTS, FAST_OUTPUTS = ("r", "y"), ("u",)
    #: accepted range of |r| and |y| (the controller's default ``input_max``)
    INPUT_MAX = 1e6

    def setup(self, settings):
        self.n = settings["n"]

    def build_model(self) -> bool:
        for key in ("kp", "ki", "u_min", "u_max"):
            bad = ~np.isfinite(np.array(self.v[key]))
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                self.log(f"{key}[{i + 1}] = {float(self.v[key][i])!r} is out of range; allowed: finite values",
                         Fmi2Status.error)
                return False
        low = np.array(self.v["u_min"]) >= np.array(self.v["u_max"])
        if low.any():
            i = int(np.flatnonzero(low)[0])
            self.log(f"u_min[{i + 1}] = {float(self.v['u_min'][i])!r} must be below u_max[{i + 1}]",
                     Fmi2Status.error)
            return False
        self.core = DiscretePI(self.v["kp"], self.v["ki"], self.v["u_min"], self.v["u_max"])
        return True

    def do_step(self, t: float, h: float) -> bool:
        if self.not_ready():
            return False
        for key in ("r", "y"):
            bad = next((i for i, x in enumerate(self.v[key]) if not abs(x) <= self.INPUT_MAX), None)
            if bad is not None:
                self.log(f"doStep at t = {t!r}: input {key}[{bad + 1}] = {float(self.v[key][bad])!r} is out of "
                         f"range; allowed: |{key}| <= {self.INPUT_MAX:g}; step discarded, state unchanged",
                         Fmi2Status.discard)
                return False
        count, next_k = self.clock.instants(t, h)
        if count:
            try:
                for _ in range(count):
                    u = self.core.step(self.v["r"], self.v["y"])
            except ValueError as exc:
                self.log(f"doStep at t = {t!r}: input {exc}; step discarded, state unchanged",
                         Fmi2Status.discard)
                return False
            self.v["u"][:] = u.tolist()
            self.v["e"][:] = self.core.e.tolist()
        self.warn_step(h)              # after success: a refused step leaves the flag alone
        self.clock.next_k = next_k
        return True

    def model_state(self):
        return self.core.integral.tolist()

    def load_model_state(self, state) -> None:
        integral = np.array(state, dtype=float) if isinstance(state, list) else None
        if integral is None or integral.shape != (self.n,) or not np.isfinite(integral).all():
            raise ValueError(f"PI state {state!r}: a list of {self.n} finite numbers expected")
        self.core.integral = integral
