"""Every setting walked at, just inside and just outside both ends of its range, on both
backends (the controller FMU in fmpy).

The points come from the range table (``ControllerConfig``'s field metadata, which the C
table ``hs_config_fields`` equals, see test_native_controller_settings.py) and from the
sample periods every FMU accepts (``TS_RANGE``), not from a hand list.  Inside a range
``fmi2ExitInitializationMode`` is OK and a few steps give a finite ``u``; outside it is
fmi2Error with a message naming the variable, the value and the range.

A point inside the range that the relations between settings forbid whatever the other
settings (``b_min`` at its upper end needs ``b_max`` above it) is left out; the others set
what the relation needs (:func:`companions`).
"""
from __future__ import annotations

import math
from dataclasses import fields

import pytest

from controller_fmu.core import ControllerConfig
from controller_fmu.core.config import BOOL_FIELDS, PER_CHANNEL_FIELDS, _range_text, in_range
from controller_fmu.variables import TS_RANGE
from fault_support import ERROR, OK, Slave

INT32 = (-2 ** 31, 2 ** 31 - 1)       # an FMI 2.0 Integer
STEPS = 5


def _ends(lo, hi, lo_open, hi_open, integer):
    """Values at, just inside and just outside each end (``None``: unbounded there)."""
    pts = []
    for end, inward, is_open in ((lo, math.inf, lo_open), (hi, -math.inf, hi_open)):
        if end is None:
            pts += [1e300, math.inf] if inward < 0 else [-1e300, -math.inf]
            continue
        if integer:
            step = 1 if inward > 0 else -1
            pts += [end, end + step, end - step]
        else:
            pts += [end, math.nextafter(end, inward), math.nextafter(end, -inward)]
        del is_open                         # the table decides what is inside, not the walk
    return pts


def points():
    """``(variable, key, value)`` of every walk point of every controller setting but n."""
    out = []
    defaults = ControllerConfig.default(2)
    for f in fields(ControllerConfig):
        if f.name in ("n", "output") or f.name in BOOL_FIELDS:
            continue
        meta = ControllerConfig.describe(f.name)
        integer = f.name == "sign_b" or type(getattr(defaults, f.name)) is int
        var = f"{f.name}[1]" if f.name in PER_CHANNEL_FIELDS else f.name
        values = _ends(meta["low"], meta["high"], meta["low_open"], meta["high_open"], integer)
        if meta["off"] is not None:
            values.append(meta["off"])
        for v in dict.fromkeys(values):     # in order, once
            if integer and not (INT32[0] <= v <= INT32[1]):
                continue                    # not an FMI 2.0 Integer: no importer can set it
            out.append((var, f.name, int(v) if integer else float(v)))
    return out


def companions(key: str, v: float) -> dict:
    """The other settings a relation needs for ``key = v`` (channel 1 for per-channel ones)."""
    ch = {"b0": [1.0, 1.0], "u_min": [-5.0, -5.0], "u_max": [5.0, 5.0], "sign_b": [1, 1], "a0": [0.0, 0.0]}
    c: dict = {}
    if key == "k3_min":
        c["k3_max"] = math.inf
    elif key == "k3_max":
        c["k3_min"] = -math.inf
    elif key == "kp_min":
        c["kp_max"] = 1e9
    elif key == "kp_max":
        c["kp_min"] = -1e9
    elif key == "u_min":
        ch["u_max"][0] = 1e9
    elif key == "u_max":
        ch["u_min"][0] = -1e9
    elif key == "b_min":
        c["b_max"] = 1e6
        ch["b0"] = [min(max(1.0, v), 1e6)] * 2
    elif key == "b_max" and v > 0:          # (companions stay valid for outside points too)
        c["b_min"] = min(0.05, v / 2)
        ch["b0"] = [min(1.0, v)] * 2
    elif key == "b0":
        c["b_min"], c["b_max"] = min(0.05, abs(v)) or 0.05, 1e6
        ch["sign_b"][0] = -1 if v < 0 else 1
    elif key == "sign_b" and v == -1:
        ch["b0"][0] = -1.0
    elif key == "p0":
        c["p_max"] = 1e15
    elif key == "p_max" and v > 0:
        c["p0"] = min(100.0, v)
    elif key == "a0":
        c["a_max"] = 1e3
    elif key == "eta" and v == 0:
        c["rho"] = 0.0
    for k, pair in ch.items():
        if k != key:
            c.update({f"{k}[{i + 1}]": x for i, x in enumerate(pair)})
    return c


