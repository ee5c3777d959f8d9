"""Every setting of the hyperstable controller, validated at construction.

The settings follow ``docs/algorithm.md`` (the project's account of the algorithm).  Two
presets make the choice of safeguards visible:

``ControllerConfig.paper(n)``
    The paper's section-5 numbers with the minimum of safeguards that lets the
    algorithm run at all: projection of ``a_hat``/``b_hat`` (without it ``b_hat``
    crosses zero within ten samples and the gain explodes), a bounded
    covariance, and limits far outside the working range.  The network output is
    the paper's plain sigmoid.

``ControllerConfig.default(n)``
    The tuned default, one set of numbers for every plant (chosen on five
    plants of different kinds, none tuned alone): forgetting 0.99; SPR margin
    ``delta = 1``, which makes the proportional term the one-step dead-beat gain
    ``|a_hat| / b_hat``; adaptation rates fifty times the paper's with the
    *normalised* adaptive law (steps divided by ``1 + |phi|^2``, so that large
    signals cannot drive the gains away: without it the Narendra benchmark
    falls into a limit cycle at the output limits, and the quadruple tank
    sits at three times the floor), ``lam4`` 1500 times the paper's (so
    that ``k4`` reaches ``-1/b`` and the network's estimate is used); projection
    of ``k1``/``k4`` onto their known signs and of ``k3`` into the range where the
    control law's own recursion in ``u`` is stable; 16 hidden units learning at
    ``eta = 0.15``, a bipolar network output bounded by ``f_max = 1``; output limits
    of +-5 with anti-windup; gains bounded by 100 and ``k1``, ``k4`` by ``1.5 / |b_hat|``
    (their ideal values are ``+-1/b``); the proportional gain kept stabilising
    (``|a_hat - b_hat kp| <= 0.5``).  Checked beyond the scenarios on first- and
    second-order, unstable, oscillatory (``a < 0``), high-gain (``b = 5``) and noisy
    plants; plants with more than one sample of input delay are outside the
    model (``d = 1``) and end in a limit cycle at the output limits.

Every setting is declared once, in ``settings.toml`` (name, type, shape, range,
default, paper value, unit, the decision it belongs to, its description);
:class:`ControllerConfig` is built from that table, its fields in the table's order.
Each setting beyond the paper's is a design decision of ``docs/algorithm.md``
(the section "Design decisions"), where the failure it prevents is stated once.
"""
from __future__ import annotations

import math
from dataclasses import asdict, field, fields, make_dataclass, replace
from typing import Any

import numpy as np

from .settings import SETTINGS, in_range, range_text

__all__ = ["ControllerConfig", "in_range", "PER_CHANNEL_FIELDS", "OUTPUT_KINDS", "OUTPUT_CODES", "BOOL_FIELDS",
           "PRESETS"]

_BY_NAME = {s.name: s for s in SETTINGS}

#: Network output kinds: ``bipolar`` is ``f_max (2 sigma - 1)``, ``sigmoid`` the
#: paper's ``f_max sigma`` in ``(0, f_max)``, ``linear`` an unbounded unit whose
#: value is clipped to ``[-f_max, f_max]`` where it is used.
OUTPUT_KINDS = _BY_NAME["output"].choices

#: Integer codes of the output kinds (their index), for the FMU parameter ``output``.
OUTPUT_CODES = {kind: code for code, kind in enumerate(OUTPUT_KINDS)}

#: Settings that hold one value per channel (tuples of length ``n``).
PER_CHANNEL_FIELDS = tuple(s.name for s in SETTINGS if s.per_channel)

#: The on/off settings (Boolean FMU parameters).
BOOL_FIELDS = tuple(s.name for s in SETTINGS if s.type == "bool")

PRESETS = ("default", "paper")

#: ``n``, the number of channels: structural (fixed by an export), so not in the table
_N_META = {"description": "number of channels", "unit": "", "low": 1, "high": 64, "low_open": False,
           "high_open": False, "off": None, "decision": "", "doc": "Number of channels (plant inputs = plant outputs)."}

_range_text = range_text   # the name the tests and the FMU checks use


def _kind(name: str) -> type:
    """The Python type of one value of setting ``name``."""
    return float if _BY_NAME[name].type == "float" else (bool if _BY_NAME[name].type == "bool" else
                                                        (str if _BY_NAME[name].type == "choice" else int))


