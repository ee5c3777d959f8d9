"""``hyperstable export ssp``: a scenario as an SSP 1.0 archive.

The archive holds the three FMUs of :mod:`scenarios.scenario.system` under
``resources/`` and ``SystemStructure.ssd`` with their connectors, the
connections (each naming its ``startElement`` and ``endElement``, which
libcosim's loader needs) and the parameter values as inline parameter
bindings (they equal the FMUs' start values, so that a tool which ignores the
bindings, like fmpy's ``simulate_ssp``, runs the same system).

Known limits of the importers (measured here): fmpy's ``simulate_ssp`` is a
plain Jacobi loop that starts every connector at 0.0 (so the controller's
first step sees ``r = y = 0``) and ignores ``doStep`` statuses; libcosim's
loader reads the bindings and starts from the FMUs' initial outputs.

A plant FMU of the user's (:mod:`scenarios.cosim.user_plant`) goes into the archive
as it is, with connections to its own variable names; its bindings are the
scenario's ``plant.start`` values only (fmpy's ``simulate_ssp`` ignores them).
SSP 1.0 has no per-component step: importers step it at ``Ts``, so a
``plant.step`` below ``Ts`` is not carried (a warning says so).

An FMI 3.0 FMU goes in the same way; SSP 1.0 has scalar connectors only, so an
element of an FMI 3.0 array is a connector (and a parameter binding) of its
own, named as a scenario names it (``pump[1]``, ``A[1,2]``, see
:mod:`scenarios.cosim.variables`), and a warning says that an importer has to map
such names to array elements itself.  Float64 connectors and bindings are SSP
``Real``, the FMI 3.0 integer types ``Integer``.  Neither importer used here
(fmpy's ``simulate_ssp``, libcosim) runs FMI 3.0 FMUs.
"""
from __future__ import annotations

import warnings
import zipfile
from pathlib import Path
from xml.dom.minidom import parseString
from xml.etree.ElementTree import Element, SubElement, tostring

from fmpy import read_model_description

from ..cosim.files import atomic_write
from ..cosim.variables import INT_TYPES, REAL_TYPES, element_names, expand, flatten, resolve, shape, start_values
from .spec import Scenario
from .system import system_connections, system_fmus

__all__ = ["export_ssp"]

NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}


def _q(prefix: str, tag: str) -> str:
    return f"{prefix}:{tag}"


def _ssv_type(typ: str) -> str:
    """The SSP 1.0 type of an FMI 2.0 or 3.0 type (Float64 -> Real, Int32 -> Integer)."""
    return "Real" if typ in REAL_TYPES else "Integer" if typ in INT_TYPES and typ != "Enumeration" else typ


def _connectors(md) -> list:
    """``(name, kind)`` of every Real/Float64 input and output, an FMI 3.0 array as its elements."""
    return [(name, v.causality) for v in md.modelVariables
            if v.causality in ("input", "output") and v.type in ("Real", "Float64") for name in element_names(v)]


def _parameters(md) -> list:
    """``(name, SSP type, start)`` of every parameter with a start value, array elements one by one."""
    out = []
    for v in md.modelVariables:
        values = start_values(v)
        if v.causality == "parameter" and values and len(values) == len(element_names(v)):
            out += [(name, _ssv_type(v.type), x) for name, x in zip(element_names(v), values)]
    return out


