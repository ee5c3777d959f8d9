"""Export FMUs: controller, plants and the PI baseline.

An exported FMU holds

* ``modelDescription.xml``, written by pythonfmu from the interface table and then
  completed here: GUID from the settings, units, ``DefaultExperiment`` with
  ``stepSize = Ts``, ``dependencies=""`` on the outputs (they change only in
  ``doStep``), the state capabilities;
* ``binaries/linux64/<id>.so``: hyperstable's own export library
  (``hyperstable_export.c``, compiled once per source version with the system C
  compiler and cached), which loads in non-Python hosts too.  Where no C
  compiler is found, pythonfmu's stock library is used instead, with a warning:
  it then runs only inside Python hosts, and exceptions become fmi2Fatal;
* ``resources/``: the slave script, the bridge, the code its kind needs and no
  more (:data:`RUNTIMES`: the runtime modules, ``controller_fmu.core`` for the
  controller and the PI, ``plants`` for a plant; ``pythonfmu``),
  ``hyperstable_fmu.json`` (the settings, with the interface table) and
  ``python_runtime.txt`` (the Python the FMU was exported with:
  ``libpython``, its home and site directories).

Every file is written atomically (a temporary file in the target folder, then
``os.replace``): an interrupted export leaves the previous FMU intact, and two
exports to the same target leave one of the two, complete.  The cache
(``$XDG_CACHE_HOME/hyperstable``) holds the compiled export library and exported
FMUs; each entry has a ``.sha256`` file with the SHA-256 of its content, checked
on every use (a damaged or truncated entry is rebuilt), and the key of an FMU
includes the Python environment (:func:`python_environment`), so an FMU recorded
against another interpreter or virtual environment is never handed out.
"""
from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import shutil
import site
import subprocess
import sys
import sysconfig
import tempfile
import uuid
import warnings
import zipfile
from dataclasses import asdict
from pathlib import Path
from xml.dom.minidom import parseString
from xml.etree.ElementTree import Element, SubElement, tostring

import fmpy
import pythonfmu

from controller_fmu.cache import cached, cached_file
from controller_fmu.interface import table_for
from controller_fmu.native.store import file_mode

HERE = Path(__file__).resolve().parent
PACKAGE_ROOT = HERE.parent.parent
EXPORT_SOURCE = HERE / "hyperstable_export.c"
BRIDGE = HERE / "hyperstable_fmi_bridge.py"
PROBE_SOURCE = HERE / "hyperstable_probe.c"
PROBE3_SOURCE = HERE / "hyperstable_probe3.c"

#: Per FMU kind: the runtime (module of ``controller_fmu.fmu``, class) and the
#: project's code the FMU ships beside the runtime (folders below the package root).
RUNTIMES = {
    "controller": ("runtime_controller", "ControllerRuntime", ("controller_fmu/core",)),
    "plant": ("runtime_plant", "PlantRuntime", ("plants",)),
    "pi": ("runtime_pi", "PIRuntime", ("controller_fmu/core",)),
    "passthrough": ("runtime_signals", "PassThroughRuntime", ()),
    "reference": ("runtime_signals", "ReferenceRuntime", ()),
}
#: What every python-backend FMU ships (files below the package root).
_COMMON_FILES = ("controller_fmu/__init__.py", "controller_fmu/variables.py", "controller_fmu/fmu/__init__.py",
                 "controller_fmu/fmu/runtime.py", "controller_fmu/fmu/hyperstable_slave.py")
_SLAVE_SCRIPT = '''"""The Fmi2Slave of this {kind} FMU, written by hyperstable's export."""
from controller_fmu.fmu.hyperstable_slave import HyperstableSlaveBase
from controller_fmu.fmu.{runtime} import {cls}


class HyperstableSlave(HyperstableSlaveBase):
    runtime_class = {cls}
'''

__all__ = ["build_fmu", "cached_fmu", "export_library", "probe_program", "probe3_program", "python_environment", "python_runtime", "settings_key"]


