"""The FMI 3.0 files of a native FMU: ``modelDescription.xml``, ``sources/buildDescription.xml``
and ``resources/hyperstable_fmi3.txt``.

The variables come from the same interface table as the FMI 2.0 FMU's
(:mod:`controller_fmu.interface`), grouped into arrays by
:func:`controller_fmu.interface.fmi3_groups`: ``r``, ``y``, ``u``, each diagnostic and
each per-channel setting is one ``Float64`` (``Int32``, ``Boolean``) array with a
``<Dimension start="n"/>``; value reference 0 is the independent variable ``time``,
group ``g`` is ``g + 1``.  ``Ts`` stays a fixed parameter; sampled FMUs declare
``fixedInternalStepSize = Ts`` (a continuous plant does not: it integrates any step).

The clocked variant (controller only) adds, as the last value reference, a
time-based input ``Clock`` with ``intervalVariability="constant"`` and
``intervalDecimal = Ts``: ``hasEventMode="true"``, every input and output is clocked
(``clocks``, variability ``discrete``) and an output depends on the clock and the
inputs of its tick (``dependencies``), since the sample executes in Event Mode.
"""
from __future__ import annotations

import math
import time
from xml.dom.minidom import parseString
from xml.etree.ElementTree import Element, SubElement, tostring

from controller_fmu.interface import FMI3_TYPE_NAMES as TYPES
from controller_fmu.interface import fmi3_description, fmi3_groups

__all__ = ["FMI3_FILE", "PLATFORM_DIRS", "xml_start", "variant_text", "model_description3", "build_description",
           "units_categories_experiment"]

#: the file the FMI 3.0 layer reads beside hyperstable_native.txt (src/fmi3_cosim.h)
FMI3_FILE = "hyperstable_fmi3.txt"
#: FMI 3.0 platform tuples of the library's platforms
PLATFORM_DIRS = {"linux64": "x86_64-linux", "win64": "x86_64-windows", "darwin64": "x86_64-darwin"}


def variant_text(clock: bool) -> str:
    """The content of ``resources/hyperstable_fmi3.txt``."""
    return f"hyperstable_fmi3 1\nclock {'periodic' if clock else 'none'}\nend\n"


def xml_start(var) -> str:
    """A start value as modelDescription.xml spells it (FMI 2.0 and 3.0 alike)."""
    if var.type == "Boolean":
        return "true" if var.start else "false"
    if var.type == "Integer":
        return str(int(var.start))
    value = float(var.start)
    if math.isinf(value):
        return "INF" if value > 0 else "-INF"    # xs:double's spelling
    return repr(value)


def _is_array(group: list) -> bool:
    return group[0].name.endswith("]")


def _variable(mv, vr: int, name: str, group: list, clock_vr: int | None) -> None:
    first = group[0]
    attrs = {"name": name, "valueReference": str(vr), "description": fmi3_description(group),
             "causality": first.causality, "variability": first.variability}
    clocked = clock_vr is not None and first.causality in ("input", "output")
    if clocked:
        attrs["variability"] = "discrete"
        attrs["clocks"] = str(clock_vr)
    if first.initial:
        attrs["initial"] = first.initial
    if first.unit and first.type == "Real":
        attrs["unit"] = first.unit
    attrs["start"] = " ".join(xml_start(v) for v in group)
    el = SubElement(mv, TYPES[first.type], attrs)
    if _is_array(group):
        SubElement(el, "Dimension", start=str(len(group)))


def units_categories_experiment(root, variables: list, log_categories, Ts: float):
    """The parts FMI 2.0 and FMI 3.0 descriptions share, in the order both schemas want them:
    ``UnitDefinitions`` (every unit of ``variables``; ``s`` with its SI base unit),
    ``LogCategories``, ``DefaultExperiment`` (step ``Ts``); returns the empty
    ``ModelVariables`` element that follows."""
    units = sorted({v.unit for v in variables if v.unit})
    if units:
        ud = SubElement(root, "UnitDefinitions")
        for u in units:
            unit = SubElement(ud, "Unit", name=u)
            if u == "s":
                SubElement(unit, "BaseUnit", s="1")
    lc = SubElement(root, "LogCategories")
    for name, desc in log_categories:
        SubElement(lc, "Category", name=name, description=desc)
    SubElement(root, "DefaultExperiment", startTime="0.0", stepSize=repr(float(Ts)))
    return SubElement(root, "ModelVariables")


def model_description3(variables: list, model_identifier: str, guid: str, Ts: float, description: str,
                       sampled: bool, clock: bool, log_categories) -> bytes:
    """``modelDescription.xml`` (FMI 3.0) of an interface table (pretty-printed UTF-8).

    Parameters
    ----------
    variables : list of Var
        The interface table (the FMI 2.0 FMU's scalars).
    sampled : bool
        The FMU executes sample instants k Ts (``fixedInternalStepSize = Ts``).
    clock : bool
        The clocked variant (a constant periodic input clock of interval Ts).
    log_categories : sequence of (name, description)
    """
    groups = fmi3_groups(variables)
    clock_vr = len(groups) + 1 if clock else None
    root = Element("fmiModelDescription", {
        "fmiVersion": "3.0", "modelName": model_identifier, "instantiationToken": guid,
        "description": description, "generationTool": "hyperstable native backend",
        "generationDateAndTime": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "variableNamingConvention": "structured"})
    cs = {"modelIdentifier": model_identifier, "needsExecutionTool": "false",
          "canBeInstantiatedOnlyOncePerProcess": "false", "canGetAndSetFMUState": "true",
          "canSerializeFMUState": "true", "canHandleVariableCommunicationStepSize": "true"}
    if sampled:
        cs["fixedInternalStepSize"] = repr(float(Ts))
    if clock:
        cs["hasEventMode"] = "true"
    SubElement(root, "CoSimulation", cs)
    mv = units_categories_experiment(root, variables, log_categories, Ts)
    SubElement(mv, "Float64", name="time", valueReference="0", causality="independent",
               variability="continuous", description="simulation time")
    outputs, inputs = [], []
    for g, (name, group) in enumerate(groups):
        _variable(mv, g + 1, name, group, clock_vr)
        if group[0].causality == "output":
            outputs.append(g + 1)
        elif group[0].causality == "input":
            inputs.append(g + 1)
    if clock:
        SubElement(mv, "Clock", name="clock", valueReference=str(clock_vr), causality="input",
                   variability="discrete", intervalVariability="constant", intervalDecimal=repr(float(Ts)),
                   description="the sample clock: ticks every Ts; the controller samples at each tick")
    ms = SubElement(root, "ModelStructure")
    depends = " ".join(str(vr) for vr in [clock_vr] + inputs) if clock else ""
    for vr in outputs:
        SubElement(ms, "Output", valueReference=str(vr), dependencies=depends)
    return parseString(tostring(root, "UTF-8")).toprettyxml(encoding="UTF-8")


def build_description(model_identifier: str, c_files: list) -> bytes:
    """``sources/buildDescription.xml``: one C99 source file set, its own folder as include path."""
    root = Element("fmiBuildDescription", fmiVersion="3.0")
    bc = SubElement(root, "BuildConfiguration", modelIdentifier=model_identifier)
    fs = SubElement(bc, "SourceFileSet", language="C99")
    for name in c_files:
        SubElement(fs, "SourceFile", name=name)
    SubElement(fs, "IncludeDirectory", name=".")
    return parseString(tostring(root, "UTF-8")).toprettyxml(encoding="UTF-8")
