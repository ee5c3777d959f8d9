"""What every plant model provides, and the error a plant raises.

A plant is a plain model: its entry in ``plants/plants.toml`` (shape and
parameters, declared once for the Python and the native plants), the equations
in the module docstring, and a class with

* ``n_u``, ``n_y``: numbers of inputs and outputs;
* ``y``: the current output ``y(t)`` (a copy);
* ``step(u, dt=None)``: apply ``u(t)`` over one sample (discrete plants) or over
  ``dt`` seconds (continuous plants) and return the new output;
* ``reset()``, ``get_state()`` / ``set_state()`` (JSON-safe).

Inputs are bounded: ``|u| <= input_max`` (1e6 unless a plant says otherwise).
A larger finite input (1e300, say) would drive the state to values from which
no later input recovers it; ``step`` refuses it with ``ValueError`` and changes
nothing, as it does for a non-finite input.  A step whose output is not finite
raises ``PlantError`` and changes nothing either.

The generic FMU wrapper and the co-simulation master rely on nothing else.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

try:
    import tomllib
except ModuleNotFoundError:          # Python 3.10
    import tomli as tomllib

__all__ = ["PlantError", "Plant", "PlantParams", "param", "check_params", "check_whole", "odd_period",
           "DECLARATIONS_FILE", "declarations"]

#: The plants' shapes and parameters (also read by ``controller_fmu/native/build.py``).
DECLARATIONS_FILE = Path(__file__).with_name("plants.toml")


class PlantError(RuntimeError):
    """The plant left its domain of definition (a denominator reached zero, ...)."""


def param(default: float, description: str, unit: str = "", low: float | None = None,
          high: float | None = None):
    """A parameter field: its default, description, unit and inclusive range.

    ``low``/``high`` of ``None`` leave that side open; :func:`check_params`,
    the interface tables and the native plants read this metadata.
    """
    return field(default=default, metadata={"description": description, "unit": unit, "low": low, "high": high})


class PlantParams:
    """Base of the plants' parameter sets: every subclass is a frozen dataclass.

    Declare the fields with :func:`param` (or a plain default).
    """

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        dataclass(frozen=True)(cls)


@functools.lru_cache(maxsize=1)
def declarations() -> dict:
    """``plants/plants.toml``: per plant (in the registry's order) ``class``, ``params_class``,
    ``doc``, ``n_u``, ``n_y``, ``discrete`` and ``params`` (name -> ``default``, ``text`` and
    optionally ``unit``, ``low``, ``high``, in the fields' order)."""
    return tomllib.loads(DECLARATIONS_FILE.read_text(encoding="utf-8"))


def _params_class(entry: dict, module: str) -> type:
    """The frozen parameters dataclass a plants.toml entry declares, as if written in ``module``."""
    ns = {"__module__": module, "__qualname__": entry["params_class"], "__doc__": entry["doc"],
          "__annotations__": {name: float for name in entry["params"]}}
    for name, spec in entry["params"].items():
        ns[name] = param(spec["default"], spec["text"], spec.get("unit", ""), spec.get("low"), spec.get("high"))
    return type(entry["params_class"], (PlantParams,), ns)


def check_params(params) -> None:
    """Every field of a parameters dataclass must be a finite number in its range.

    Field metadata may hold ``low``/``high`` bounds (inclusive).

    Raises
    ------
    ValueError
        Naming the parameter, the value and the allowed range.
    """
    for f in fields(params):
        v = getattr(params, f.name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"{type(params).__name__}.{f.name} = {v!r}: must be a finite number")
        lo, hi = f.metadata.get("low"), f.metadata.get("high")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            lo_s = "-inf" if lo is None else f"{lo:g}"
            hi_s = "inf" if hi is None else f"{hi:g}"
            raise ValueError(f"{type(params).__name__}.{f.name} = {v!r} is out of range; "
                             f"allowed: [{lo_s}, {hi_s}]")


def check_whole(params, name: str, allowed: str) -> None:
    """A parameter that counts something (a seed, samples of delay) must be a whole number.

    Raises
    ------
    ValueError
        ``"<Params>.<name> = <value> is not a whole number; allowed: <allowed>"``.
    """
    v = getattr(params, name)
    if v != math.floor(v):
        raise ValueError(f"{type(params).__name__}.{name} = {v!r} is not a whole number; allowed: {allowed}")


def odd_period(k: int, period: float) -> bool:
    """Whether sample ``k`` lies in the second, fourth, ... stretch of ``period`` samples.

    ``floor(k / period)`` is odd: a switch that is off for ``period`` samples, then on
    for ``period``, and so on (the native plants compute the same with ``floor``).
    """
    return math.floor(k / period) % 2 == 1


class Plant:
    """Base class: holds the output history and the state plumbing.

    A subclass names its entry in ``plants/plants.toml``, e.g.
    ``class PaperPlant(Plant, table="paper"):``; the entry gives ``Params`` (the
    parameters dataclass, also bound in the plant's module under its declared name),
    ``n_u``, ``n_y`` and ``discrete``.  The keywords ``y_len``, ``u_len`` and
    ``input_max`` default to the values below; all stay readable as class
    attributes.  Subclasses implement ``_advance(p, u, dt) -> y`` (``p`` the
    parameters) and, if they have more state than the output history,
    ``_extra_state`` / ``_set_extra`` / ``_init_extra``.
    """

    n_u = 1
    n_y = 1
    discrete = True
    Params = None
    #: the plant's entry in plants/plants.toml
    table = None
    #: history lengths kept: outputs y(t), y(t-1), ...; inputs u(t-1), ...
    y_len = 2
    u_len = 1
    #: accepted range of the inputs, ``|u| <= input_max``
    input_max = 1e6
    _SHAPE = ("y_len", "u_len", "input_max")

    def __init_subclass__(cls, table=None, **shape):
        unknown = sorted(set(shape) - set(Plant._SHAPE))
        if unknown:
            raise TypeError(f"unknown keyword(s) of a Plant subclass: {', '.join(unknown)}; "
                            f"allowed: table, {', '.join(Plant._SHAPE)}")
        super().__init_subclass__()
        if table is not None:
            entry = declarations()[table]
            if entry["class"] != cls.__name__:
                raise TypeError(f"plants.toml [{table}] declares class {entry['class']!r}, not {cls.__name__!r}")
            cls.table, cls.n_u, cls.n_y, cls.discrete = table, entry["n_u"], entry["n_y"], entry["discrete"]
            cls.Params = _params_class(entry, cls.__module__)
        for name, value in shape.items():
            setattr(cls, name, value)

    def __init__(self, params=None, **kwargs):
        if params is None:
            names = {f.name for f in fields(self.Params)}
            unknown = sorted(set(kwargs) - names)
            if unknown:
                raise ValueError(f"unknown parameter(s) of {type(self).__name__}: "
                                 f"{', '.join(unknown)}; allowed: {', '.join(sorted(names))}")
            params = self.Params(**kwargs)
        check_params(params)
        self.params = params
        self.reset()

    def reset(self) -> None:
        """Back to the initial state (at rest, zero history)."""
        self._yh = np.zeros((self.y_len, self.n_y))
        self._uh = np.zeros((self.u_len, self.n_u))
        self._init_extra()
        self.k = 0

    def _init_extra(self) -> None:
        pass

    @property
    def y(self) -> np.ndarray:
        """Current output ``y(t)``."""
        return self._yh[0].copy()

    def step(self, u, dt: float | None = None) -> np.ndarray:
        """Apply ``u`` and advance; return the new output.

        Raises
        ------
        ValueError
            If ``u`` has the wrong length or is not finite.
        PlantError
            If the plant leaves its domain.
        """
        u = np.asarray(u, dtype=float)
        if u.shape != (self.n_u,):
            raise ValueError(f"u has shape {u.shape}; allowed: ({self.n_u},)")
        if not np.isfinite(u).all():
            i = int(np.flatnonzero(~np.isfinite(u))[0])
            raise ValueError(f"u[{i + 1}] = {float(u[i])!r} is not finite")
        if not (np.abs(u) <= self.input_max).all():
            i = int(np.flatnonzero(~(np.abs(u) <= self.input_max))[0])
            raise ValueError(f"u[{i + 1}] = {float(u[i])!r} is out of range; allowed: |u| <= {self.input_max:g}")
        extra = self._extra_state()
        y = np.asarray(self._advance(self.params, u, dt), dtype=float)
        if not np.isfinite(y).all():
            self._set_extra(extra)        # _advance may have moved the extra state: put it back
            raise PlantError(f"{type(self).__name__}: output became non-finite at sample "
                             f"{self.k + 1}: y = {y.tolist()}")
        self._yh = np.concatenate([y[None], self._yh[:-1]])
        self._uh = np.concatenate([u[None], self._uh[:-1]])
        self.k += 1
        return y.copy()

    def get_state(self) -> dict:
        """JSON-safe state."""
        return {"k": self.k, "yh": self._yh.tolist(), "uh": self._uh.tolist(),
                "extra": self._extra_state()}

    def set_state(self, state: dict) -> None:
        """Restore from :meth:`get_state`."""
        yh = np.array(state["yh"], dtype=float)
        uh = np.array(state["uh"], dtype=float)
        if yh.shape != self._yh.shape or uh.shape != self._uh.shape:
            raise ValueError("plant state has the wrong shape")
        self._set_extra(state.get("extra"))
        self._yh, self._uh, self.k = yh, uh, int(state["k"])

    def _extra_state(self):
        return None

    def _set_extra(self, extra) -> None:
        pass

    def _advance(self, p, u: np.ndarray, dt: float | None) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError
