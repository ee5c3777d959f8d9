"""The FMU interfaces, each declared once.

Each table is a list of :class:`Var`; it drives the variable registration of the
FMU adapters, the units and structure written into ``modelDescription.xml``, the
project's own validation (``hyperstable validate``), the interface section of the
README (``hyperstable export --describe``) and the wiring of scenarios.

Value references follow the order of the table; look variables up by name.
"""
from __future__ import annotations

import math
import re
from dataclasses import fields

import plants
from controller_fmu.commands import add_command
from controller_fmu.core import DIAGNOSTICS, HyperstableController
from controller_fmu.core.config import BOOL_FIELDS, OUTPUT_CODES, PER_CHANNEL_FIELDS, ControllerConfig
from controller_fmu.variables import Var

__all__ = ["Var", "controller_interface", "plant_interface", "pi_interface", "passthrough_interface",
           "reference_interface",
           "config_parameters", "table_for", "markdown_table", "fmi3_groups", "fmi3_description",
           "fmi3_markdown_table"]


def _chan(name: str, n: int):
    return [(f"{name}[{i + 1}]", i) for i in range(n)]


def config_parameters(config: ControllerConfig) -> list[Var]:
    """One parameter per ``ControllerConfig`` field (per channel where it is), but ``n``."""
    out = []
    for f in fields(ControllerConfig):
        if f.name == "n":
            continue   # structural: fixed by the export
        meta = ControllerConfig.describe(f.name)
        desc, value = meta["description"], getattr(config, f.name)
        lo = -math.inf if meta["low"] is None else meta["low"]
        hi = math.inf if meta["high"] is None else meta["high"]
        if meta["off"] is not None:      # min/max hold the value that switches the setting off too
            lo, hi = min(lo, meta["off"]), max(hi, meta["off"])
        if f.name == "output":
            out.append(Var("output", "Integer", "parameter", "fixed", OUTPUT_CODES[value],
                           "network output unit: 0 bipolar, 1 sigmoid, 2 linear", key="output",
                           low=0, high=2))
        elif f.name in BOOL_FIELDS:
            out.append(Var(f.name, "Boolean", "parameter", "fixed", bool(value), desc, key=f.name))
        elif f.name in PER_CHANNEL_FIELDS:
            typ = "Integer" if f.name == "sign_b" else "Real"
            for name, i in _chan(f.name, config.n):
                out.append(Var(name, typ, "parameter", "fixed", value[i], f"{desc}, channel {i + 1}",
                               key=f.name, channel=i, low=lo, high=hi))
        else:
            typ = "Integer" if isinstance(f.default, int) and not isinstance(f.default, bool) else "Real"
            out.append(Var(f.name, typ, "parameter", "fixed", value, desc, key=f.name, low=lo, high=hi))
    return out


def controller_interface(config: ControllerConfig, Ts: float = 1.0) -> list[Var]:
    """The controller FMU: inputs ``r``, ``y``, ``adapt``; output ``u``; diagnostics; parameters."""
    n = config.n
    vs = [Var(name, "Real", "input", "continuous", 0.0, f"reference r, channel {i + 1}",
              key="r", channel=i) for name, i in _chan("r", n)]
    vs += [Var(name, "Real", "input", "continuous", 0.0, f"measured plant output y, channel {i + 1}",
               key="y", channel=i) for name, i in _chan("y", n)]
    vs.append(Var("adapt", "Boolean", "input", "discrete", True,
                  "adaptation on (RLS, network, gains); false freezes them", key="adapt"))
    vs += [Var(name, "Real", "output", "discrete", 0.0, f"control u, channel {i + 1} (held between samples)",
               key="u", channel=i) for name, i in _chan("u", n)]
    initial = HyperstableController(config).diagnostics()   # the values before the first step
    for key, typ, desc in DIAGNOSTICS:
        conv = {"Boolean": bool, "Integer": int}.get(typ, float)
        vs += [Var(name, typ, "output", "discrete", conv(initial[key][i]), f"{desc}, channel {i + 1}",
                   key=key, channel=i) for name, i in _chan(key, n)]
    vs.append(Var("Ts", "Real", "parameter", "fixed", float(Ts), "sample period", unit="s", key="Ts",
                  low=0.0, high=math.inf))
    vs += config_parameters(config)
    return vs


