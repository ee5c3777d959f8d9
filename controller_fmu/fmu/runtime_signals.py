"""The runtimes of the signal FMUs (python backend): reference samples and the
benchmark's pass-through."""
from __future__ import annotations

from .runtime import Runtime

__all__ = ["PassThroughRuntime", "ReferenceRuntime"]


class PassThroughRuntime(Runtime):
    """Output ``j`` copies input ``source[j]`` at every step: the benchmark's floor."""

    FAST_INPUTS, FAST_OUTPUTS = ("in",), ("out",)
    CLOCKED = False

    def setup(self, settings):
        self.source = settings["source"]

    def do_step(self, t: float, h: float) -> bool:
        src, out = self.v["in"], self.v["out"]
        for j, i in enumerate(self.source):
            out[j] = src[i]
        return True


class ReferenceRuntime(Runtime):
    """Outputs the reference samples of its settings: ``r(k)`` from ``t0 + k Ts`` on (held
    after the last sample).  Lets a whole scenario run in tools without a signal
    generator (SSP, libcosim)."""

    RIGHT_CLOSED = True

    def setup(self, settings):
        self.samples = [list(map(float, row)) for row in settings["table"]]

    def build_model(self) -> bool:
        self.v["r"][:] = self.samples[0]
        return True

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