def _config_of(var: str, key: str, v, extra: dict) -> dict:
    """The ControllerConfig overrides of the FMU parameters ``{var: v, **extra}``."""
    params = {var: v, **extra}
    base = ControllerConfig.default(2)
    over: dict = {}
    for name, x in params.items():
        k, _, idx = name.partition("[")
        if idx:
            seq = list(over.get(k, getattr(base, k)))
            seq[int(idx[:-1]) - 1] = x
            over[k] = tuple(seq)
        else:
            over[k] = x
    return over


def _walk(slave, params: dict, Ts: float = 1.0) -> tuple[int, list]:
    """Initialise with ``params``; then (if OK) step; returns the exit status and the u seen."""
    slave.s.setupExperiment(startTime=0.0)
    slave.s.enterInitializationMode()
    for name, x in params.items():
        slave.set(name, x)
    st = slave.call("exitInitializationMode")
    us = []
    scale = min(1.0, params.get("input_max", 1.0))      # inputs the setting accepts
    if st == OK:
        for k in range(STEPS):
            slave.set_many(["r[1]", "r[2]", "y[1]", "y[2]"], [0.5 * scale, -0.3 * scale, 0.1 * k * scale, 0.0])
            assert slave.call("doStep", k * Ts, Ts) == OK, slave.messages()[-3:]
            us += slave.get("u[1]", "u[2]")
    return st, us


def _check(slave, label: str, value, rng: str, inside: bool, params: dict, Ts: float = 1.0) -> None:
    before = len(slave.log)
    st, us = _walk(slave, params, Ts)
    new = [m for s, _, m in slave.log[before:] if s >= ERROR]
    if inside:
        assert st == OK, (label, value, new)
        assert len(us) == 2 * STEPS and all(math.isfinite(u) for u in us), (label, value, us)
    else:
        want = f"{label} = {value!r} is out of range; allowed: {rng}"
        assert st == ERROR, (label, value)
        assert any(want in m for m in new), (want, new)
    assert slave.call("reset") == OK


POINTS = points()


def test_the_walk_covers_every_setting_and_both_ends():
    keys = {key for _, key, _ in POINTS}
    assert keys == {f.name for f in fields(ControllerConfig)} - {"n", "output"} - set(BOOL_FIELDS)
    assert len(POINTS) >= 6 * len(keys) - 20      # 6 a range; fewer only where int32 or off cut them


def test_every_setting_at_inside_and_outside_its_ends(backend, fault_fmus, tmp_path):
    slave = Slave(fault_fmus(backend, "controller"), workdir=tmp_path)
    skipped = []
    try:
        for var, key, v in POINTS:
            inside = in_range(v, ControllerConfig.describe(key))
            extra = companions(key, v)
            if inside:
                try:
                    ControllerConfig.default(2, **_config_of(var, key, v, extra))
                except ValueError as exc:            # a relation no other setting can meet
                    msg = str(exc)      # never the walked value's range: the table said inside
                    assert not (msg.startswith(f"{var} = ") and "is out of range" in msg), (var, v, exc)
                    skipped.append((var, v))
                    continue
            _check(slave, var, v, ControllerConfig.describe(key)["range"], inside, {**extra, var: v})
        lo, hi = TS_RANGE
        for Ts in (lo, math.nextafter(lo, 0), math.nextafter(lo, 1), hi, math.nextafter(hi, 0),
                   math.nextafter(hi, math.inf), 5e-324):
            _check(slave, "Ts", Ts, f"[{lo:g}, {hi:g}] seconds", lo <= Ts <= hi, {"Ts": Ts}, Ts)
    finally:
        slave.free()
    # only the ends a relation forbids (b_min at b_max's bound, sign_b = 0, b0 = 0, ...)
    assert len(skipped) <= 8, skipped


def test_the_range_texts_are_the_documented_ones():
    assert _range_text(ControllerConfig.describe("eta")) == "[1e-12, 10] (0: off)"
    assert _range_text(ControllerConfig.describe("k3_min")) == "(-0.5, 1) (-inf: off)"
    assert _range_text(ControllerConfig.describe("k3_max")) == "(-0.5, 1) (inf: off)"
    assert _range_text(ControllerConfig.describe("pole_max")) == "(0, inf] (inf: off)"


@pytest.mark.parametrize("overrides", [dict(eta=1e-300), dict(k3_min=-0.6), dict(k3_max=1.0), dict(eta=5e-324)])
def test_the_settings_the_issue_found_unsound_are_refused(overrides):
    with pytest.raises(ValueError, match="out of range"):
        ControllerConfig.default(2, **overrides)
