"""The controller's settings, state arrays and signals, read from ``settings.toml``.

``settings.toml`` (beside this module) is the one declaration of every setting of the
controller, every array of its state and every signal it reports; its header says what
each key means and what is built from it.  This module reads and checks it and gives it
as plain records:

* :data:`SETTINGS`: one :class:`Setting` per setting, in the table's order (the order of
  ``ControllerConfig``'s fields after ``n`` and of the FMU's parameters);
* :data:`STATE`: one :class:`StateArray` per array of the state, in the C block's order;
* :data:`SIGNALS`: one :class:`Signal` per signal (``u`` first, then the diagnostics);
* :data:`STATE_VERSION`: the one version number of the state, Python's and C's;
* :data:`CONSTANTS`: ``{name: value}``, the fixed numbers of a mechanism that the reference,
  the core and the C step share (``HS_<NAME>`` in C).

It needs the standard library only (``tomllib``, or ``tomli`` before Python 3.11): the
native build (``controller_fmu/native/tables.py``) loads it by path while the package is
being installed, before numpy is.
"""
from __future__ import annotations

import ast
import math
import re
from dataclasses import dataclass
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:      # Python 3.10
    import tomli as tomllib

__all__ = ["Setting", "StateArray", "Signal", "SettingsTable", "TABLE_PATH", "load", "SETTINGS", "STATE",
           "SIGNALS", "STATE_VERSION", "CONSTANTS", "Constant", "TYPES", "in_range", "range_text",
           "markdown_table"]

TABLE_PATH = Path(__file__).resolve().with_name("settings.toml")

#: the types of a setting: int, float, bool, choice (an index into ``choices``), seed (63-bit)
TYPES = ("int", "float", "bool", "choice", "seed")
#: the names a state array's shape may use: channels, hidden units, network inputs, input delay
SHAPE_NAMES = ("n", "m", "L", "d")
_IDENT = re.compile(r"[a-z][a-z0-9_]*")
_KEY = re.compile(r"[A-Za-z][A-Za-z0-9_]*")


@dataclass(frozen=True)
class Setting:
    """One setting: see the header of ``settings.toml`` for the meaning of each field."""

    name: str
    type: str
    per_channel: bool
    default: object
    paper: object
    low: float | None
    high: float | None
    low_open: bool
    high_open: bool
    off: float | None
    unit: str
    decision: str
    description: str
    doc: str
    choices: tuple

    def meta(self) -> dict:
        """The field metadata of ``ControllerConfig`` (description, unit, range, off)."""
        return {"description": self.description, "unit": self.unit, "low": self.low, "high": self.high,
                "low_open": self.low_open, "high_open": self.high_open, "off": self.off,
                "decision": self.decision, "doc": self.doc}


@dataclass(frozen=True)
class StateArray:
    """One array of the controller's state: its key, shape (expressions), reset value."""

    key: str
    shape: tuple
    init: object
    decision: str
    description: str

    @property
    def per_channel(self) -> bool:
        """Whether it holds one value per channel (shape ``["n"]``)."""
        return self.shape == ("n",)

    def dims(self, n: int, m: int, L: int, d: int) -> tuple:
        """The shape for ``n`` channels, ``m`` hidden units, ``L`` inputs, input delay ``d``."""
        env = {"n": n, "m": m, "L": L, "d": d}
        return tuple(_evaluate(ast.parse(s, mode="eval").body, env) for s in self.shape)

    def c_count(self) -> str:
        """The number of elements as a C expression in ``n, m, L, d`` (``HS_IMAX`` for max)."""
        return " * ".join(f"({_c_expr(ast.parse(s, mode='eval').body)})" for s in self.shape)


@dataclass(frozen=True)
class Signal:
    """One signal of a sample: name, FMI type (Real, Integer or Boolean), description."""

    name: str
    type: str
    description: str


@dataclass(frozen=True)
class Constant:
    """One fixed number of a mechanism (not a setting): name, value, decision, description."""

    name: str
    value: object
    decision: str
    description: str


@dataclass(frozen=True)
class SettingsTable:
    """The whole declaration: settings, state arrays, signals, the state version, constants."""

    settings: tuple
    state: tuple
    signals: tuple
    state_version: int
    constants: tuple = ()


