"""The runtime of the controller FMU (python backend)."""
from __future__ import annotations

import math

from pythonfmu.enums import Fmi2Status

from controller_fmu.core import ControllerConfig, HyperstableController
from controller_fmu.core.config import BOOL_FIELDS, OUTPUT_KINDS, PER_CHANNEL_FIELDS

from .runtime import Runtime

__all__ = ["ControllerRuntime"]

_OUTPUT_NAMES = dict(enumerate(OUTPUT_KINDS))


class ControllerRuntime(Runtime):
    """The hyperstable controller: ``r``, ``y``, ``adapt`` in; ``u`` and diagnostics out."""

    FAST_INPUTS, FAST_OUTPUTS = ("r", "y"), ("u",)

    def setup(self, settings):
        self.base_config = ControllerConfig.from_dict(settings["config"])
        self.core = None

    def output_getter(self, var):
        # outputs read the core's own values (start values until it exists): no copies per step
        start, key, i = var.start, var.key, var.channel
        return lambda: start if self.core is None else self.core.value(key, i)

    def build_model(self) -> bool:
        values = {}
        for key in self.base_config.to_dict():
            if key == "n":
                continue
            if key in PER_CHANNEL_FIELDS:
                values[key] = self.per_channel(key, int if key == "sign_b" else float)
            elif key == "output":
                code = self.scalar("output", int)
                if code not in _OUTPUT_NAMES:
                    self.log(f"output = {code!r} is out of range; allowed: 0 (bipolar), 1 (sigmoid), "
                             f"2 (linear)", Fmi2Status.error)
                    return False
                values[key] = _OUTPUT_NAMES[int(code)]
            elif key in BOOL_FIELDS:
                values[key] = bool(self.scalar(key))
            else:
                default = getattr(self.base_config, key)
                values[key] = self.scalar(key, type(default))
        try:
            config = ControllerConfig(n=self.base_config.n, **values)
        except ValueError as exc:
            self.log(f"invalid parameter: {exc}", Fmi2Status.error)
            return False
        self.core = HyperstableController(config)
        return True

    def do_step(self, t: float, h: float):
        """Execute the sample instants in ``[t, t + h)``; a refused step (a bad input:
        Discard) changes nothing, not the ``adapt`` switch nor the once-only warning
        flag; a non-finite ``u`` (no setting in its range gives one) is fmi2Error."""
        if not self.initialized:
            return not self.not_ready()
        clock = self.clock
        count, next_k = clock.instants(t, h)
        if count:
            core, v = self.core, self.v
            adapt_before = core.adapt
            core.adapt = v["adapt"][0] != 0.0
            r, y = v["r"], v["y"]
            notes = []
            try:
                if core.config.delay_max:
                    for _ in range(count):
                        before = core.supervision_counts()
                        core.step_values(r, y)
                        notes += core.supervision_changes(before)
                else:
                    for _ in range(count):
                        core.step_values(r, y)
            except ValueError as exc:
                core.adapt = adapt_before
                self.log(f"doStep at t = {t!r}: input {exc}; step discarded, state unchanged",
                         Fmi2Status.discard)
                return False
            bad = next((i for i in range(len(r)) if not math.isfinite(core.value("u", i))), None)
            if bad is not None:
                self.log(f"doStep at t = {t!r}: the controller's output u[{bad + 1}] = "
                         f"{core.value('u', bad)!r} is not finite; the instance is in the error state "
                         f"(fmi2SetFMUstate or fmi2Reset)", Fmi2Status.error)
                return Fmi2Status.error
            for line in notes[:16]:          # D25's changes, once the step succeeded (as the native FMU)
                self.log(line, Fmi2Status.warning)
            if len(notes) > 16:
                self.log(f"supervisor (D25): {len(notes) - 16} more changes in this step", Fmi2Status.warning)
        if not clock.warned:
            self.warn_step(h)          # after success: a refused step leaves the flag alone
        clock.next_k = next_k
        return True

    def model_state(self):
        return self.core.get_state()

    def load_model_state(self, state) -> None:
        self.core.set_state(state)
