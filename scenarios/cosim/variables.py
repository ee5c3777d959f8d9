"""The variables of an FMI 2.0 or FMI 3.0 model description as scalars a scenario can name.

FMI 2.0 variables are scalars.  An FMI 3.0 variable may be an array (one
``<Dimension>`` per axis, its size fixed or given by a structural parameter);
its elements are serialised row-major and have no names of their own.  A
scenario names them the way FMI 2.0's structured naming convention names
vector elements, with 1-based indices:

``u``
    the whole variable: a scalar, or every element of an array in row-major
    order (``plant.inputs = ["u"]`` with ``u`` of size 2 drives ``u[1]``,
    ``u[2]`` from channels 1 and 2);
``u[2]``, ``A[1,3]``
    one element of an array (one index per dimension).

A variable whose own name has brackets (a scalar called ``x[1]`` of an FMU
with structured names) is found by that name first.

Pure functions of fmpy's ``ModelDescription``; nothing here loads a binary.
"""
from __future__ import annotations

import math
import re
from itertools import product

__all__ = ["is_fmi3", "shape", "size", "element_names", "display_name", "resolve", "expand", "start_values",
           "REAL_TYPES", "INT_TYPES", "kind", "value_problem", "flatten"]

#: FMI type names of floating-point variables (FMI 2.0 Real, FMI 3.0 Float32/Float64).
REAL_TYPES = ("Real", "Float32", "Float64")
#: FMI type names of integer variables (FMI 2.0 Integer/Enumeration and the FMI 3.0 integer types).
INT_TYPES = ("Integer", "Enumeration", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64")
_INDEX = re.compile(r"^(.+)\[\s*(\d+(?:\s*,\s*\d+)*)\s*\]$")


def is_fmi3(md) -> bool:
    """True for an FMI 3.x model description."""
    return str(md.fmiVersion).startswith("3.")


def shape(v) -> tuple:
    """The variable's shape: ``()`` for a scalar (fmpy sets ``shape`` on FMI 3.0 variables)."""
    return tuple(getattr(v, "shape", ()) or ())


def size(v) -> int:
    """Number of elements (1 for a scalar)."""
    return math.prod(shape(v))


def element_names(v) -> list:
    """``[v.name]`` for a scalar, ``name[i]`` / ``name[i,j]`` (1-based, row-major) for an array."""
    dims = shape(v)
    if not dims:
        return [v.name]
    return [f"{v.name}[{','.join(str(i + 1) for i in idx)}]" for idx in product(*(range(n) for n in dims))]


def display_name(v) -> str:
    """``u`` for a scalar, ``u[1..3]`` / ``A[1..2,1..2]`` for an array (for listings and messages)."""
    dims = shape(v)
    return v.name if not dims else f"{v.name}[{','.join(f'1..{n}' for n in dims)}]"


def resolve(variables: dict, name: str):
    """The variable and flat element index that ``name`` designates.

    Parameters
    ----------
    variables : dict
        ``{name: fmpy ModelVariable}`` of one model description.
    name : str
        ``x`` (a whole variable) or ``x[i]``, ``x[i,j]`` (an element, 1-based).

    Returns
    -------
    (ModelVariable, int or None) or None
        ``index`` is None for the whole variable, else the element's position
        in the row-major serialisation; None when nothing has that name or an
        index is out of range or has the wrong count.
    """
    v = variables.get(name)
    if v is not None:
        return v, None
    m = _INDEX.match(name)
    if m is None:
        return None
    v = variables.get(m.group(1))
    dims = shape(v) if v is not None else ()
    idx = [int(i) for i in m.group(2).split(",")]
    if not dims or len(idx) != len(dims) or not all(1 <= i <= n for i, n in zip(idx, dims)):
        return None
    flat = 0
    for i, n in zip(idx, dims):     # row-major: the last index varies fastest
        flat = flat * n + (i - 1)
    return v, flat


def expand(variables: dict, name: str) -> list:
    """The scalar names ``name`` stands for: itself, or every element of the array it names."""
    got = resolve(variables, name)
    if got is None:
        return []
    v, index = got
    return [name] if index is not None or not shape(v) else element_names(v)


def start_values(v) -> list:
    """The start value(s) of ``v`` as strings, one per element (``[]`` when it has none)."""
    if v.start is None:
        return []
    text = str(v.start)
    if v.type in ("String", "Binary") or not shape(v):
        return [text]
    return text.split()


def kind(typ: str) -> str:
    """``real``, ``int``, ``bool``, ``str`` or ``other`` (Binary, Clock): what a TOML value must be."""
    if typ in REAL_TYPES:
        return "real"
    if typ in INT_TYPES:
        return "int"
    return {"Boolean": "bool", "String": "str"}.get(typ, "other")


def flatten(value) -> list:
    """A TOML array (nested for a matrix) as its elements, row-major; a scalar as ``[value]``."""
    if isinstance(value, list):
        return [x for item in value for x in flatten(item)]
    return [value]


def value_problem(v, value, element: bool) -> str | None:
    """Why ``value`` cannot be set to ``v`` (or one element of it), or None when it can.

    A whole array takes a TOML array of its size (nested lists are read
    row-major); a scalar or an element takes one value of the variable's kind.
    """
    k = kind(v.type)
    if k == "other":
        return f"of type {v.type}; a scenario cannot give it a value"
    n = 1 if element else size(v)
    if not element and shape(v):
        if not isinstance(value, list) or len(flatten(value)) != n:
            return f"an array of {n} element(s) ({display_name(v)}); give an array of {n} values"
    elif isinstance(value, list):
        return f"of type {v.type}; give one value, not an array"
    for x in flatten(value):
        if not _of_kind(x, k):
            what = {"real": "finite number", "int": "whole number", "bool": "true or false", "str": "string"}[k]
            return f"of type {v.type}; give a {what}" + (" for each element" if n > 1 else "")
    return None


def _of_kind(x, k: str) -> bool:
    if isinstance(x, bool):
        return k == "bool"
    if k == "real":
        return isinstance(x, (int, float)) and math.isfinite(x)
    return isinstance(x, {"int": int, "bool": bool, "str": str}[k])