def settings_key(settings: dict) -> str:
    """A stable hash of export settings plus the code the FMU of their kind ships."""
    h = hashlib.sha256(json.dumps(settings, sort_keys=True).encode())
    for path in [EXPORT_SOURCE, BRIDGE] + [PACKAGE_ROOT / f for f in shipped_files(settings["kind"])]:
        h.update(path.read_bytes())
    return h.hexdigest()


def shipped_files(kind: str) -> list[str]:
    """The project's files (relative to the package root) a python-backend FMU of ``kind`` ships."""
    runtime, _, folders = RUNTIMES[kind]
    files = list(_COMMON_FILES) + [f"controller_fmu/fmu/{runtime}.py"]
    for folder in folders:
        files += sorted(str(p.relative_to(PACKAGE_ROOT)) for p in (PACKAGE_ROOT / folder).rglob("*")
                        if p.suffix in (".py", ".toml") and "__pycache__" not in p.parts)
    return files


def _fmi_headers() -> Path:
    return Path(fmpy.__file__).resolve().parent / "c-code"


class _NotCompiled(Exception):
    """No C compiler here, or it failed: the caller falls back (see :func:`_compiled`)."""


def _compiled(source: Path, stem: str, suffix: str, flags: list[str], what: str | None) -> Path | None:
    """``source`` compiled by the system C compiler (``$CC``, ``cc`` or ``gcc``) with ``flags``,
    cached once per source version as ``<stem>-<digest><suffix>`` (:func:`controller_fmu.cache.cached_file`:
    checked against its recorded SHA-256 on every use, rebuilt when missing, damaged or
    truncated); None off Linux, without a compiler, or when it fails (with a warning naming
    ``what`` unless ``what`` is None)."""
    if not sys.platform.startswith("linux"):
        return None
    digest = hashlib.sha256(source.read_bytes()).hexdigest()[:16]

    def compile_into(folder: Path) -> Path:
        cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
        if not cc:
            raise _NotCompiled
        out = folder / f"{stem}{suffix}"
        cmd = [cc, *flags, f"-I{_fmi_headers()}", "-o", str(out), str(source), "-ldl"]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            if what is not None:
                warnings.warn(f"compiling {what} failed ({' '.join(cmd)}):\n{proc.stderr}")
            raise _NotCompiled
        os.chmod(out, 0o755)
        return out

    try:
        return cached_file(f"{stem}-{digest}{suffix}", compile_into)
    except _NotCompiled:
        return None


def export_library() -> Path | None:
    """Path of the compiled export library (built and cached on first use), or None.

    The entry is checked against its recorded SHA-256 on every use and rebuilt when
    it is missing, damaged or truncated.
    """
    return _compiled(EXPORT_SOURCE, "hyperstable_export", ".so",
                     ["-shared", "-fPIC", "-O2", "-Wall", "-Werror=implicit-function-declaration", "-pthread"],
                     "the FMU export library")


def probe_program() -> Path | None:
    """The compiled ``hyperstable_probe`` (a plain C host for ``hyperstable validate``), or None."""
    return _compiled(PROBE_SOURCE, "hyperstable_probe", "", ["-O1"], None)


def probe3_program() -> Path | None:
    """The compiled ``hyperstable_probe3`` (the FMI 3.0 probe of ``hyperstable validate``), or None."""
    return _compiled(PROBE3_SOURCE, "hyperstable_probe3", "", ["-std=c99", "-O1"], None)


def python_environment() -> dict:
    """What an FMU of the python backend depends on in the exporting interpreter."""
    rt = python_runtime()
    return {"prefix": sys.prefix, "base_prefix": sys.base_prefix, "version": sys.version,
            "executable": sys.executable, "lib": rt["lib"], "site": rt["path"]}