def plant_interface(plant_cls, params, Ts: float = 1.0) -> list[Var]:
    """A plant FMU: inputs ``u``, outputs ``y``, its parameters and ``Ts``."""
    vs = [Var(name, "Real", "input", "continuous", 0.0, f"plant input u, channel {i + 1}", key="u", channel=i)
          for name, i in _chan("u", plant_cls.n_u)]
    variability = "discrete" if plant_cls.discrete else "continuous"
    vs += [Var(name, "Real", "output", variability, 0.0, f"plant output y, channel {i + 1}", key="y", channel=i)
           for name, i in _chan("y", plant_cls.n_y)]
    desc = "sample period" if plant_cls.discrete else "largest integration step"
    vs.append(Var("Ts", "Real", "parameter", "fixed", float(Ts), desc, unit="s", key="Ts",
                  low=0.0, high=math.inf))
    for f in fields(params):
        meta = f.metadata
        vs.append(Var(f.name, "Real", "parameter", "fixed", float(getattr(params, f.name)),
                      meta.get("description", f.name), unit=meta.get("unit", ""), key=f.name,
                      low=meta.get("low", -math.inf) if meta.get("low") is not None else -math.inf,
                      high=meta.get("high", math.inf) if meta.get("high") is not None else math.inf))
    return vs


def pi_interface(n: int, settings: dict, Ts: float = 1.0) -> list[Var]:
    """The discrete PI baseline FMU: the controller's inputs and ``u``; gains and limits."""
    vs = [Var(name, "Real", "input", "continuous", 0.0, f"reference r, channel {i + 1}", key="r", channel=i)
          for name, i in _chan("r", n)]
    vs += [Var(name, "Real", "input", "continuous", 0.0, f"measured plant output y, channel {i + 1}",
               key="y", channel=i) for name, i in _chan("y", n)]
    vs.append(Var("adapt", "Boolean", "input", "discrete", True, "unused (interface compatibility)",
                  key="adapt"))
    vs += [Var(name, "Real", "output", "discrete", 0.0, f"control u, channel {i + 1}", key="u", channel=i)
           for name, i in _chan("u", n)]
    vs += [Var(name, "Real", "output", "discrete", 0.0, f"tracking error, channel {i + 1}", key="e", channel=i)
           for name, i in _chan("e", n)]
    vs.append(Var("Ts", "Real", "parameter", "fixed", float(Ts), "sample period", unit="s", key="Ts",
                  low=0.0, high=math.inf))
    for key, desc in (("kp", "proportional gain"), ("ki", "integral gain per sample"),
                      ("u_min", "lower output limit"), ("u_max", "upper output limit")):
        vs += [Var(name, "Real", "parameter", "fixed", float(settings[key][i]), f"{desc}, channel {i + 1}",
                   key=key, channel=i) for name, i in _chan(key, n)]
    return vs


def passthrough_interface(inputs: list, outputs: list, Ts: float = 1.0) -> list[Var]:
    """A trivial FMU for the benchmark floor: each output copies one input."""
    vs = [Var(name, "Real", "input", "continuous", 0.0, "input", key="in", channel=i)
          for i, name in enumerate(inputs)]
    vs += [Var(name, "Real", "output", "discrete", 0.0, "copy of an input", key="out", channel=i)
           for i, name in enumerate(outputs)]
    vs.append(Var("Ts", "Real", "parameter", "fixed", float(Ts), "sample period", unit="s", key="Ts",
                  low=0.0, high=math.inf))
    return vs


def reference_interface(n: int, first: list, Ts: float = 1.0) -> list[Var]:
    """A reference-signal FMU: outputs ``r[1..n]`` (the samples come from its settings)."""
    vs = [Var(name, "Real", "output", "discrete", float(first[i]), f"reference r, channel {i + 1}",
              key="r", channel=i) for name, i in _chan("r", n)]
    vs.append(Var("Ts", "Real", "parameter", "fixed", float(Ts), "sample period", unit="s", key="Ts",
                  low=0.0, high=math.inf))
    return vs


def table_for(settings: dict) -> list[Var]:
    """The interface table of the FMU that the export ``settings`` describe (any kind).

    ``settings["kind"]`` is ``controller``, ``plant``, ``pi``, ``reference`` or
    ``passthrough``; the rest is what the export functions of
    :mod:`controller_fmu.export` put there.
    """
    kind = settings["kind"]
    if kind == "controller":
        return controller_interface(ControllerConfig.from_dict(settings["config"]), settings["Ts"])
    if kind == "plant":
        cls = plants.get(settings["plant"])
        return plant_interface(cls, cls.Params(**settings["params"]), settings["Ts"])
    if kind == "pi":
        return pi_interface(settings["n"], settings["pi"], settings["Ts"])
    if kind == "reference":
        return reference_interface(len(settings["table"][0]), settings["table"][0], settings["Ts"])
    if kind == "passthrough":
        return passthrough_interface(settings["inputs"], settings["outputs"], settings["Ts"])
    raise ValueError(f"kind = {kind!r} is unknown; allowed: controller, plant, pi, reference, passthrough")


