"""What every plant model provides, and the error a plant raises.

A plant is a plain model: a parameters class (a :class:`PlantParams`, declared
with :func:`param`), the equations in the module docstring, and a class with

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

import math
from dataclasses import dataclass, field, fields

import numpy as np

__all__ = ["PlantError", "Plant", "PlantParams", "param", "check_params"]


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


class Plant:
    """Base class: holds the output history and the state plumbing.

    Subclasses declare their parameters and shape as class keywords, e.g.
    ``class NarendraPlant(Plant, params=NarendraParams):`` or
    ``class PaperPlant(Plant, params=PaperPlantParams, n_u=2, n_y=2):``; the
    keywords ``n_u``, ``n_y``, ``discrete``, ``y_len``, ``u_len`` and ``input_max``
    default to the values below and stay readable as class attributes
    (``Params`` holds ``params``).  They implement ``_advance(p, u, dt) -> y``
    (``p`` the parameters) and, if they have more state than the output
    history, ``_extra_state`` / ``_set_extra`` / ``_init_extra``.
    """

    n_u = 1
    n_y = 1
    discrete = True
    Params = None
    #: history lengths kept: outputs y(t), y(t-1), ...; inputs u(t-1), ...
    y_len = 2
    u_len = 1
    #: accepted range of the inputs, ``|u| <= input_max``
    input_max = 1e6
    _SHAPE = ("n_u", "n_y", "discrete", "y_len", "u_len", "input_max")

    def __init_subclass__(cls, params=None, **shape):
        unknown = sorted(set(shape) - set(Plant._SHAPE))
        if unknown:
            raise TypeError(f"unknown keyword(s) of a Plant subclass: {', '.join(unknown)}; "
                            f"allowed: params, {', '.join(Plant._SHAPE)}")
        super().__init_subclass__()
        if params is not None:
            cls.Params = params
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
