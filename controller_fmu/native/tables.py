"""The C header of the controller's settings, state arrays and signals, from ``settings.toml``.

``controller_fmu/core/settings.toml`` declares every setting, state array and signal of
the controller once.  The C sources do not repeat it: they include the header
``src/hs_settings.h`` that :func:`write_settings_header` generates from it before every
native build (git-ignored, like the plants' ``hs_plant_table.h``).  It holds X-macros, so
that the C code spells out each use of the table once, for every entry:

``HS_CONTROLLER_STATE_VERSION``
    The one version number of the state (the Python state and the C block).
``HS_SETTINGS(X)``
    ``X(name, ctype, kind, per_channel, dflt, paper, lo, hi, lo_open, hi_open, has_off, off)``
    for every setting in the table's order (the order of ``ControllerConfig``'s fields after
    ``n`` and of the FMU's parameters): its C type (``int``, ``double`` or ``unsigned long
    long``), its kind (``HS_FIELD_*`` of ``hs_controller.h``; a choice is an index, kind
    ``HS_FIELD_OUTPUT``), whether it holds one value per channel, the default and paper
    presets' values and the allowed range (``-INFINITY`` / ``INFINITY`` where unbounded;
    ``has_off``, ``off``: the one value outside it that switches the setting off).
``HS_STATE_ARRAYS(X)``
    ``X(ENUM, key, count, init)`` for every array of the state in block order: the block's
    array ``A_<ENUM>``, its state key, its element count as a C expression in ``n, m, L, d``
    and, for a per-channel array, the C expression of channel ``i``'s value at reset (in
    terms of the settings ``c``).
``HS_SIGNALS(X)``
    ``X(ENUM, key, type)`` for every signal: ``HS_<ENUM>`` of ``hs_controller_value``, its
    name, ``REAL`` or ``BOOLEAN``.

This module uses the standard library only: ``setup.py`` loads the native build, and it
this module, by path before the package's dependencies are installed.
"""
from __future__ import annotations

import importlib.util
import math
import os
import sys
import tempfile
from pathlib import Path

__all__ = ["SETTINGS_HEADER", "SETTINGS_TOML", "settings_header", "write_settings_header", "write_if_changed",
           "load_table", "c_double"]

HERE = Path(__file__).resolve().parent
#: the declaration (in the package, so installed with it)
SETTINGS_TOML = HERE.parent / "core" / "settings.toml"
#: the header generated from it into the sources
SETTINGS_HEADER = "hs_settings.h"

_C_TYPES = {"int": "int", "bool": "int", "choice": "int", "float": "double", "seed": "unsigned long long"}
_KINDS = {"int": "HS_FIELD_INT", "float": "HS_FIELD_REAL", "bool": "HS_FIELD_BOOL", "choice": "HS_FIELD_OUTPUT",
          "seed": "HS_FIELD_SEED"}


