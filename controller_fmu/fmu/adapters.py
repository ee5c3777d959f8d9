"""The runtimes of the FMU kinds: controller, plant, PI baseline, reference signals and
the benchmark's pass-through."""
from __future__ import annotations


import numpy as np
from pythonfmu.enums import Fmi2Status

from controller_fmu.core import ControllerConfig, HyperstableController
from controller_fmu.core.config import BOOL_FIELDS, PER_CHANNEL_FIELDS
from controller_fmu.core.pi import DiscretePI
from controller_fmu.interface import OUTPUT_CODES, controller_interface, pi_interface, plant_interface

from .runtime import Runtime, SampleClock

_OUTPUT_NAMES = {v: k for k, v in OUTPUT_CODES.items()}


class ControllerRuntime(Runtime):
    """The hyperstable controller: ``r``, ``y``, ``adapt`` in; ``u`` and diagnostics out."""

    FAST_INPUTS, FAST_OUTPUTS = ("r", "y"), ("u",)

    def table(self, settings):
        self.base_config = ControllerConfig.from_dict(settings["config"])
        self.core = None
        return controller_interface(self.base_config, settings["Ts"])

    def output_getter(self, var):
        # outputs read the core's own values (start values until it exists): no copies per step
        start, key, i = var.start, var.key, var.channel
        return lambda: start if self.core is None else self.core.value(key, i)

    def exit_initialization_mode(self):
        Ts = self.check_Ts()
        if Ts is None:
            return Fmi2Status.error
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
                    return Fmi2Status.error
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
            return Fmi2Status.error
        self.core = HyperstableController(config)
        self.clock = SampleClock(Ts)
        self.clock.t0 = self.t0
        self.initialized = True
        return Fmi2Status.ok

    def do_step(self, t: float, h: float) -> bool:
        if not self.initialized:
            return not self.not_ready()
        clock = self.clock
        count, next_k = clock.instants(t, h)
        if not clock.warned:
            self.warn_step(h)
        if count:
            core, v = self.core, self.v
            core.adapt = v["adapt"][0] != 0.0
            r, y = v["r"], v["y"]
            try:
                for _ in range(count):
                    core.step_values(r, y)
            except ValueError as exc:
                self.log(f"doStep at t = {t!r}: input {exc}; step discarded, state unchanged",
                         Fmi2Status.discard)
                return False
        self.clock.next_k = next_k
        return True

    def model_state(self):
        return self.core.get_state()

    def load_model_state(self, state) -> None:
        self.core.set_state(state)


class PlantRuntime(Runtime):
    """Any registered plant: ``u`` in, ``y`` out, its parameters."""

    FAST_INPUTS, FAST_OUTPUTS = ("u",), ("y",)

    def table(self, settings):
        import plants
        self.plant_cls = plants.get(settings["plant"])
        self.params = self.plant_cls.Params(**settings.get("params", {}))
        return plant_interface(self.plant_cls, self.params, settings["Ts"])

    def exit_initialization_mode(self):
        Ts = self.check_Ts()
        if Ts is None:
            return Fmi2Status.error
        from dataclasses import fields
        values = {f.name: self.scalar(f.name) for f in fields(self.params)}
        try:
            self.plant = self.plant_cls(**values)
        except ValueError as exc:
            self.log(f"invalid parameter: {exc}", Fmi2Status.error)
            return Fmi2Status.error
        self.clock = SampleClock(Ts, right_closed=True)
        self.clock.t0 = self.t0
        self.initialized = True
        self.v["y"][:] = self.plant.y.tolist()
        return Fmi2Status.ok

    def do_step(self, t: float, h: float) -> bool:
        from plants.base import PlantError
        if self.not_ready():
            return False
        plant, u = self.plant, np.array(self.v["u"])
        if not np.isfinite(u).all():
            i = int(np.flatnonzero(~np.isfinite(u))[0])
            self.log(f"doStep at t = {t!r}: input u[{i + 1}] = {float(u[i])!r} is not finite; allowed: finite "
                     f"values; step discarded, state unchanged", Fmi2Status.discard)
            return False
        if plant.discrete:
            count, next_k = self.clock.instants(t, h)
            if not self.clock.warned:
                self.warn_step(h)
        # one plant step is atomic (it raises before it changes anything); several need a snapshot
        before = plant.get_state() if plant.discrete and count > 1 else None
        try:
            if plant.discrete:
                for _ in range(count):
                    plant.step(u)
                self.clock.next_k = next_k
            else:
                plant.step(u, h)
        except PlantError as exc:
            if before is not None:
                plant.set_state(before)
            self.log(f"doStep at t = {t!r}: {exc}", Fmi2Status.error)
            return False
        self.v["y"][:] = plant.y.tolist()
        return True

    def model_state(self):
        return self.plant.get_state()

    def load_model_state(self, state) -> None:
        self.plant.set_state(state)


class PIRuntime(Runtime):
    """The discrete PI baseline (:class:`~controller_fmu.core.pi.DiscretePI`) with the
    controller's interface, for comparisons."""

    FAST_INPUTS, FAST_OUTPUTS = ("r", "y"), ("u",)

    def table(self, settings):
        self.n = settings["n"]
        return pi_interface(self.n, settings["pi"], settings["Ts"])

    def exit_initialization_mode(self):
        Ts = self.check_Ts()
        if Ts is None:
            return Fmi2Status.error
        for key in ("kp", "ki", "u_min", "u_max"):
            bad = ~np.isfinite(np.array(self.v[key]))
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                self.log(f"{key}[{i + 1}] = {float(self.v[key][i])!r} is out of range; allowed: finite values",
                         Fmi2Status.error)
                return Fmi2Status.error
        low = np.array(self.v["u_min"]) >= np.array(self.v["u_max"])
        if low.any():
            i = int(np.flatnonzero(low)[0])
            self.log(f"u_min[{i + 1}] = {float(self.v['u_min'][i])!r} must be below u_max[{i + 1}]",
                     Fmi2Status.error)
            return Fmi2Status.error
        self.core = DiscretePI(self.v["kp"], self.v["ki"], self.v["u_min"], self.v["u_max"])
        self.clock = SampleClock(Ts)
        self.clock.t0 = self.t0
        self.initialized = True
        return Fmi2Status.ok

    def do_step(self, t: float, h: float) -> bool:
        if self.not_ready():
            return False
        count, next_k = self.clock.instants(t, h)
        self.warn_step(h)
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
        self.clock.next_k = next_k
        return True

    def model_state(self):
        return self.core.integral.tolist()

    def load_model_state(self, state) -> None:
        self.core.integral = np.array(state, dtype=float)


class PassThroughRuntime(Runtime):
    """Output ``j`` copies input ``source[j]`` at every step: the benchmark's floor."""

    FAST_INPUTS, FAST_OUTPUTS = ("in",), ("out",)

    def table(self, settings):
        from controller_fmu.interface import passthrough_interface
        self.source = settings["source"]
        return passthrough_interface(settings["inputs"], settings["outputs"], settings["Ts"])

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

    def table(self, settings):
        from controller_fmu.interface import reference_interface
        self.samples = [list(map(float, row)) for row in settings["table"]]
        return reference_interface(len(self.samples[0]), self.samples[0], settings["Ts"])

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


RUNTIMES = {"controller": ControllerRuntime, "plant": PlantRuntime, "pi": PIRuntime,
            "passthrough": PassThroughRuntime, "reference": ReferenceRuntime}


def make_runtime(slave):
    """The runtime for the kind recorded in the FMU's settings."""
    from .runtime import load_settings
    kind = load_settings(slave.resources)["kind"]
    return RUNTIMES[kind](slave)