def _evaluate(node, env: dict) -> int:
    if isinstance(node, ast.Constant) and type(node.value) is int:
        return node.value
    if isinstance(node, ast.Name) and node.id in env:
        return env[node.id]
    if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Add, ast.Sub, ast.Mult)):
        a, b = _evaluate(node.left, env), _evaluate(node.right, env)
        return a + b if isinstance(node.op, ast.Add) else (a - b if isinstance(node.op, ast.Sub) else a * b)
    if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "max"
            and len(node.args) == 2 and not node.keywords):
        return max(_evaluate(node.args[0], env), _evaluate(node.args[1], env))
    raise ValueError(f"{ast.unparse(node)!r} is not allowed in a shape; allowed: whole numbers, "
                     f"{', '.join(SHAPE_NAMES)}, +, -, * and max(a, b)")


def _c_expr(node) -> str:
    if isinstance(node, ast.Constant):
        return str(node.value)
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.BinOp):
        op = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*"}[type(node.op)]
        return f"({_c_expr(node.left)} {op} {_c_expr(node.right)})"
    return f"HS_IMAX({_c_expr(node.args[0])}, {_c_expr(node.args[1])})"


def _number(entry: dict, key: str, where: str):
    v = entry.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{where}: {key} = {v!r} must be a number")
    return v


def range_text(m: dict) -> str:
    """The range of the metadata ``m`` (:meth:`Setting.meta`) as text, e.g. ``[1e-12, 10] (0: off)``."""
    lo, hi, off = m["low"], m["high"], m.get("off")
    left = "(" if m["low_open"] or lo is None else "["
    right = ")" if m["high_open"] else "]"
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    if hi is None:
        right = "]" if off == math.inf else ")"
    text = f"{left}{lo_s}, {hi_s}{right}"
    return text if off is None else f"{text} ({off:g}: off)"


def in_range(value: float, m: dict) -> bool:
    """Whether the number ``value`` is allowed by the range of the metadata ``m``."""
    off, lo, hi = m.get("off"), m["low"], m["high"]
    if off is not None and value == off:
        return True
    ok = math.isfinite(value)
    if ok and lo is not None:
        ok = value > lo if m["low_open"] else value >= lo
    if ok and hi is not None:
        ok = value < hi if m["high_open"] else value <= hi
    return ok


def _allowed(s: Setting, value) -> bool:
    if s.type == "bool":
        return isinstance(value, bool)
    if s.type == "choice":
        return value in s.choices
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    if s.type in ("int", "seed") and not (isinstance(value, int) or float(value).is_integer()):
        return False
    return in_range(value, s.meta())


def _setting(e: dict, k: int) -> Setting:
    name = e.get("name")
    where = f"settings.toml [[setting]] {k + 1} ({name!r})"
    if not isinstance(name, str) or not _IDENT.fullmatch(name):
        raise ValueError(f"{where}: name must be a lower-case identifier")
    typ, shape = e.get("type"), e.get("shape", "scalar")
    if typ not in TYPES:
        raise ValueError(f"{where}: type = {typ!r}; allowed: {', '.join(TYPES)}")
    if shape not in ("scalar", "channel"):
        raise ValueError(f"{where}: shape = {shape!r}; allowed: scalar, channel")
    text = {key: e.get(key, "") for key in ("unit", "decision", "description", "doc")}
    if not all(isinstance(v, str) for v in text.values()) or not text["description"]:
        raise ValueError(f"{where}: description (and unit, decision, doc) must be text; description is needed")
    s = Setting(name=name, type=typ, per_channel=shape == "channel", default=e.get("default"),
                paper=e.get("paper", e.get("default")), low=_number(e, "low", where),
                high=_number(e, "high", where), low_open=bool(e.get("low_open", False)),
                high_open=bool(e.get("high_open", False)), off=_number(e, "off", where),
                unit=text["unit"], decision=text["decision"], description=text["description"],
                doc=text["doc"] or text["description"], choices=tuple(e.get("choices", ())))
    for preset in ("default", "paper"):
        if not _allowed(s, getattr(s, preset)):
            raise ValueError(f"{where}: {preset} = {getattr(s, preset)!r} is not an allowed value of the setting")
    return s


def _state(e: dict, k: int, settings: dict) -> StateArray:
    key = e.get("key")
    where = f"settings.toml [[state]] {k + 1} ({key!r})"
    if not isinstance(key, str) or not _KEY.fullmatch(key):
        raise ValueError(f"{where}: key must be an identifier")
    shape = e.get("shape")
    if not isinstance(shape, list) or not shape or not all(isinstance(s, str) for s in shape):
        raise ValueError(f"{where}: shape must be a list of expressions")
    arr = StateArray(key=key, shape=tuple(shape), init=e.get("init"), decision=e.get("decision", ""),
                     description=e.get("description", ""))
    try:
        arr.dims(2, 3, 5, 2)
    except (SyntaxError, ValueError, KeyError, AttributeError) as exc:
        raise ValueError(f"{where}: {exc}") from None
    init = arr.init
    if init is not None and not arr.per_channel:
        raise ValueError(f"{where}: only an array of shape [\"n\"] has an init")
    if isinstance(init, str) and (init not in settings or settings[init].type != "float"):
        raise ValueError(f"{where}: init = {init!r} is not a float setting")
    if init is not None and not isinstance(init, (str, float, int)):
        raise ValueError(f"{where}: init = {init!r} must be a number or a setting's name")
    return arr


