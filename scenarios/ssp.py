"""``hyperstable export ssp``: a scenario as an SSP 1.0 archive.

The archive holds the three FMUs of :mod:`scenarios.system` under
``resources/`` and ``SystemStructure.ssd`` with their connectors, the
connections (each naming its ``startElement`` and ``endElement``, which
libcosim's loader needs) and the parameter values as inline parameter
bindings (they equal the FMUs' start values, so that a tool which ignores the
bindings, like fmpy's ``simulate_ssp``, runs the same system).

Known limits of the importers (FMI_NOTES.md): fmpy's ``simulate_ssp`` is a
plain Jacobi loop that starts every connector at 0.0 (so the controller's
first step sees ``r = y = 0``) and ignores ``doStep`` statuses; libcosim's
loader reads the bindings and starts from the FMUs' initial outputs.

A plant FMU of the user's (:mod:`scenarios.user_plant`) goes into the archive
as it is, with connections to its own variable names; its bindings are the
scenario's ``plant.start`` values only (fmpy's ``simulate_ssp`` ignores them).
SSP 1.0 has no per-component step: importers step it at ``Ts``, so a
``plant.step`` below ``Ts`` is not carried (a warning says so).
"""
from __future__ import annotations

import warnings
import zipfile
from pathlib import Path
from xml.dom.minidom import parseString
from xml.etree.ElementTree import Element, SubElement, tostring

from fmpy import read_model_description

from .files import atomic_write
from .spec import Scenario
from .system import system_connections, system_fmus

__all__ = ["export_ssp"]

NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}


def _q(prefix: str, tag: str) -> str:
    return f"{prefix}:{tag}"


def _connectors(md) -> list:
    out = []
    for v in md.modelVariables:
        if v.causality in ("input", "output") and v.type == "Real":
            out.append((v.name, v.causality))
    return out


def _parameters(md) -> list:
    return [(v.name, v.type, v.start) for v in md.modelVariables
            if v.causality == "parameter" and v.start is not None]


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
    """``(name, type, value)`` of a user plant's ``start`` values, typed as the FMU declares them."""
    types = {v.name: v.type for v in md.modelVariables}
    return [(name, types[name], value) for name, value in start.items()]
