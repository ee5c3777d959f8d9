"""The runtimes of the signal FMUs (python backend): reference samples and the
benchmark's pass-through."""
from __future__ import annotations

from pythonfmu.enums import Fmi2Status

from .runtime import Runtime, SampleClock

__all__ = ["PassThroughRuntime", "ReferenceRuntime"]


class PassThroughRuntime(Runtime):
    """Output ``j`` copies input ``source[j]`` at every step: the benchmark's floor."""

    FAST_INPUTS, FAST_OUTPUTS = ("in",), ("out",)
    CLOCKED = False

    def setup(self, settings):
        self.source = settings["source"]

    def exit_initialization_mode(self):
        Ts = self.check_Ts()
        if Ts is None:
            return Fmi2Status.error
        self.clock = SampleClock(Ts)
        self.initialized = True
        return Fmi2Status.ok

    def do_step(self, t: float, h: float) -> bool:
        src, out = self.v["in"], self.v["out"]
        for j, i in enumerate(self.source):
            out[j] = src[i]
        return True


class ReferenceRuntime(Runtime):
    """Outputs the reference samples of its settings: ``r(k)`` from ``t0 + k Ts`` on (held
    after the last sample).  Lets a whole scenario run in tools without a signal
    generator (SSP, libcosim)."""

    def setup(self, settings):
        self.samples = [list(map(float, row)) for row in settings["table"]]

    def exit_initialization_mode(self):
        Ts = self.check_Ts()
        if Ts is None:
            return Fmi2Status.error
        self.clock = SampleClock(Ts, right_closed=True)
        self.clock.t0 = self.t0
        self.initialized = True
        self.v["r"][:] = self.samples[0]
        return Fmi2Status.ok

    def do_step(self, t: float, h: float) -> bool:
        if not self.initialized:
            return not self.not_ready()
        count, next_k = self.clock.instants(t, h)
        if not self.clock.warned:
            self.warn_step(h)
        self.clock.next_k = next_k
        k = min(next_k - 1, len(self.samples) - 1)   # instants done so far: 0 .. next_k - 1
        self.v["r"][:] = self.samples[max(k, 0)]
        return True