def load(path: Path = TABLE_PATH) -> SettingsTable:
    """Read and check the declaration at ``path``.

    Raises
    ------
    ValueError
        One line naming the entry and what is wrong: not TOML, an unknown type or
        shape, a duplicate name, a default or paper value outside its range, a shape
        expression beyond ``n, m, L, d, +, -, *, max``.
    """
    try:
        decl = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"settings.toml is not valid TOML: {exc}") from None
    settings = tuple(_setting(e, k) for k, e in enumerate(decl.get("setting", [])))
    by_name = {s.name: s for s in settings}
    state = tuple(_state(e, k, by_name) for k, e in enumerate(decl.get("state", [])))
    signals = tuple(Signal(e["name"], e["type"], e["description"]) for e in decl.get("signal", []))
    for what, names in (("setting", [s.name for s in settings]), ("state key", [a.key for a in state]),
                        ("signal", [g.name for g in signals])):
        dup = sorted({x for x in names if names.count(x) > 1})
        if dup:
            raise ValueError(f"settings.toml declares the {what} {dup[0]!r} twice")
    if "n" in by_name:
        raise ValueError("settings.toml: n (the number of channels) is structural, not a setting")
    if any(g.type not in ("Real", "Integer", "Boolean") for g in signals) or not signals or signals[0].name != "u":
        raise ValueError("settings.toml: the signals are Real, Integer or Boolean, u first")
    version = decl.get("state_version")
    if type(version) is not int or version < 1:
        raise ValueError(f"settings.toml: state_version = {version!r} must be a positive whole number")
    return SettingsTable(settings, state, signals, version, _constants(decl.get("constant", [])))


def _constants(entries: list) -> tuple:
    out = []
    for k, e in enumerate(entries):
        name, value = e.get("name"), e.get("value")
        if not isinstance(name, str) or not re.fullmatch(r"[A-Z][A-Z0-9_]*", name):
            raise ValueError(f"settings.toml: constant {k + 1} has the name {name!r}; allowed: upper case, "
                             f"a C identifier")
        if type(value) not in (int, float) or not math.isfinite(value):
            raise ValueError(f"settings.toml: constant {name} = {value!r}; allowed: a finite int or float")
        out.append(Constant(name, value, str(e.get("decision", "")), str(e.get("description", ""))))
    names = [c.name for c in out]
    dup = sorted({x for x in names if names.count(x) > 1})
    if dup:
        raise ValueError(f"settings.toml declares the constant {dup[0]!r} twice")
    return tuple(out)


def _value_text(s: Setting, v) -> str:
    if s.type == "bool":
        return "on" if v else "off"
    if isinstance(v, float):
        return "inf" if v == math.inf else ("-inf" if v == -math.inf else f"{v:g}")
    return str(v)


def markdown_table(settings: tuple) -> str:
    """The settings as a Markdown table (docs/algorithm.md's "Settings", between the markers
    ``<!-- settings-table -->`` and ``<!-- /settings-table -->``; tests/test_settings.py keeps
    it current)."""
    rows = ["| setting | per channel | default | paper | allowed | decision | description |",
            "|---|---|---|---|---|---|---|"]
    for s in settings:
        allowed = (range_text(s.meta()) if s.type in ("int", "float", "seed")
                   else ("true, false" if s.type == "bool" else ", ".join(s.choices)))
        paper = _value_text(s, s.paper) if s.paper != s.default else "="
        rows.append(f"| `{s.name}` | {'yes' if s.per_channel else ''} | {_value_text(s, s.default)} | {paper} | "
                    f"{allowed} | {s.decision} | {s.description} |")
    return "\n".join(rows)


_TABLE = load()
SETTINGS: tuple = _TABLE.settings
STATE: tuple = _TABLE.state
SIGNALS: tuple = _TABLE.signals
STATE_VERSION: int = _TABLE.state_version
CONSTANTS: dict = {c.name: c.value for c in _TABLE.constants}
