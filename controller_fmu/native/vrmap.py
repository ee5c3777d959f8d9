"""The value-reference layout of every native FMU kind, generated for the C layer.

The interface tables of :mod:`controller_fmu.interface` are the one declaration of
what each FMU's variables are (value reference = index in the table).  This module
folds each table into *groups* -- runs of variables of one key: ``r[1] .. r[n]``, a
scalar such as ``adapt`` or ``Ts`` -- and writes them as the C header
``src/hs_vr_layout.h`` (git-ignored; the native build writes it before compiling, as
it writes ``hs_plant_table.h``).  The C layer (``src/hs_vr_map.c``) then assigns each
variable of the description file its role by position, and refuses a description
whose variable list is not exactly this layout.

A group is ``{key, type, causality, count, role, index}``:

* ``count`` is how many variables the group has as a function of the FMU: one
  (``HS_COUNT_ONE``), one per channel (``HS_COUNT_N``, the description's ``n``), one
  per plant output (``HS_COUNT_NY``), one per plant parameter (``HS_COUNT_PARAMS``,
  named by the plant table), one per pass-through output (``HS_COUNT_SOURCE``);
* ``role`` says what the C model does with the variable (``HS_R_*`` of
  ``src/hs_model.h``);
* ``index`` is the controller setting's index in ``hs_config_fields`` (the
  settings in ``ControllerConfig``'s field order, ``n`` left out), the signal code
  ``HS_<KEY>`` of an output of the controller (``u`` and the diagnostics), or the
  PI parameter's index (``kp``, ``ki``, ``u_min``, ``u_max``).

The layout is found by building each table at two channel counts and comparing them:
a key whose run grows with ``n`` is per channel, one that stays a single variable
without a channel is a scalar; anything else is refused (:class:`LayoutError`).

Run ``python -m controller_fmu.native.vrmap [SRC_DIR]`` to (re)write the header.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, fields
from pathlib import Path

import plants
from controller_fmu import interface
from controller_fmu.core import DIAGNOSTIC_NAMES, ControllerConfig
from controller_fmu.native.tables import write_if_changed

__all__ = ["LAYOUT_HEADER", "LayoutError", "Group", "layouts", "layout_header", "write_layout_header", "main"]

LAYOUT_HEADER = "hs_vr_layout.h"
KINDS = ("controller", "plant", "pi", "reference", "passthrough")
#: the PI's parameters, in the order of ``hs_pi_init``'s gain arrays
PI_GAINS = ("kp", "ki", "u_min", "u_max")
_C_TYPE = {"Real": "HS_T_REAL", "Integer": "HS_T_INTEGER", "Boolean": "HS_T_BOOLEAN"}
_C_CAUSALITY = {"input": "HS_C_INPUT", "output": "HS_C_OUTPUT", "parameter": "HS_C_PARAMETER"}


class LayoutError(ValueError):
    """An interface table does not fold into a layout the C layer can check by position."""


@dataclass(frozen=True)
class Group:
    """A run of variables of one key; ``key`` None when the names are not fixed."""

    key: str | None
    type: str
    causality: str
    count: str           # HS_COUNT_*
    role: str            # HS_R_*
    index: str = "0"     # a C expression


def _runs(table) -> list[tuple[str, str, str, list[int]]]:
    """``[(key, type, causality, [channel, ...]), ...]``: consecutive variables of one key."""
    runs: list[tuple[str, str, str, list[int]]] = []
    for v in table:
        if runs and runs[-1][0] == v.key and runs[-1][1:3] == (v.type, v.causality) and v.channel >= 0:
            runs[-1][3].append(v.channel)
        else:
            runs.append((v.key, v.type, v.causality, [v.channel]))
    return runs


def _fold(kind: str, small, large, n_small: int, n_large: int) -> list[tuple[str, str, str, str]]:
    """``[(key, type, causality, count), ...]`` of a table built for ``n_small`` and ``n_large``
    channels: a run of ``n`` channels 0, 1, ... is ``HS_COUNT_N``, a lone scalar ``HS_COUNT_ONE``."""
    a, b = _runs(small), _runs(large)
    if [r[:3] for r in a] != [r[:3] for r in b]:
        raise LayoutError(f"the {kind} interface has other variables at n = {n_small} and n = {n_large}")
    out = []
    for (key, typ, caus, ch_a), (_, _, _, ch_b) in zip(a, b):
        if ch_a == [-1] and ch_b == [-1]:
            out.append((key, typ, caus, "HS_COUNT_ONE"))
        elif ch_a == list(range(n_small)) and ch_b == list(range(n_large)):
            out.append((key, typ, caus, "HS_COUNT_N"))
        else:
            raise LayoutError(f"the {kind} interface's variables {key} are neither a scalar nor one per channel")
    return out


def _controller() -> list[Group]:
    settings = [f.name for f in fields(ControllerConfig) if f.name != "n"]
    fixed = {"r": "HS_R_IN_R", "y": "HS_R_IN_Y", "adapt": "HS_R_ADAPT", "Ts": "HS_R_TS"}
    signals = ("u",) + DIAGNOSTIC_NAMES
    out = []
    tables = [interface.controller_interface(ControllerConfig.default(n)) for n in (1, 2)]
    for key, typ, caus, count in _fold("controller", *tables, 1, 2):
        if key in fixed:
            out.append(Group(key, typ, caus, count, fixed[key]))
        elif key in signals and caus == "output":
            out.append(Group(key, typ, caus, count, "HS_R_SIGNAL", f"HS_{key.upper()}"))
        elif key in settings and caus == "parameter":
            out.append(Group(key, typ, caus, count, "HS_R_SETTING", str(settings.index(key))))
        else:
            raise LayoutError(f"the controller interface's {key} has no role in the native FMU")
    if [g.key for g in out if g.role == "HS_R_SETTING"] != settings:
        raise LayoutError("the controller interface does not list every setting once, in ControllerConfig's order")
    return out


def _pi() -> list[Group]:
    roles = {"r": "HS_R_IN_R", "y": "HS_R_IN_Y", "adapt": "HS_R_ADAPT", "u": "HS_R_PI_U", "e": "HS_R_PI_E",
             "Ts": "HS_R_TS"}
    tables = [interface.pi_interface(n, {k: [0.0] * n for k in PI_GAINS}) for n in (1, 2)]
    out = []
    for key, typ, caus, count in _fold("pi", *tables, 1, 2):
        if key in PI_GAINS:
            out.append(Group(key, typ, caus, count, "HS_R_PI_GAIN", str(PI_GAINS.index(key))))
        elif key in roles:
            out.append(Group(key, typ, caus, count, roles[key]))
        else:
            raise LayoutError(f"the pi interface's {key} has no role in the native FMU")
    return out


def _reference() -> list[Group]:
    roles = {"r": "HS_R_REF_R", "Ts": "HS_R_TS"}
    tables = [interface.reference_interface(n, [0.0] * n) for n in (1, 2)]
    return [Group(key, typ, caus, count, roles[key]) for key, typ, caus, count in _fold("reference", *tables, 1, 2)]


def _passthrough() -> list[Group]:
    """Inputs (any names, one per input), outputs (any names, one per source), ``Ts``."""
    table = interface.passthrough_interface(["a", "b"], ["c", "d", "e"])
    shape = [(v.type, v.causality) for v in table]
    if shape != [("Real", "input")] * 2 + [("Real", "output")] * 3 + [("Real", "parameter")] or table[-1].key != "Ts":
        raise LayoutError("the passthrough interface is not its inputs, its outputs and Ts")
    return [Group(None, "Real", "input", "HS_COUNT_N", "HS_R_PASS_IN"),
            Group(None, "Real", "output", "HS_COUNT_SOURCE", "HS_R_PASS_OUT"),
            Group("Ts", "Real", "parameter", "HS_COUNT_ONE", "HS_R_TS")]


def _plant() -> list[Group]:
    """``u[1..n_u]``, ``y[1..n_y]``, ``Ts``, the parameters in the plant table's order."""
    layout = [Group("u", "Real", "input", "HS_COUNT_N", "HS_R_IN_U"),
              Group("y", "Real", "output", "HS_COUNT_NY", "HS_R_OUT_Y"),
              Group("Ts", "Real", "parameter", "HS_COUNT_ONE", "HS_R_TS"),
              Group(None, "Real", "parameter", "HS_COUNT_PARAMS", "HS_R_PLANT_PARAM", "0")]
    for name in plants.REGISTRY:
        cls = plants.get(name)
        table = interface.plant_interface(cls, cls.Params())
        want = [("u", "input", i) for i in range(cls.n_u)] + [("y", "output", i) for i in range(cls.n_y)] \
            + [("Ts", "parameter", -1)] + [(f.name, "parameter", -1) for f in fields(cls.Params)]
        if [(v.key, v.causality, v.channel) for v in table] != want or any(v.type != "Real" for v in table):
            raise LayoutError(f"the plant {name}'s interface is not u, y, Ts and its parameters")
        if [f.name for f in fields(cls.Params)] != list(plants.declarations()[name]["params"]):
            # the C layer names them by the plant table, generated from plants.toml
            raise LayoutError(f"the plant {name}'s parameters are not in the order of plants.toml")
    return layout


