"""Write native FMUs: FMI 2.0 (or, ``fmi=3``, FMI 3.0) co-simulation FMUs that run without Python.

An FMI 3.0 FMU (:mod:`controller_fmu.native.fmi3`) has the same library and description file;
its ``modelDescription.xml`` declares arrays and ``fixedInternalStepSize``, its binaries are
under the FMI 3.0 platform names, ``sources/`` adds ``buildDescription.xml`` and the FMI 2.0
headers, ``resources/`` adds ``hyperstable_fmi3.txt`` (clocked or not).  What follows
describes the FMI 2.0 FMU, whose ``sources/`` leaves out the FMI 3.0 layer's files.

A native FMU holds

* ``modelDescription.xml``, generated with ElementTree from the interface table of
  its kind (:mod:`controller_fmu.interface`; value reference = index in the table),
  with what the python backend's ``_complete_xml`` gives: units and
  ``UnitDefinitions``, ``DefaultExperiment`` (``startTime = 0``, ``stepSize = Ts``),
  outputs ``initial="exact"`` listed in ``ModelStructure/Outputs`` with
  ``dependencies=""`` (they change only in ``doStep``; with every output exact,
  ``InitialUnknowns`` is empty and left out), the capabilities
  (``canHandleVariableCommunicationStepSize``, ``canGetAndSetFMUstate``,
  ``canSerializeFMUstate``; ``needsExecutionTool=false``,
  ``canBeInstantiatedOnlyOncePerProcess=false``), the ``LogCategories`` the C layer
  logs with, and ``<SourceFiles>`` naming the C files;
* ``binaries/linux64/<id>.so``, ``binaries/win64/<id>.dll``,
  ``binaries/darwin64/<id>.dylib``: the ONE generic library of the package
  (:func:`controller_fmu.native.build.library_paths`; those that exist), the same
  for every FMU kind;
* ``sources/``: the library's C sources and headers, which compile with nothing
  but the FMI 2.0 headers' include path (``cc -shared -fPIC -I<fmi2 headers>
  sources/*.c -lm``);
* ``resources/hyperstable_native.txt``: what the library reads at
  ``fmi2Instantiate`` -- the kind, the GUID and every variable with its start value
  (format in ``src/hs_fmu_desc.h``, version 1), plus the reference samples or the
  pass-through sources.

The settings are those of the python backend (:func:`controller_fmu.fmu.build.build_fmu`):
``controller`` reads ``config`` and ``Ts``; ``plant`` reads ``plant``, ``params`` and
``Ts``; ``pi`` reads ``n``, ``pi`` (``kp``, ``ki``, ``u_min``, ``u_max``) and ``Ts``;
``reference`` reads ``table`` (rows of samples) and ``Ts``; ``passthrough`` reads
``inputs``, ``outputs``, ``source`` and ``Ts``; all take an optional ``description``.

The GUID is derived from the settings, the kind, the model identifier and the
SHA-256 of the library's sources, so an FMU changes GUID exactly when what it
does may change.  The FMU is written atomically: into a temporary file in the
target folder, then ``os.replace``; an interrupted export leaves the previous FMU
intact and never a half-written one.
"""
from __future__ import annotations

import ctypes
import hashlib
import json
import math
import os
import tempfile
import time
import uuid
import zipfile
from pathlib import Path
from xml.dom.minidom import parseString
from xml.etree.ElementTree import Element, SubElement, tostring

import plants
from controller_fmu import interface
from controller_fmu.core import ControllerConfig
from controller_fmu.native.build import fmi2_include_dir, host_library, library_paths, source_files
from controller_fmu.native.fmi3 import (FMI3_FILE, PLATFORM_DIRS, build_description, model_description3,
                                       units_categories_experiment, variant_text)
from controller_fmu.native.fmi3 import xml_start as _xml_start
from controller_fmu.native.store import file_mode
from controller_fmu.variables import ts_error

__all__ = ["KINDS", "DESCRIPTION_FILE", "build_native_fmu", "interface_of", "description_text",
           "model_description", "native_guid", "native_plants"]

KINDS = ("controller", "plant", "pi", "reference", "passthrough")
DESCRIPTION_FILE = "hyperstable_native.txt"
FORMAT_VERSION = 1
#: log categories of the C layer (fmi2_cosim.c), in its order
LOG_CATEGORIES = (
    ("logStatusWarning", "warnings (a communication step that is not Ts)"),
    ("logStatusDiscard", "refused steps (bad input; nothing changed)"),
    ("logStatusError", "errors (call order, arguments, parameters)"),
    ("logAll", "everything else"),
)
INT32 = (-2**31, 2**31 - 1)


def _Ts(settings: dict) -> float:
    Ts = settings.get("Ts", 1.0)
    bad = ts_error(Ts)
    if bad:
        raise ValueError(bad)
    return float(Ts)


def interface_of(kind: str, settings: dict) -> tuple[list, dict]:
    """The interface table of an FMU kind and what the description file adds.

    Returns
    -------
    variables : list of Var
    extra : dict
        ``model`` (plant name or ``-``), ``n``, and ``table`` / ``source`` where the
        kind has them.
    """
    Ts = _Ts(settings)
    if kind == "controller":
        config = ControllerConfig.from_dict(settings["config"])
        return interface.controller_interface(config, Ts), {"model": "-", "n": config.n}
    if kind == "plant":
        cls = plants.get(settings["plant"])
        params = cls(**settings.get("params", {})).params     # validates them
        return interface.plant_interface(cls, params, Ts), {"model": settings["plant"], "n": cls.n_u}
    if kind == "pi":
        n = int(settings["n"])
        return interface.pi_interface(n, settings["pi"], Ts), {"model": "-", "n": n}
    if kind == "reference":
        rows = [[float(x) for x in row] for row in settings["table"]]
        if not rows or not rows[0] or any(len(r) != len(rows[0]) for r in rows):
            raise ValueError("reference table: needs at least one row, all rows of the same length")
        if not all(math.isfinite(x) for r in rows for x in r):
            raise ValueError("reference table: every sample must be a finite number")
        n = len(rows[0])
        return interface.reference_interface(n, rows[0], Ts), {"model": "-", "n": n, "table": rows}
    if kind == "passthrough":
        inputs, outputs, source = list(settings["inputs"]), list(settings["outputs"]), list(settings["source"])
        if len(source) != len(outputs) or not all(isinstance(i, int) and 0 <= i < len(inputs) for i in source):
            raise ValueError(f"passthrough source = {source!r}: one input index in [0, {len(inputs) - 1}] "
                             f"per output")
        return (interface.passthrough_interface(inputs, outputs, Ts),
                {"model": "-", "n": len(inputs), "source": source})
    raise ValueError(f"kind = {kind!r}; allowed: {', '.join(KINDS)}")


class _PlantInfo(ctypes.Structure):
    # the leading fields of hs_plant_info (src/hs_plants.h)
    _fields_ = [("name", ctypes.c_char_p), ("n_u", ctypes.c_int), ("n_y", ctypes.c_int),
                ("discrete", ctypes.c_int), ("n_params", ctypes.c_int),
                ("param_names", ctypes.POINTER(ctypes.c_char_p))]


def native_plants(host: Path | None = None) -> dict | None:
    """The plants the native library implements: ``{name: (n_u, n_y, discrete, [parameter names])}``.

    Read from the host library (:func:`~controller_fmu.native.build.host_library`: the FMU
    libraries export the FMI functions only) through its plant registry
    (``hs_plant_count``/``hs_plant_at``); None when this host has no such library.
    """
    lib_path = host_library() if host is None else host
    if lib_path is None:
        return None
    lib = ctypes.CDLL(str(lib_path))
    lib.hs_plant_count.restype = ctypes.c_int
    lib.hs_plant_at.restype = ctypes.POINTER(_PlantInfo)
    lib.hs_plant_at.argtypes = [ctypes.c_int]
    out = {}
    for i in range(lib.hs_plant_count()):
        info = lib.hs_plant_at(i).contents
        out[info.name.decode()] = (info.n_u, info.n_y, bool(info.discrete),
                                   [info.param_names[j].decode() for j in range(info.n_params)])
    return out


def _check_native_plant(name: str, variables: list) -> None:
    known = native_plants()
    if known is None:
        return
    cls = plants.get(name)
    if name not in known:
        raise ValueError(f"plant = {name!r} has no native implementation in this library (native plants: "
                         f"{', '.join(sorted(known))}); export it with the python backend")
    params = [v.name for v in variables if v.causality == "parameter" and v.name != "Ts"]
    n_u, n_y, discrete, names = known[name]
    if (n_u, n_y, discrete, names) != (cls.n_u, cls.n_y, bool(cls.discrete), params):
        raise ValueError(f"plant = {name!r}: the native library's model (inputs, outputs, parameters "
                         f"{names}) differs from the Python one ({params}); rebuild the library")