def python_runtime() -> dict:
    """The running interpreter as a C host must find it: libpython, home, site dirs."""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    lib = ""
    for name in (sysconfig.get_config_var("INSTSONAME"), sysconfig.get_config_var("LDLIBRARY")):
        # a shared libpython (libpython3.X.so[.1.0]); a static build (.a) cannot be loaded
        if name and (name.endswith(".so") or ".so." in name):
            candidate = os.path.join(libdir, name)
            if os.path.exists(candidate):
                lib = candidate
                break
    dirs = [d for d in site.getsitepackages() + [site.getusersitepackages()] if os.path.isdir(d)]
    return {"lib": lib, "home": sys.base_prefix, "version": f"{sys.version_info[0]}.{sys.version_info[1]}",
            "path": dirs}


def _copy_packages(res: Path, kind: str) -> None:
    root = Path(pythonfmu.__file__).parent
    files = [(PACKAGE_ROOT / f, res / f) for f in shipped_files(kind)]
    files += [(p, res / "pythonfmu" / p.relative_to(root)) for p in root.rglob("*.py")
              if "__pycache__" not in p.parts and "tests" not in p.relative_to(root).parts]
    for src, dest in files:
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dest)


def _model_description(res: Path, module: str, settings: dict) -> bytes:
    # the slave as the FMU will run it, on this installation's code (the same files)
    spec = importlib.util.spec_from_file_location(f"_hyperstable_export_{module}", res / f"{module}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    slave = mod.HyperstableSlave(instance_name="export", resources=str(res))
    xml = slave.to_xml({})
    return _complete_xml(xml, slave, settings)


def _complete_xml(root: Element, slave, settings: dict) -> bytes:
    root.set("guid", settings["guid"])
    root.set("generationDateAndTime", settings.get("date", root.get("generationDateAndTime")))
    cs = root.find("CoSimulation")
    for k, v in (("canHandleVariableCommunicationStepSize", "true"), ("canGetAndSetFMUstate", "true"),
                 ("canSerializeFMUstate", "true"), ("canInterpolateInputs", "false"),
                 ("canBeInstantiatedOnlyOncePerProcess", "false"), ("needsExecutionTool", "true")):
        cs.set(k, v)
    table = {v.name: v for v in slave.runtime.vars}
    units = sorted({v.unit for v in table.values() if v.unit})
    children = list(root)
    if units:
        ud = Element("UnitDefinitions")
        for u in units:
            unit = SubElement(ud, "Unit", name=u)
            if u == "s":
                SubElement(unit, "BaseUnit", s="1")
        root.insert(children.index(cs) + 1, ud)
    de = root.find("DefaultExperiment")
    if de is None:
        de = Element("DefaultExperiment")
        root.insert(list(root).index(root.find("ModelVariables")), de)
    de.set("startTime", "0.0")
    de.set("stepSize", repr(float(settings["Ts"])))
    if settings.get("stop_time"):
        de.set("stopTime", repr(float(settings["stop_time"])))
    for sv in root.find("ModelVariables"):
        var = table[sv.get("name")]
        if var.unit:
            sv[0].set("unit", var.unit)
        if sv[0].get("start") in ("inf", "-inf"):      # xs:double spells infinity INF
            sv[0].set("start", sv[0].get("start").upper())
    outputs = root.find("ModelStructure/Outputs")
    if outputs is not None:
        for u in outputs:
            u.set("dependencies", "")
    return parseString(tostring(root, "UTF-8")).toprettyxml(encoding="UTF-8")


def build_fmu(kind: str, settings: dict, out: Path | str, model_identifier: str) -> Path:
    """Write ``out/<model_identifier>.fmu`` for a runtime ``kind`` with ``settings``.

    Parameters
    ----------
    kind : str
        ``controller``, ``plant`` or ``pi``.
    settings : dict
        What the runtime reads (``Ts``, ``config``/``plant``/``pi``, ...).
    out : path
        Folder (created if missing).
    model_identifier : str
        FMI model identifier and file name.

    Returns
    -------
    Path
        The FMU written.
    """
    if not model_identifier.isidentifier():
        raise ValueError(f"name = {model_identifier!r}: an FMU model identifier must be a valid "
                         f"C/Python identifier (letters, digits, _; not starting with a digit)")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    module = f"hyperstable_{kind}_slave"
    settings = dict(settings, kind=kind, module=module, **{"class": "HyperstableSlave"},
                    model_identifier=model_identifier)
    settings["variables"] = [asdict(v) for v in table_for(settings)]
    settings["guid"] = "{" + str(uuid.UUID(settings_key(settings)[:32])) + "}"
    lib = export_library()
    with tempfile.TemporaryDirectory(prefix="hyperstable_fmu_") as tmp:
        res = Path(tmp) / "resources"
        res.mkdir()
        runtime, cls, _ = RUNTIMES[kind]
        (res / f"{module}.py").write_text(_SLAVE_SCRIPT.format(kind=kind, runtime=runtime, cls=cls))
        shutil.copy2(BRIDGE, res / BRIDGE.name)
        _copy_packages(res, kind)
        (res / "hyperstable_fmu.json").write_text(json.dumps(settings, indent=1))
        rt = python_runtime()
        if not rt["lib"]:
            warnings.warn("this Python has no shared libpython: the FMU will load only in Python hosts "
                          "(a C host would need HYPERSTABLE_PYTHON_LIB)")
        lines = [f"lib={rt['lib']}", f"home={rt['home']}", f"version={rt['version']}"]
        lines += [f"path={d}" for d in rt["path"]]
        (res / "python_runtime.txt").write_text("\n".join(lines) + "\n")
        xml = _model_description(res, module, settings)
        target = out / f"{model_identifier}.fmu"
        fd, tmp_name = tempfile.mkstemp(prefix=f".{model_identifier}.", suffix=".fmu.tmp", dir=out)
        try:
            os.fchmod(fd, file_mode())      # mkstemp makes 0600; an FMU is readable by all, as open() makes it
            with os.fdopen(fd, "wb") as fh:
                _write_zip(fh, xml, res, lib, model_identifier, module)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp_name, target)
        except BaseException:
            if os.path.exists(tmp_name):
                os.unlink(tmp_name)
            raise
    return target