def layouts() -> dict[str, list[Group]]:
    """``kind -> [Group, ...]`` for every FMU kind, from the interface tables.

    Raises
    ------
    LayoutError
        A table does not fold into groups the C layer knows.
    """
    return {"controller": _controller(), "plant": _plant(), "pi": _pi(), "reference": _reference(),
            "passthrough": _passthrough()}


def _c_group(g: Group) -> str:
    key = "NULL" if g.key is None else f'"{g.key}"'
    return f"    {{{key}, {_C_TYPE[g.type]}, {_C_CAUSALITY[g.causality]}, {g.count}, {g.role}, {g.index}}},"


def layout_header(groups: dict[str, list[Group]] | None = None) -> str:
    """The text of ``hs_vr_layout.h`` for ``groups`` (default :func:`layouts`)."""
    groups = layouts() if groups is None else groups
    lines = ["/* hs_vr_layout.h -- GENERATED by controller_fmu/native/vrmap.py from the interface tables of",
             " * controller_fmu/interface.py; do not edit.  Per FMU kind, its variables in value-reference",
             " * order as groups {key, type, causality, count, role, index} (see hs_model.h). */",
             "#ifndef HS_VR_LAYOUT_H", "#define HS_VR_LAYOUT_H", "", '#include "hs_model.h"', ""]
    for kind in KINDS:
        lines += [f"static const hs_vr_group hs_vr_{kind}[] = {{", *map(_c_group, groups[kind]), "};"]
    lines += ["", "/* indexed by HS_KIND_* */", "static const struct { const hs_vr_group *groups; int count; } "
              "hs_vr_layouts[] = {", "    {NULL, 0},",
              *[f"    {{hs_vr_{k}, (int)(sizeof hs_vr_{k} / sizeof hs_vr_{k}[0])}}," for k in KINDS], "};",
              "", "#endif /* HS_VR_LAYOUT_H */", ""]
    return "\n".join(lines)


def write_layout_header(src_dir: Path, text: str | None = None) -> Path:
    """Write ``src_dir/hs_vr_layout.h`` unless it already holds ``text`` (default
    :func:`layout_header`), atomically.  Returns its path."""
    return write_if_changed(Path(src_dir) / LAYOUT_HEADER, layout_header() if text is None else text)


def main(argv=None) -> int:
    """``python -m controller_fmu.native.vrmap [SRC_DIR]``: write the header (default: the package's)."""
    ap = argparse.ArgumentParser(prog="python -m controller_fmu.native.vrmap",
                                 description="write the native FMUs' value-reference layout header")
    ap.add_argument("src_dir", nargs="?", type=Path, default=Path(__file__).resolve().parent / "src")
    args = ap.parse_args(argv)
    try:
        print(write_layout_header(args.src_dir))
    except (LayoutError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