def _start_text(var) -> str:
    if var.type == "Boolean":
        return "1" if var.start else "0"
    if var.type == "Integer":
        value = int(var.start)
        if not INT32[0] <= value <= INT32[1]:
            raise ValueError(f"{var.name} = {value!r} does not fit an FMI Integer; allowed: "
                             f"[{INT32[0]}, {INT32[1]}]")
        return str(value)
    value = float(var.start)
    if math.isnan(value):
        raise ValueError(f"{var.name} = nan: a start value must be a number")
    return repr(value)     # inf and -inf as C's strtod reads them


def description_text(kind: str, guid: str, variables: list, extra: dict) -> str:
    """The content of ``resources/hyperstable_native.txt`` (format: ``src/hs_fmu_desc.h``)."""
    lines = [f"hyperstable_native {FORMAT_VERSION}", f"guid {guid}", f"kind {kind}", f"model {extra['model']}",
             f"n {extra['n']}", f"variables {len(variables)}"]
    for vr, v in enumerate(variables):
        if " " in v.name:
            raise ValueError(f"variable name {v.name!r}: FMI names of this FMU have no spaces")
        lines.append(f"{vr} {v.type} {v.causality} {v.variability} {v.name} {_start_text(v)}")
    if "table" in extra:
        rows = extra["table"]
        lines.append(f"table {len(rows)} {len(rows[0])}")
        lines += [" ".join(repr(float(x)) for x in row) for row in rows]
    if "source" in extra:
        lines.append(" ".join(["source", str(len(extra["source"]))] + [str(i) for i in extra["source"]]))
    lines.append("end")
    return "\n".join(lines) + "\n"


def native_guid(kind: str, settings: dict, model_identifier: str, sources: list, fmi: int = 2,
                clock: bool = False) -> str:
    """``{uuid}`` from the settings, kind, identifier, FMI variant and the library's sources
    (the FMI 2.0 FMU's digest input is what it was before FMI 3.0 existed)."""
    what = {"kind": kind, "model_identifier": model_identifier, "settings": settings, "format": FORMAT_VERSION}
    if fmi != 2:
        what.update(fmi=fmi, clock=bool(clock))
    h = hashlib.sha256(json.dumps(what, sort_keys=True).encode())
    for p in sources:
        h.update(Path(p).name.encode())
        h.update(Path(p).read_bytes())
    return "{" + str(uuid.UUID(h.hexdigest()[:32])) + "}"


def model_description(variables: list, model_identifier: str, guid: str, Ts: float, description: str,
                      c_files: list) -> bytes:
    """``modelDescription.xml`` for an interface table (pretty-printed UTF-8)."""
    root = Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": model_identifier, "guid": guid, "description": description,
        "generationTool": "hyperstable native backend",
        "generationDateAndTime": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "variableNamingConvention": "structured", "numberOfEventIndicators": "0"})
    cs = SubElement(root, "CoSimulation", {
        "modelIdentifier": model_identifier, "needsExecutionTool": "false",
        "canHandleVariableCommunicationStepSize": "true", "canInterpolateInputs": "false",
        "maxOutputDerivativeOrder": "0", "canRunAsynchronuously": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false", "canNotUseMemoryManagementFunctions": "false",
        "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true",
        "providesDirectionalDerivative": "false"})
    sf = SubElement(cs, "SourceFiles")
    for name in c_files:
        SubElement(sf, "File", name=name)
    mv = units_categories_experiment(root, variables, LOG_CATEGORIES, Ts)
    outputs = []
    for vr, v in enumerate(variables):
        attrs = {"name": v.name, "valueReference": str(vr), "description": v.description,
                 "causality": v.causality, "variability": v.variability}
        if v.initial:
            attrs["initial"] = v.initial
        sv = SubElement(mv, "ScalarVariable", attrs)
        typed = {"start": _xml_start(v)}
        if v.unit and v.type == "Real":
            typed["unit"] = v.unit
        SubElement(sv, v.type, typed)
        if v.causality == "output":
            outputs.append(vr + 1)
    ms = SubElement(root, "ModelStructure")
    if outputs:
        out = SubElement(ms, "Outputs")
        for index in outputs:
            SubElement(out, "Unknown", index=str(index), dependencies="")
    return parseString(tostring(root, "UTF-8")).toprettyxml(encoding="UTF-8")


def _check_variant(kind: str, fmi: int, clock: bool) -> None:
    if fmi not in (2, 3):
        raise ValueError(f"fmi = {fmi!r} is unknown; allowed: 2 (FMI 2.0), 3 (FMI 3.0)")
    if clock and fmi != 3:
        raise ValueError("clock = True needs fmi = 3: FMI 2.0 has no clocks")
    if clock and kind != "controller":
        raise ValueError(f"clock = True for a {kind} FMU: only the controller has a sample clock "
                         f"(allowed: kind = controller)")


