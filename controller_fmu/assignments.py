"""``--set NAME=VALUE`` on the command line: parsing assignments (checked by whoever takes them).

``NAME`` is a setting or parameter name, optionally ``NAME[channel]`` (1-based) and
optionally prefixed ``controller.`` or ``plant.``; ``VALUE`` is read as a TOML value
(``0.1``, ``2000``, ``true``, ``inf``, ``[0, 0]``, ``"sigmoid"``), and a bare word that
is no TOML value as a string (``output=sigmoid``).  The names are checked by the
layer that takes them (``ControllerConfig`` for controller settings, a plant's
parameter dataclass for plant parameters), with the same messages as scenario files:
:func:`export_overrides` here for ``hyperstable export``, ``scenarios.scenario.settings`` for
``simulate`` and ``compare``.
"""
from __future__ import annotations

import re
import sys

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["parse_setting", "export_overrides"]

_NAME = re.compile(r"^(?:(controller|plant)\.)?([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")


def _value(raw: str):
    raw = raw.strip()
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw


def parse_setting(text: str) -> tuple:
    """``"controller.u_max[2]=10"`` -> ``("controller", "u_max", 2, 10)``; scope and index may be None.

    Raises
    ------
    ValueError
        When ``text`` is not ``NAME=VALUE`` or ``NAME`` is not a parameter name.
    """
    if "=" not in text:
        raise ValueError(f"--set {text!r}: expected NAME=VALUE (e.g. --set eta=0.1, --set u_max[2]=8)")
    name, raw = text.split("=", 1)
    m = _NAME.match(name.strip())
    if not m:
        raise ValueError(f"--set {text!r}: {name.strip()!r} is not a parameter name; allowed: NAME, "
                         f"NAME[channel], controller.NAME or plant.NAME")
    if not raw.strip():
        raise ValueError(f"--set {text!r}: the value is missing")
    scope, key, index = m.groups()
    return scope, key, None if index is None else int(index), _value(raw)


def export_overrides(items, what: str) -> dict:
    """``--set`` items of ``hyperstable export`` as ``{name: value}``.

    ``what`` is ``controller`` or ``plant``: the FMU being exported, whose names the
    items must be (a ``controller.``/``plant.`` prefix must agree).  A per-channel
    setting is given whole (one value for every channel, or a list of ``n``).

    Raises
    ------
    ValueError
        One line naming the item and what is allowed.
    """
    out: dict = {}
    for text in items or ():
        scope, key, index, value = parse_setting(text)
        if scope not in (None, what):
            raise ValueError(f"--set {text!r}: this exports a {what} FMU; allowed: its own {what} names")
        if index is not None:
            raise ValueError(f"--set {text!r}: give a per-channel setting whole on export "
                             f"({key}=VALUE for every channel or {key}=[v1, .., vn])")
        out[key] = value
    return out
