"""Plant models, each a plain model with its equations in its docstring.

``names()`` lists the registered plants and ``create(name, **params)`` builds one.
The registry holds the five plants of the scenarios (:data:`CORE`) and the zoo of
issues 14 and 21 (:data:`ZOO`): plants beyond the paper's, chosen to break the
controller (higher-order dynamics, input coupling, static nonlinearities,
instability, time variation, noise, physical units, unreachable set-points; and
those outside the paper's assumptions: dead times, zeros outside the unit circle,
an ill-conditioned 3x3 plant, an integrator, load steps, jumping gains).
"""
from __future__ import annotations

from .base import Plant, PlantError, check_params, declarations
from .coupled3 import Coupled3Plant
from .dead_time import DeadTimePlant
from .drifting_gain import DriftingGainPlant
from .gain_jumps import GainJumpsPlant
from .heater import HeaterPlant
from .input_coupled import InputCoupledPlant
from .integrating import IntegratingPlant
from .inverse_response import InverseResponsePlant
from .lead_zero import LeadZeroPlant
from .load_step import LoadStepPlant
from .narendra import NarendraPlant
from .noisy import NoisyPlant
from .nonmonotone import NonMonotonePlant
from .paper import PaperPlant
from .quadruple_tank import QuadrupleTank
from .real_poles import RealPolesPlant
from .resonant import ResonantPlant
from .switching import SwitchingPlant
from .tanh_actuator import TanhActuatorPlant
from .three_lags import ThreeLagsPlant
from .unstable1 import Unstable1Plant
from .unstable2 import Unstable2Plant
from .weak_actuator import WeakActuatorPlant
from .zones3 import Zones3Plant

__all__ = ["Plant", "PlantError", "check_params", "names", "create", "get", "REGISTRY", "CORE", "ZOO"]

_CLASSES = {cls.table: cls for cls in (
    Coupled3Plant, DeadTimePlant, DriftingGainPlant, GainJumpsPlant, HeaterPlant, InputCoupledPlant,
    IntegratingPlant, InverseResponsePlant, LeadZeroPlant, LoadStepPlant, NarendraPlant, NoisyPlant,
    NonMonotonePlant, PaperPlant, QuadrupleTank, RealPolesPlant, ResonantPlant, SwitchingPlant, TanhActuatorPlant,
    ThreeLagsPlant, Unstable1Plant, Unstable2Plant, WeakActuatorPlant, Zones3Plant)}

#: Every plant, in the order of plants/plants.toml (the native registry's order too).
REGISTRY: dict[str, type] = {name: _CLASSES[name] for name in declarations()}

#: The plants of the shipped scenarios.
CORE: dict[str, type] = {n: c for n, c in REGISTRY.items() if not declarations()[n].get("zoo", False)}

#: The plant zoo of issue 14 (``hyperstable zoo``; ``zoo = true`` in plants.toml).
ZOO: dict[str, type] = {n: c for n, c in REGISTRY.items() if declarations()[n].get("zoo", False)}


def names() -> list[str]:
    """Names of the registered plants, sorted."""
    return sorted(REGISTRY)


def get(name: str) -> type:
    """The plant class registered as ``name``."""
    if name not in REGISTRY:
        raise ValueError(f"plant = {name!r} is unknown; allowed: {', '.join(names())}")
    return REGISTRY[name]


def create(name: str, **params) -> Plant:
    """A new plant ``name`` with parameters ``params`` (the rest default)."""
    return get(name)(**params)
