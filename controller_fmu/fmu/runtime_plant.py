"""The runtime of the plant FMUs (python backend): any plant of the registry."""
from __future__ import annotations

import math
from dataclasses import fields

import numpy as np
from pythonfmu.enums import Fmi2Status

import plants
from plants.base import PlantError

from .runtime import Runtime

__all__ = ["PlantRuntime"]


class PlantRuntime(Runtime):
    """Any registered plant: ``u`` in, ``y`` out, its parameters."""

    FAST_INPUTS, FAST_OUTPUTS = ("u",), ("y",)
    RIGHT_CLOSED = True

    @property
    def CLOCKED(self):
        # a continuous plant integrates over h and does not count sample instants
        return self.plant_cls.discrete

    def setup(self, settings):
        self.plant_cls = plants.get(settings["plant"])
        self.params = self.plant_cls.Params(**settings.get("params", {}))

    def build_model(self) -> bool:
        values = {f.name: self.scalar(f.name) for f in fields(self.params)}
        try:
            self.plant = self.plant_cls(**values)
        except ValueError as exc:
            self.log(f"invalid parameter: {exc}", Fmi2Status.error)
            return False
        self.v["y"][:] = self.plant.y.tolist()
        return True

    def do_step(self, t: float, h: float) -> bool:
        if self.not_ready():
            return False
        plant, u = self.plant, self.v["u"]
        bad = next((i for i, x in enumerate(u) if not math.isfinite(x) or abs(x) > plant.input_max), None)
        if bad is not None:
            what = "is not finite" if not math.isfinite(u[bad]) else "is out of range"
            self.log(f"doStep at t = {t!r}: input u[{bad + 1}] = {float(u[bad])!r} {what}; allowed: "
                     f"|u| <= {plant.input_max:g}; step discarded, state unchanged", Fmi2Status.discard)
            return False
        u = np.array(u)
        count = 1
        if plant.discrete:
            count, next_k = self.clock.instants(t, h)
        # one plant step is atomic (it raises before it changes anything); several need a snapshot
        before = plant.get_state() if count > 1 else None
        try:
            if plant.discrete:
                for _ in range(count):
                    plant.step(u)
            else:
                plant.step(u, h)
        except (PlantError, ValueError) as exc:
            if before is not None:
                plant.set_state(before)
            self.log(f"doStep at t = {t!r}: {exc}; step discarded, state unchanged", Fmi2Status.discard)
            return False
        if plant.discrete:             # after success: a refused step changes neither
            if not self.clock.warned:
                self.warn_step(h)
            self.clock.next_k = next_k
        self.v["y"][:] = plant.y.tolist()
        return True

    def model_state(self):
        return self.plant.get_state()

    def load_model_state(self, state) -> None:
        if not _finite_numbers(state):
            raise ValueError("plant state: every value must be a finite number")
        self.plant.set_state(state)

    def check_outputs(self) -> None:
        if self.v["y"] != self.plant.y.tolist():
            raise ValueError(f"outputs y = {self.v['y']} differ from the plant's state {self.plant.y.tolist()}")


def _finite_numbers(x) -> bool:
    """Whether every number in a JSON-like tree is finite (strings and None are allowed)."""
    if isinstance(x, dict):
        return all(_finite_numbers(v) for v in x.values())
    if isinstance(x, (list, tuple)):
        return all(_finite_numbers(v) for v in x)
    if isinstance(x, float):
        return math.isfinite(x)
    return True