def _docstring() -> str:
    """The class docstring, its parameters from the table."""
    lines = ["Settings of :class:`~controller_fmu.core.controller.HyperstableController`.", "",
             "Built from ``settings.toml`` (one field per ``[[setting]]``, in its order, after ``n``);",
             "each parameter below is that table's ``doc`` with its range and decision.", "",
             "Parameters", "----------", "n : int", "    " + _N_META["doc"]]
    for s in SETTINGS:
        typ = {"float": "float", "int": "int", "bool": "bool", "choice": "str", "seed": "int"}[s.type]
        typ = f"tuple of {typ}" if s.per_channel else typ
        rng = f" Allowed: {range_text(s.meta())}." if s.type in ("int", "float", "seed") else ""
        dec = f" ({s.decision})" if s.decision else ""
        lines += [f"{s.name} : {typ}", f"    {s.doc}{rng}{dec}"]
    lines += ["", "Raises", "------", "ValueError",
              "    Naming the field, the value and the allowed range, for any bad setting.", "",
              "References", "----------", ".. [1] ``docs/algorithm.md`` of this project.",
              ".. [2] P. A. Ioannou, J. Sun, *Robust Adaptive Control*, Prentice Hall, 1996."]
    return "\n".join(lines)


class _ConfigMethods:
    """The presets, the validation and the helpers of :class:`ControllerConfig` (its fields
    come from the table)."""

    # ------------------------------------------------------------------ presets
    @classmethod
    def default(cls, n: int = 2, **overrides: Any) -> "ControllerConfig":
        """The tuned default preset for ``n`` channels (see the module docstring).

        Per-channel settings given as one number apply to every channel.
        """
        return cls(n=n, **overrides)

    @classmethod
    def paper(cls, n: int = 2, **overrides: Any) -> "ControllerConfig":
        """The paper's section-5 numbers plus the minimum of safeguards (the table's ``paper``)."""
        values = {s.name: s.paper for s in SETTINGS if s.paper != s.default}
        values.update(overrides)
        return cls(n=n, **values)

    @classmethod
    def preset(cls, name: str, n: int = 2, **overrides: Any) -> "ControllerConfig":
        """The preset called ``name`` (``"default"`` or ``"paper"``)."""
        if name not in PRESETS:
            raise ValueError(f"preset = {name!r} is unknown; allowed: {', '.join(PRESETS)}")
        unknown = sorted(set(overrides) - {f.name for f in fields(cls)} | ({"n"} & set(overrides)))
        if unknown:
            raise ValueError(f"unknown controller setting(s): {', '.join(unknown)}; allowed: "
                             f"{', '.join(f.name for f in fields(cls) if f.name != 'n')}")
        return getattr(cls, name)(n, **overrides)

    # --------------------------------------------------------------- validation
    def __post_init__(self) -> None:
        self._check_scalar("n", int)
        n = self.n
        for f in fields(self):
            name = f.name
            if name == "n":
                continue
            value = getattr(self, name)
            if name in PER_CHANNEL_FIELDS:
                if isinstance(value, (int, float)) and not isinstance(value, bool):
                    value = (value,) * n
                if isinstance(value, list):
                    value = tuple(value)
                if not isinstance(value, tuple) or len(value) != n:
                    raise ValueError(
                        f"{name} = {value!r}: needs one value per channel "
                        f"(a sequence of length n = {n})")
                kind = int if _BY_NAME[name].type == "int" else float
                value = tuple(self._coerce(f"{name}[{i + 1}]", v, kind, f.metadata)
                              for i, v in enumerate(value))
                object.__setattr__(self, name, value)
            elif _BY_NAME[name].type == "choice":
                if value not in _BY_NAME[name].choices:
                    raise ValueError(f"{name} = {value!r}: allowed: {', '.join(_BY_NAME[name].choices)}")
            elif _BY_NAME[name].type == "bool":
                if not isinstance(value, (bool, int)) or value not in (0, 1):
                    raise ValueError(f"{name} = {value!r}: allowed: true or false")
                object.__setattr__(self, name, bool(value))
            else:
                self._check_scalar(name, _kind(name))
        self._check_relations()

    def _check_scalar(self, name: str, kind: type) -> None:
        f = next(f for f in fields(self) if f.name == name)
        value = self._coerce(name, getattr(self, name), kind, f.metadata)
        object.__setattr__(self, name, value)

    @staticmethod
    def _coerce(label: str, value: Any, kind: type, meta: Any) -> Any:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            try:
                if isinstance(value, np.generic) and not isinstance(value, np.bool_):  # numpy scalars are welcome
                    value = value.item()
                else:
                    raise TypeError
            except TypeError:
                raise ValueError(f"{label} = {value!r}: must be a {kind.__name__} "
                                 f"in {_range_text(meta)}") from None
        if kind is int:
            if isinstance(value, float) and not value.is_integer():
                raise ValueError(f"{label} = {value!r}: must be a whole number "
                                 f"in {_range_text(meta)}")
            if isinstance(value, float) and not math.isfinite(value):
                raise ValueError(f"{label} = {value!r}: must be a whole number "
                                 f"in {_range_text(meta)}")
            value = int(value)
        else:
            value = float(value)
        if not in_range(value, meta):
            raise ValueError(f"{label} = {value!r} is out of range; allowed: {_range_text(meta)}")
        return value

    def _check_relations(self) -> None:
        if self.b_min >= self.b_max:
            raise ValueError(f"b_min = {self.b_min!r} must be below b_max = {self.b_max!r}")
        if self.rho > 0 and self.eta == 0:
            raise ValueError(f"rho = {self.rho!r} needs eta > 0: the thresholds learn with the weights "
                             f"(set both to 0 to freeze the network)")
        if self.k3_min > self.k3_max:
            raise ValueError(f"k3_min = {self.k3_min!r} must not exceed k3_max = {self.k3_max!r}")
        if self.kp_min > self.kp_max:
            raise ValueError(f"kp_min = {self.kp_min!r} must not exceed kp_max = {self.kp_max!r}")
        for i in range(self.n):
            if self.sign_b[i] not in (-1, 1):
                raise ValueError(f"sign_b[{i + 1}] = {self.sign_b[i]!r}; allowed: -1 or 1")
            if self.u_min[i] >= self.u_max[i]:
                raise ValueError(f"u_min[{i + 1}] = {self.u_min[i]!r} must be below "
                                 f"u_max[{i + 1}] = {self.u_max[i]!r}")
            if abs(self.a0[i]) > self.a_max:
                raise ValueError(f"a0[{i + 1}] = {self.a0[i]!r} is outside the projection "
                                 f"range; allowed: [{-self.a_max:g}, {self.a_max:g}] (a_max)")
            sb = self.sign_b[i] * self.b0[i]
            if not self.b_min <= sb <= self.b_max:
                lo, hi = sorted((self.sign_b[i] * self.b_min, self.sign_b[i] * self.b_max))
                raise ValueError(f"b0[{i + 1}] = {self.b0[i]!r} is outside the projection "
                                 f"range; allowed: [{lo:g}, {hi:g}] (b_min, b_max, sign_b)")
        if self.p0 > self.p_max:
            raise ValueError(f"p0 = {self.p0!r} must not exceed p_max = {self.p_max!r}")

    # ---------------------------------------------------------------- helpers
    @property
    def inputs(self) -> int:
        """Length ``L`` of the network input vector."""
        return self.n * (self.y_lags + self.u_lags)

    def replace(self, **changes: Any) -> "ControllerConfig":
        """A validated copy with ``changes`` applied."""
        return replace(self, **changes)

    def to_dict(self) -> dict:
        """Plain JSON-safe dict (tuples as lists)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict) -> "ControllerConfig":
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError``."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown controller setting(s): {', '.join(unknown)}; "
                             f"allowed: {', '.join(sorted(known))}")
        return cls(**data)

    @classmethod
    def describe(cls, name: str) -> dict:
        """Description, unit and range of the setting ``name``."""
        f = next((f for f in fields(cls) if f.name == name), None)
        if f is None:
            raise ValueError(f"unknown controller setting {name!r}")
        m = dict(f.metadata)
        m["range"] = _range_text(m) if m.get("low") is not None or m.get("high") is not None else ""
        return m



ControllerConfig = make_dataclass(
    "ControllerConfig",
    [("n", int, field(default=2, metadata=_N_META))]
    + [(s.name, tuple if s.per_channel else _kind(s.name), field(default=s.default, metadata=s.meta()))
       for s in SETTINGS],
    bases=(_ConfigMethods,), frozen=True, namespace={"__doc__": _docstring()})
ControllerConfig.__module__ = __name__      # pickles (Dask sweeps) find it here
