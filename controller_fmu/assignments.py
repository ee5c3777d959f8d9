"""``--set NAME=VALUE`` on the command line: parsing and checking assignments.

A value is read as a TOML value (``0.1``, ``3``, ``true``, ``[0.4, 0.5]``), and a bare
word as a string; the names are then checked by whoever takes them
(``ControllerConfig`` for controller settings, a plant's parameter dataclass for
plant parameters), with the same messages as in scenario files.
"""
from __future__ import annotations

import sys

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["parse_assignments"]


def parse_assignments(items) -> dict:
    """``["eta=0.1", "lam1=[0.4, 0.5]"]`` as ``{"eta": 0.1, "lam1": [0.4, 0.5]}``.

    Raises
    ------
    ValueError
        For an item without ``=``, an empty name, or a value that is not a TOML
        value nor a bare word; the message names the item and what is allowed.
    """
    out: dict = {}
    for item in items or ():
        name, sep, text = item.partition("=")
        name, text = name.strip(), text.strip()
        if not sep or not name.isidentifier():
            raise ValueError(f"--set {item!r}: allowed: NAME=VALUE with NAME a setting or parameter name")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            if not text.replace("-", "_").isidentifier():
                raise ValueError(f"--set {item!r}: the value {text!r} is not a number, true/false, a list "
                                 f"[a, b, ...] or a word") from None
            value = text
        out[name] = value
    return out