def _fmu_files(kind: str, settings: dict, model_identifier: str, fmi: int, clock: bool) -> dict:
    """``{name in the FMU: bytes or a Path to copy}`` of a native FMU."""
    variables, extra = interface_of(kind, settings)
    sources = source_files()
    libraries = library_paths()
    if kind == "plant":
        _check_native_plant(settings["plant"], variables)
    guid = native_guid(kind, settings, model_identifier, sources, fmi, clock)
    description = settings.get("description") or f"hyperstable {kind} FMU (native)"
    files = {f"resources/{DESCRIPTION_FILE}": description_text(kind, guid, variables, extra).encode()}
    if fmi == 2:   # the FMI 3.0 layer's files need the FMI 3.0 headers: not in an FMI 2.0 FMU
        sources = [p for p in sources if not p.name.startswith("fmi3_")]
    c_files = [p.name for p in sources if p.suffix == ".c"]
    suffix = {"linux64": ".so", "win64": ".dll", "darwin64": ".dylib"}
    if fmi == 2:
        files["modelDescription.xml"] = model_description(variables, model_identifier, guid, _Ts(settings),
                                                          description, c_files)
        platform_dir = {p: p for p in libraries}
    else:
        sampled = not (kind == "plant" and not plants.get(settings["plant"]).discrete) and kind != "passthrough"
        files["modelDescription.xml"] = model_description3(variables, model_identifier, guid, _Ts(settings),
                                                           description, sampled, clock, LOG_CATEGORIES)
        files[f"resources/{FMI3_FILE}"] = variant_text(clock).encode()
        files["sources/buildDescription.xml"] = build_description(model_identifier, c_files)
        # the FMI 3.0 layer calls the FMI 2.0 one, whose headers an FMI 3.0 importer does not have
        for name in ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"):
            files[f"sources/{name}"] = fmi2_include_dir() / name
        platform_dir = PLATFORM_DIRS
    for p in sources:
        files[f"sources/{p.name}"] = p
    for platform, lib in libraries.items():
        files[f"binaries/{platform_dir[platform]}/{model_identifier}{suffix[platform]}"] = lib
    return files


def build_native_fmu(kind: str, settings: dict, out, model_identifier: str, fmi: int = 2,
                     clock: bool = False) -> Path:
    """Write ``out/<model_identifier>.fmu``: a native FMU of ``kind`` with ``settings``.

    Parameters
    ----------
    kind : str
        One of :data:`KINDS`.
    settings : dict
        The python backend's settings for that kind (see the module docstring).
    out : path
        Folder (created if missing).
    model_identifier : str
        FMI model identifier and file name (a C identifier).
    fmi : int
        2 (FMI 2.0, the default) or 3 (FMI 3.0: :mod:`controller_fmu.native.fmi3`).
    clock : bool
        FMI 3.0 only, controller only: the variant with a periodic input clock.

    Returns
    -------
    Path
        The FMU written.

    Raises
    ------
    ValueError
        For bad settings, identifier or variant (one line naming the value).
    controller_fmu.native.build.NativeBuildError
        When the native library is missing or stale and cannot be built here.
    """
    if not isinstance(model_identifier, str) or not model_identifier.isidentifier() \
            or not model_identifier.isascii():
        raise ValueError(f"name = {model_identifier!r}: an FMU model identifier must be a valid C identifier "
                         f"(ASCII letters, digits, _; not starting with a digit)")
    _check_variant(kind, fmi, clock)
    files = _fmu_files(kind, settings, model_identifier, fmi, clock)
    order = ["modelDescription.xml"] + [n for n in files if n.startswith("resources/")] \
        + [n for n in files if n.startswith("sources/")] + [n for n in files if n.startswith("binaries/")]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    target = out / f"{model_identifier}.fmu"
    fd, tmp = tempfile.mkstemp(prefix=f".{model_identifier}.", suffix=".fmu.tmp", dir=out)
    try:
        os.fchmod(fd, file_mode())      # mkstemp makes 0600; an FMU is readable by all, as open() makes it
        with os.fdopen(fd, "wb") as fh:
            with zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED) as z:
                for name in order:
                    data = files[name]
                    if isinstance(data, Path):
                        z.write(data, name)
                    else:
                        z.writestr(name, data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return target