def _write_zip(fh, xml: bytes, res: Path, lib: Path | None, model_identifier: str, module: str) -> None:
    with zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", xml)
        for p in sorted(res.rglob("*")):
            if p.is_file() and "__pycache__" not in p.parts:
                z.write(p, str(Path("resources") / p.relative_to(res)))
        if lib is not None:
            z.write(lib, f"binaries/linux64/{model_identifier}.so")
        else:
            warnings.warn("no C compiler: using pythonfmu's stock export library; this FMU runs "
                          "only inside Python hosts and a Python exception is fmi2Fatal there")
            stock = Path(pythonfmu.__file__).parent / "resources" / "binaries"
            for f in stock.rglob("*"):
                if f.suffix in (".so", ".dll", ".dylib"):
                    z.write(f, f"binaries/{f.parent.name}/{model_identifier}{f.suffix}")
            z.writestr("resources/slavemodule.txt", module)


def cached_fmu(kind: str, settings: dict, model_identifier: str) -> Path:
    """The FMU for these settings from the cache, exported first if it is not there.

    The cache key is the hash of the settings, of the package's code and of the
    Python environment (:func:`python_environment`), so an FMU is re-exported
    exactly when one of them changes.  The entry's content is checked against its
    recorded SHA-256 on every use; a damaged entry is exported again
    (:func:`controller_fmu.cache.cached`).
    """
    full = dict(settings, kind=kind, model_identifier=model_identifier)
    key = {"backend": "python", "code": settings_key(full), "env": python_environment()}
    return cached(key, model_identifier, lambda folder: build_fmu(kind, settings, folder, model_identifier))