def export_ssp(sc: Scenario, out: Path, seed: int = 0) -> Path:
    """Write the SSP archive of scenario ``sc`` to ``out`` (a ``.ssp`` file), atomically."""
    out = Path(out)
    if out.suffix != ".ssp":
        raise ValueError(f"--out = {str(out)!r}: the SSP file name must end in .ssp")
    fmus = system_fmus(sc, seed)
    user = sc.plant_fmu
    if user is not None and user.substeps > 1:
        warnings.warn(f"{sc.path}: plant.step = {user.step!r} is not carried by SSP 1.0: an importing tool "
                      f"steps the plant at Ts = {sc.Ts:g}", stacklevel=2)
    _warn_arrays(sc, fmus)
    sources = _sources(fmus)
    root = Element(_q("ssd", "SystemStructureDescription"),
                   {f"xmlns:{k}": v for k, v in NS.items()} | {"version": "1.0", "name": sc.name})
    system = SubElement(root, _q("ssd", "System"), name=sc.name)
    elements = SubElement(system, _q("ssd", "Elements"))
    for name, path in fmus.items():
        md = read_model_description(str(path))
        comp = SubElement(elements, _q("ssd", "Component"), name=name, source=sources[name],
                          type="application/x-fmu-sharedlibrary")
        conns = SubElement(comp, _q("ssd", "Connectors"))
        for cname, kind in _connectors(md):
            c = SubElement(conns, _q("ssd", "Connector"), name=cname, kind=kind)
            SubElement(c, _q("ssc", "Real"))
        params = _parameters(md) if not (name == "plant" and user is not None) else _start_values(md, user.start)
        if params:
            bindings = SubElement(comp, _q("ssd", "ParameterBindings"))
            binding = SubElement(bindings, _q("ssd", "ParameterBinding"))
            values = SubElement(binding, _q("ssd", "ParameterValues"))
            pset = SubElement(values, _q("ssv", "ParameterSet"), version="1.0", name=f"{name}_parameters")
            plist = SubElement(pset, _q("ssv", "Parameters"))
            for pname, ptype, start in params:
                p = SubElement(plist, _q("ssv", "Parameter"), name=pname)
                value = str(start).lower() if ptype == "Boolean" else str(start)
                SubElement(p, _q("ssv", ptype), value=value)
    connections = SubElement(system, _q("ssd", "Connections"))
    for c in system_connections(sc.n, sc.plant_inputs, sc.plant_outputs):
        SubElement(connections, _q("ssd", "Connection"), startElement=c.src_fmu, startConnector=c.src_var,
                   endElement=c.dst_fmu, endConnector=c.dst_var)
    SubElement(root, _q("ssd", "DefaultExperiment"), startTime="0.0", stopTime=repr(sc.samples * sc.Ts))
    xml = parseString(tostring(root, "UTF-8")).toprettyxml(encoding="UTF-8")
    with atomic_write(out, "wb") as fh, zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", xml)
        for name, path in fmus.items():
            z.write(path, sources[name])
    return out


def _sources(fmus: dict) -> dict:
    """``resources/<file>.fmu`` per component; a clash of file names gets the component's name in front."""
    out, seen = {}, set()
    for name, path in fmus.items():
        target = f"resources/{path.name}"
        if target in seen:
            target = f"resources/{name}_{path.name}"
        seen.add(target)
        out[name] = target
    return out


def _start_values(md, start: dict) -> list:
    """``(name, SSP type, value)`` of a user plant's ``start`` values, typed as the FMU declares them
    (an FMI 3.0 array's value as one binding per element)."""
    variables = {v.name: v for v in md.modelVariables}
    out = []
    for name, value in start.items():
        v, _index = resolve(variables, name)
        names = expand(variables, name)
        out += [(n, _ssv_type(v.type), x) for n, x in zip(names, flatten(value))]
    return out


def _warn_arrays(sc: Scenario, fmus: dict) -> None:
    """Warn when a connector or binding names an element of an FMI 3.0 array (no such thing in SSP 1.0)."""
    for name, path in fmus.items():
        arrays = [v.name for v in read_model_description(str(path)).modelVariables if shape(v)
                  and v.causality in ("input", "output", "parameter")]
        if arrays:
            warnings.warn(f"{sc.path}: {name} ({Path(path).name}) has FMI 3.0 arrays ({', '.join(arrays)}); SSP 1.0 "
                          f"has scalar connectors only, so the archive names their elements {arrays[0]}[1], ... "
                          f"and an importing tool has to map these names to array elements", stacklevel=3)
