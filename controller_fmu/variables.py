"""One FMU scalar variable, as the interface tables declare it (no dependencies).

Shared by the interface tables (:mod:`controller_fmu.interface`), the runtimes inside
the python-backend FMUs (which read the table from their settings file) and the
native backend's builder.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Var", "TS_RANGE", "ts_error"]

#: the sample periods every FMU kind accepts, s (the native FMUs' HS_TS_MIN, HS_TS_MAX;
#: docs/algorithm.md, D16): from 1 ns, below which one step covers more instants than a
#: doStep may execute and t0 + k Ts stops telling them apart, to 1e9 s
TS_RANGE = (1e-9, 1e9)


def ts_error(Ts) -> str | None:
    """The one-line message for a sample period outside :data:`TS_RANGE`; None when allowed."""
    lo, hi = TS_RANGE
    if isinstance(Ts, bool) or not isinstance(Ts, (int, float)) or not lo <= Ts <= hi:
        return f"Ts = {Ts!r} is out of range; allowed: [{lo:g}, {hi:g}] seconds"
    return None


@dataclass(frozen=True)
class Var:
    """One FMU scalar variable.

    Attributes
    ----------
    name : str
        FMI name (``r[1]`` for channel 1 of ``r``).
    type : str
        ``Real``, ``Integer`` or ``Boolean``.
    causality : str
        ``input``, ``output`` or ``parameter``.
    variability : str
        ``continuous``, ``discrete``, ``fixed`` or ``tunable``.
    start : float | int | bool
        Start value (for outputs, the value before the first step).
    description : str
    unit : str
        Unit name, ``""`` when the quantity has no fixed unit.
    key : str
        Group the variable belongs to (``r``, ``lam1``, ``Ts``, ...).
    channel : int
        0-based channel, or -1 for scalars.
    low, high : float
        Allowed range (parameters), for docs and the project's validation.
    """

    name: str
    type: str
    causality: str
    variability: str
    start: object
    description: str
    unit: str = ""
    key: str = ""
    channel: int = -1
    low: float = -math.inf
    high: float = math.inf

    @property
    def initial(self) -> str | None:
        return "exact" if self.causality in ("output", "parameter") else None
