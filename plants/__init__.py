"""Plant models, each a plain model with its equations in its docstring.

``names()`` lists the registered plants and ``create(name, **params)`` builds one.
"""
from __future__ import annotations

from .base import Plant, PlantError, check_params
from .coupled3 import Coupled3Plant
from .narendra import NarendraPlant
from .paper import PaperPlant
from .quadruple_tank import QuadrupleTank
from .switching import SwitchingPlant

__all__ = ["Plant", "PlantError", "check_params", "names", "create", "get", "REGISTRY"]

REGISTRY: dict[str, type] = {
    "paper": PaperPlant,
    "narendra": NarendraPlant,
    "quadruple_tank": QuadrupleTank,
    "switching": SwitchingPlant,
    "coupled3": Coupled3Plant,
}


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