def markdown_table(variables: list[Var]) -> str:
    """The interface as a Markdown table (the README's interface section is this output)."""
    lines = ["| variable | type | causality | variability | start | unit | description |",
             "|---|---|---|---|---|---|---|"]
    for v in variables:
        start = str(v.start).lower() if isinstance(v.start, bool) else f"{v.start:g}" \
            if isinstance(v.start, float) else str(v.start)
        desc = v.description.replace("|", "\\|")   # a bar would end the cell
        lines.append(f"| `{v.name}` | {v.type} | {v.causality} | {v.variability} | {start} | {v.unit} | "
                     f"{desc} |")
    return "\n".join(lines)


def _key_channel(name: str) -> tuple[str, int]:
    """``("r", 0)`` for ``r[1]``, ``(name, -1)`` for a scalar (the rule of ``src/hs_fmu_desc.c``)."""
    if name.endswith("]") and "[" in name:
        key, index = name[:-1].split("[", 1)
        return key, int(index) - 1
    return name, -1


def fmi3_groups(variables: list[Var]) -> list[tuple[str, list[Var]]]:
    """The FMI 3.0 variables of an interface table: ``[(name, [Var, ...]), ...]`` in table order.

    Consecutive scalars of one key (``r[1]``, ``r[2]``, ...: channels 1, 2, ... of the
    same type and causality) form one array variable named by the key; a variable
    without a channel stays a scalar.  The FMI 3.0 layer (``src/fmi3_cosim.h``) groups
    the description file's scalars by the same rule, so value reference ``g + 1`` is
    group ``g`` on both sides (0 is time).
    """
    groups: list[tuple[str, list[Var]]] = []
    for v in variables:
        key, channel = _key_channel(v.name)
        if channel >= 0 and groups and groups[-1][0] == key and len(groups[-1][1]) == channel \
                and _key_channel(groups[-1][1][0].name) == (key, 0) \
                and (groups[-1][1][0].type, groups[-1][1][0].causality) == (v.type, v.causality):
            groups[-1][1].append(v)
        elif channel > 0:
            raise ValueError(f"variable {v.name}: an array's channels must start at 1 and follow each other")
        else:
            groups.append((key, [v]))
    names = [g[0] for g in groups]
    if len(set(names)) != len(names) or {"time", "clock"} & set(names):
        raise ValueError(f"FMI 3.0 variable names must be unique and neither time nor clock: {names}")
    return groups


def fmi3_description(group: list[Var]) -> str:
    """An FMI 3.0 variable's description: an array's is its first element's without ", channel 1"."""
    text = group[0].description
    return re.sub(r", channel 1\b", "", text, count=1) if group[0].name.endswith("]") else text


def _start_text(v: Var) -> str:
    return str(v.start).lower() if isinstance(v.start, bool) else f"{v.start:g}" \
        if isinstance(v.start, float) else str(v.start)


FMI3_TYPE_NAMES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}


def fmi3_markdown_table(variables: list[Var]) -> str:
    """The FMI 3.0 interface (unclocked) as a Markdown table: one row per array or scalar,
    value references as the FMU has them (0 is ``time``)."""
    lines = ["| variable | vr | type | dimension | causality | variability | start | unit | description |",
             "|---|---|---|---|---|---|---|---|---|",
             "| `time` | 0 | Float64 | | independent | continuous | | s | simulation time |"]
    for vr, (name, group) in enumerate(fmi3_groups(variables), start=1):
        v = group[0]
        dim = str(len(group)) if v.name.endswith("]") else ""
        starts = {_start_text(x) for x in group}
        start = starts.pop() if len(starts) == 1 else " ".join(_start_text(x) for x in group)
        desc = fmi3_description(group).replace("|", "\\|")
        lines.append(f"| `{name}` | {vr} | {FMI3_TYPE_NAMES[v.type]} | {dim} | {v.causality} | {v.variability} | "
                     f"{start} | {v.unit} | {desc} |")
    return "\n".join(lines)


def add_parser(sub) -> None:
    p = add_command(sub, "interface", _print_interface, "print the controller FMU's interface table (Markdown)")
    p.add_argument("--channels", type=int, default=2)
    p.add_argument("--preset", default="default")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=2,
                   help="2: the FMI 2.0 scalars (default); 3: the FMI 3.0 arrays")


def _print_interface(args) -> int:
    """Print the controller FMU's variables (name, causality, variability, start, unit,
    description) as the Markdown table the README carries; --fmi 3 the FMI 3.0 FMU's arrays."""
    table = controller_interface(ControllerConfig.preset(args.preset, args.channels))
    print(fmi3_markdown_table(table) if args.fmi == 3 else markdown_table(table))
    return 0