def _settings_module():
    """``controller_fmu/core/settings.py``, imported by path (it needs the standard library only)."""
    name = "controller_fmu.core.settings"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location("_hyperstable_settings", HERE.parent / "core" / "settings.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod      # dataclasses look their module up while it is executed
    spec.loader.exec_module(mod)
    return mod


def load_table(path: Path = SETTINGS_TOML):
    """The checked declaration at ``path`` (a ``SettingsTable``; ``ValueError`` if it is wrong)."""
    return _settings_module().load(path)


def c_double(v) -> str:
    """The number ``v`` as a C double constant that reads back exactly (``INFINITY`` for inf)."""
    v = float(v)
    if math.isinf(v):
        return "INFINITY" if v > 0 else "-INFINITY"
    r = repr(v)
    return r if any(c in r for c in ".en") else r + ".0"


def _c_value(s, v) -> str:
    """One preset value of setting ``s`` as a C constant of its type."""
    if s.type == "bool":
        return "1" if v else "0"
    if s.type == "choice":
        return str(s.choices.index(v))
    if s.type == "seed":
        return f"{int(v)}ULL"
    if s.type == "int":
        return str(int(v))
    return c_double(v)


def _setting_row(s) -> str:
    if s.type == "bool":
        lo, hi = "0.0", "1.0"
    elif s.type == "choice":
        lo, hi = "0.0", c_double(len(s.choices) - 1)
    else:
        lo = "-INFINITY" if s.low is None else c_double(s.low)
        hi = "INFINITY" if s.high is None else c_double(s.high)
    has_off = s.off is not None
    return (f"X({s.name}, {_C_TYPES[s.type]}, {_KINDS[s.type]}, {int(s.per_channel)}, "
            f"{_c_value(s, s.default)}, {_c_value(s, s.paper)}, {lo}, {hi}, {int(s.low_open)}, "
            f"{int(s.high_open)}, {int(has_off)}, {c_double(s.off) if has_off else '0.0'})")


def _state_row(a, settings: dict) -> str:
    init = "0.0"
    if isinstance(a.init, str):
        init = f"c->{a.init}[i]" if settings[a.init].per_channel else f"c->{a.init}"
    elif a.init is not None:
        init = c_double(a.init)
    return f'X({a.key.upper()}, "{a.key}", {a.c_count()}, {init})'


def _macro(name: str, rows: list[str]) -> list[str]:
    return [f"#define {name}(X) \\", *[f"    {r} \\" for r in rows], ""]


def settings_header(table) -> str:
    """The text of ``hs_settings.h`` for the declaration ``table`` (:func:`load_table`)."""
    by_name = {s.name: s for s in table.settings}
    head = ["/* hs_settings.h -- GENERATED by controller_fmu/native/tables.py from",
            " * controller_fmu/core/settings.toml; do not edit (edit settings.toml).  X-macros of the",
            " * controller's settings, state arrays and signals: see tables.py for their arguments. */",
            "#ifndef HS_SETTINGS_H", "#define HS_SETTINGS_H", "",
            f"#define HS_CONTROLLER_STATE_VERSION {table.state_version}u", "",
            "#define HS_IMAX(a, b) ((a) > (b) ? (a) : (b))", "",
            "/* X(name, ctype, kind, per_channel, dflt, paper, lo, hi, lo_open, hi_open, has_off, off) */"]
    body = _macro("HS_SETTINGS", [_setting_row(s) for s in table.settings])
    body += [f"#define HS_SETTING_COUNT {len(table.settings)}", "",
             "/* X(ENUM, key, count in n, m, L, d, init of channel i) */"]
    body += _macro("HS_STATE_ARRAYS", [_state_row(a, by_name) for a in table.state])
    body += [f"#define HS_STATE_ARRAY_COUNT {len(table.state)}", "", "/* X(ENUM, key, type) */"]
    body += _macro("HS_SIGNALS", [f'X({g.name.upper()}, "{g.name}", {g.type.upper()})' for g in table.signals])
    body += [f"#define HS_SIGNAL_COUNT {len(table.signals)}", "", "/* the constants of the mechanisms */"]
    body += [f"#define HS_{k.name} {k.value if type(k.value) is int else c_double(k.value)}"
             f"  /* {k.decision}: {k.description.replace('*/', '* /')} */" for k in table.constants]
    body += ["", "#endif /* HS_SETTINGS_H */", ""]
    return "\n".join(head + body)


def write_if_changed(out: Path, text: str) -> Path:
    """Write ``text`` to ``out`` unless it already holds it, atomically (a reader never sees
    half a file: it is staged beside ``out`` and renamed).  ``OSError`` if it cannot."""
    out = Path(out)
    if not out.is_file() or out.read_text(encoding="utf-8") != text:
        fd, staging = tempfile.mkstemp(dir=out.parent, prefix=out.name + ".", suffix=".tmp")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(text)
            os.replace(staging, out)
        except BaseException:
            Path(staging).unlink(missing_ok=True)
            raise
    return out


def write_settings_header(src_dir: Path, toml_path: Path = SETTINGS_TOML) -> Path:
    """Write ``src_dir/hs_settings.h`` from ``toml_path`` (:func:`write_if_changed`).

    Raises
    ------
    ValueError
        One line: the declaration cannot be read or is wrong, or the header cannot be written.
    """
    out = Path(src_dir) / SETTINGS_HEADER
    try:
        text = settings_header(load_table(toml_path))
    except OSError as exc:
        raise ValueError(f"cannot read the controller's settings {toml_path}: {exc.strerror}") from None
    try:
        return write_if_changed(out, text)
    except OSError as exc:
        raise ValueError(f"cannot write the settings header {out}: {exc.strerror}") from None


if __name__ == "__main__":
    print(write_settings_header(HERE / "src"))
