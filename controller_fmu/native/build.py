"""Build the native backend's shared libraries for linux64, win64 and darwin64.

All C files of ``controller_fmu/native/src/`` but the benchmark (``hs_bench.c``)
and the closed loop (``hs_loop.c``) are compiled into one shared library per FMI
platform:

========  ==============================================  ===========================
platform  compiler                                        file
========  ==============================================  ===========================
linux64   ``zig cc -target x86_64-linux-gnu.2.17``        ``hyperstable_native.so``
          (``$CC`` when set; else ``cc`` without zig)
win64     ``x86_64-w64-mingw32-gcc -static-libgcc``        ``hyperstable_native.dll``
          (else ``zig cc -target x86_64-windows-gnu``)
darwin64  ``zig cc -target x86_64-macos``                  ``hyperstable_native.dylib``
========  ==============================================  ===========================

``zig`` is the one of the ``ziglang`` package (``python -m ziglang cc``), which
cross-compiles offline.  The libraries are built when the package is built or
installed (``setup.py``), into ``controller_fmu/native/binaries/<platform>/``, with
``build_info.json`` beside them recording a SHA-256 of the sources and flags.

Two kinds of library, by decision.  The FMU libraries above are what an FMU ships:
they export the FMI functions and nothing else (``-fvisibility=hidden``; the FMI
headers declare ``fmi2*``/``fmi3*`` with ``visibility("default")``, so an FMI 3.0
layer needs no change here; the checks refuse any other exported name), are stripped
and name no folder of the build machine (``-ffile-prefix-map``; darwin64 records
``@rpath/hyperstable_native.dylib`` as its install name and macOS 11 as its minimum).
The *host library*, ``binaries/host/hyperstable_host.so`` (linux64, the same sources
plus ``hs_bench.c`` and the compiled closed loop ``hs_loop.c`` of ``--backend native``,
built by the linux64 compiler with the same flags but default visibility, at install
like the others), is for this machine's ctypes callers --
:func:`host_library`, the native plant registry of :mod:`.export`, closed-loop drivers
that call ``hs_*`` functions -- and is never put in an FMU.  One library for both would
either expose the project's internal symbols to every FMU host (where they can clash
with another FMU's) or hide what ctypes needs.

Every library is compiled once per source and compiler version: the build cache
(:mod:`.store`, ``<cache root>/native/<key>/``, the key a hash of the sources digest,
the flags and :func:`compiler_identity`) keeps each one that passed its checks, and a
later build -- another virtual environment, ``pip install -e .`` after ``pip install .``,
a reinstall -- copies it after checking it again (a damaged entry is rebuilt).  zig's
own caches are kept in ``<cache root>/zig``.
:func:`library_paths` checks it each time: libraries built from other sources
(a developer edited a ``.c`` file in an editable checkout) are rebuilt when a
compiler is there, and refused with a one-line message saying what to run when
not -- a stale library is never used silently.

Every build is checked (and every cache entry before it is reused): the linux64
library needs nothing but libc and libm (no Python symbol, no glibc newer than 2.17),
is stripped and exports exactly the FMI functions; the win64 DLL exports every FMI 2.0
function and imports only system DLLs; the darwin64 file is an x86_64 Mach-O dylib for
macOS 11 exporting only the FMI functions, without local or debug symbols.  The
readers of the three formats are in :mod:`.binfmt`.

Run ``python -m controller_fmu.native.build`` to (re)build, ``--check`` to report.

The FMI 2.0 headers (``fmi2Functions.h``, ``fmi2FunctionTypes.h``,
``fmi2TypesPlatform.h``) are the standard's, as fmpy ships them in its
``c-code/`` folder (fmpy is a dependency, and a build requirement): see
:func:`fmi2_include_dir`.

The plants' table (``hs_plant_table.h``: names, shapes, parameter names, ranges and
defaults, one index per parameter) is not written by hand: :func:`write_plant_table`
generates it from ``plants/plants.toml``, the declaration the Python plants read too,
whenever :func:`source_files` lists the sources (git ignores the generated file).  The
value-reference layout of every FMU kind (``hs_vr_layout.h``, by which the FMI layer
binds the description's variables to the models by position) is generated the same
way, by :func:`write_vr_layout`, from the interface tables (:mod:`.vrmap`).

This module uses the standard library (and ``tomli`` on Python 3.10) only: ``setup.py``
loads it by path before the package's dependencies are installed (it finds fmpy
without importing it); loaded so, it runs the layout generator, which reads the
interface tables, in a child Python with the checkout on its path (numpy, which they
need, is a build requirement).
"""
from __future__ import annotations

import argparse
import contextlib
import hashlib
import importlib.util
import json
import os
import platform as _pf
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:          # Python 3.10
    import tomli as tomllib


def _by_path(name: str):
    """The stdlib-only module ``name`` beside this file, loaded by path (as setup.py loads this one)."""
    path = Path(__file__).with_name(f"{name}.py")
    spec = importlib.util.spec_from_file_location(f"_hyperstable_native_{name}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


if __package__ == "controller_fmu.native":
    from controller_fmu.native import binfmt, store, tables, vrmap
else:           # loaded by path from setup.py, before the package and its dependencies are installed
    binfmt, store, tables = _by_path("binfmt"), _by_path("store"), _by_path("tables")
    vrmap = None     # the layout generator needs the package: run in a child (write_vr_layout)

elf_needed, elf_undefined, elf_defined, elf_sections = (binfmt.elf_needed, binfmt.elf_undefined,
                                                        binfmt.elf_defined, binfmt.elf_sections)
glibc_version, pe_exports, pe_imports = binfmt.glibc_version, binfmt.pe_exports, binfmt.pe_imports
macho_info, macho_min_os, macho_install_name = binfmt.macho_info, binfmt.macho_min_os, binfmt.macho_install_name
macho_symbols, macho_defined_external = binfmt.macho_symbols, binfmt.macho_defined_external

__all__ = ["PLATFORMS", "LIBRARY_NAME", "NativeBuildError", "FMI2_HEADERS", "fmi2_include_dir",
           "PLANTS_TOML", "PLANT_TABLE", "plant_table", "write_plant_table", "write_settings_header", "VR_LAYOUT",
           "write_vr_layout", "source_files", "sources_digest",
           "library_paths", "host_library", "build_libraries", "stale_platforms", "FMI2_FUNCTIONS",
           "FMI3_FUNCTIONS", "HOST", "TARGETS", "MACOS_MIN", "compiler_identity", "elf_needed", "elf_undefined", "elf_defined",
           "elf_sections", "glibc_version", "LINUX_GLIBC", "pe_exports", "pe_imports", "macho_info", "macho_min_os",
           "macho_install_name", "main"]

HERE = Path(__file__).resolve().parent
SRC_DIR = HERE / "src"
BIN_DIR = HERE / "binaries"
INFO_FILE = "build_info.json"
#: the plants' declaration (``plants/plants.toml``, beside this package in a checkout and installed)
PLANTS_TOML = HERE.parents[1] / "plants" / "plants.toml"
#: the header generated from it into the sources
PLANT_TABLE = "hs_plant_table.h"
#: the header of the value-reference layouts, generated from the interface tables (:mod:`.vrmap`)
VR_LAYOUT = "hs_vr_layout.h"
LIBRARY_NAME = "hyperstable_native"
PLATFORMS = ("linux64", "win64", "darwin64")
SUFFIX = {"linux64": ".so", "win64": ".dll", "darwin64": ".dylib"}
#: the host library: linux64, every symbol visible, for ctypes (``binaries/host/``; in no FMU)
HOST = "host"
HOST_LIBRARY_NAME = "hyperstable_host"
#: what the host library has beyond an FMU library's sources
HOST_EXTRA = ("hs_bench.c", "hs_loop.c", "hs_loop.h")
#: what ``build_libraries`` can build
TARGETS = PLATFORMS + (HOST,)
#: files of src/ that are not part of the FMU library (the benchmark; the closed loop of ``--backend native``,
#: in the host library only)
EXCLUDED = HOST_EXTRA
INFO_VERSION = 1
#: the FMI 2.0 headers the sources include (from fmpy's ``c-code/``)
FMI2_HEADERS = ("fmi2FunctionTypes.h", "fmi2Functions.h", "fmi2TypesPlatform.h")
#: the source file of the FMI 2.0 layer; a library built with it must export every FMI function
FMI_LAYER = "fmi2_cosim.c"

# -ffp-contract=off: no fused multiply-add anywhere, so every platform rounds as numpy does
COMMON_FLAGS = ("-std=c99", "-O2", "-ffp-contract=off")
# linux64 against glibc 2.17 (2012): the library then loads on any glibc >= 2.17, not only on
# the build machine's (Debian 12's cc links exp/log/pow of GLIBC_2.29)
LINUX_GLIBC = (2, 17)
#: the oldest macOS the darwin64 library loads on (Big Sur, 2020; the first with arm64 too)
MACOS_MIN = (11, 0)
ZIG_TARGET = {"linux64": "x86_64-linux-gnu.%d.%d" % LINUX_GLIBC, "win64": "x86_64-windows-gnu",
              "darwin64": "x86_64-macos.%d.%d" % MACOS_MIN}
#: the names an FMU library may export: the FMI 2.0 and FMI 3.0 functions
FMI_EXPORT = re.compile(r"^fmi[23][A-Z]\w*$")

#: the FMI 2.0 functions a co-simulation FMU exports (fmi2Functions.h)
FMI2_FUNCTIONS = (
    "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate",
    "fmi2FreeInstance", "fmi2SetupExperiment", "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset", "fmi2GetReal", "fmi2GetInteger",
    "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean",
    "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate",
    "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative", "fmi2EnterEventMode", "fmi2NewDiscreteStates",
    "fmi2EnterContinuousTimeMode", "fmi2CompletedIntegratorStep", "fmi2SetTime",
    "fmi2SetContinuousStates", "fmi2GetDerivatives", "fmi2GetEventIndicators",
    "fmi2GetContinuousStates", "fmi2GetNominalsOfContinuousStates",
    "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives", "fmi2DoStep",
    "fmi2CancelStep", "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus", "fmi2GetStringStatus",
)

#: the FMI 3.0 functions (fmi3Functions.h): the FMI 3.0 layer (fmi3_*.c) in the same library
FMI3_FUNCTIONS = (
    "fmi3GetVersion", "fmi3SetDebugLogging", "fmi3InstantiateModelExchange", "fmi3InstantiateCoSimulation",
    "fmi3InstantiateScheduledExecution", "fmi3FreeInstance", "fmi3EnterInitializationMode",
    "fmi3ExitInitializationMode", "fmi3EnterEventMode", "fmi3Terminate", "fmi3Reset", "fmi3GetFloat32",
    "fmi3GetFloat64", "fmi3GetInt8", "fmi3GetUInt8", "fmi3GetInt16", "fmi3GetUInt16", "fmi3GetInt32",
    "fmi3GetUInt32", "fmi3GetInt64", "fmi3GetUInt64", "fmi3GetBoolean", "fmi3GetString", "fmi3GetBinary",
    "fmi3GetClock", "fmi3SetFloat32", "fmi3SetFloat64", "fmi3SetInt8", "fmi3SetUInt8", "fmi3SetInt16",
    "fmi3SetUInt16", "fmi3SetInt32", "fmi3SetUInt32", "fmi3SetInt64", "fmi3SetUInt64", "fmi3SetBoolean",
    "fmi3SetString", "fmi3SetBinary", "fmi3SetClock", "fmi3GetNumberOfVariableDependencies",
    "fmi3GetVariableDependencies", "fmi3GetFMUState", "fmi3SetFMUState", "fmi3FreeFMUState",
    "fmi3SerializedFMUStateSize", "fmi3SerializeFMUState", "fmi3DeserializeFMUState",
    "fmi3GetDirectionalDerivative", "fmi3GetAdjointDerivative", "fmi3EnterConfigurationMode",
    "fmi3ExitConfigurationMode", "fmi3GetIntervalDecimal", "fmi3GetIntervalFraction",
    "fmi3GetShiftDecimal", "fmi3GetShiftFraction", "fmi3SetIntervalDecimal", "fmi3SetIntervalFraction",
    "fmi3SetShiftDecimal", "fmi3SetShiftFraction", "fmi3EvaluateDiscreteStates",
    "fmi3UpdateDiscreteStates", "fmi3EnterContinuousTimeMode", "fmi3CompletedIntegratorStep",
    "fmi3SetTime", "fmi3SetContinuousStates", "fmi3GetContinuousStateDerivatives",
    "fmi3GetEventIndicators", "fmi3GetContinuousStates", "fmi3GetNominalsOfContinuousStates",
    "fmi3GetNumberOfEventIndicators", "fmi3GetNumberOfContinuousStates", "fmi3EnterStepMode",
    "fmi3GetOutputDerivatives", "fmi3DoStep", "fmi3ActivateModelPartition",
)

#: shared objects a linux64 library may need, and DLLs a win64 one may import
LINUX_ALLOWED = ("libc.so.6", "libm.so.6")
WIN_SYSTEM_DLL = re.compile(r"^(kernel32|msvcrt|ucrtbase|api-ms-win-[a-z0-9-]+|ntdll)\.dll$", re.I)


class NativeBuildError(RuntimeError):
    """A native library cannot be built, is stale, or failed its checks."""


# ------------------------------------------------------------------ sources
def fmi2_include_dir() -> Path:
    """The folder of the FMI 2.0 headers: the ``c-code/`` of the installed fmpy.

    fmpy is located without being imported (``importlib.util.find_spec``), so this
    works in the isolated build environment of ``pip install`` too.

    Raises
    ------
    NativeBuildError
        One line: fmpy is not installed, or its ``c-code/`` lacks a header.
    """
    spec = importlib.util.find_spec("fmpy")
    if spec is None or not spec.submodule_search_locations:
        raise NativeBuildError("the FMI 2.0 headers come from fmpy, which is not installed here; "
                               "run `pip install fmpy`")
    inc = Path(list(spec.submodule_search_locations)[0]) / "c-code"
    missing = [h for h in FMI2_HEADERS if not (inc / h).is_file()]
    if missing:
        raise NativeBuildError(f"fmpy's FMI 2.0 header(s) {', '.join(missing)} are missing from {inc}; "
                               f"reinstall fmpy (pip install --force-reinstall fmpy)")
    return inc


def _include(include_dir: Path | None) -> Path:
    return fmi2_include_dir() if include_dir is None else Path(include_dir)


def _c_string(s: str) -> str:
    if not re.fullmatch(r"[A-Za-z0-9_ ().,+-]*", s):
        raise NativeBuildError(f"plants.toml: {s!r} cannot be a C string of the plant table")
    return f'"{s}"'


def plant_table(toml_text: str) -> str:
    """The C header ``hs_plant_table.h`` for the declaration ``toml_text`` (plants.toml).

    Per plant, in the declaration's order: ``HS_PLANT_<NAME>``, its index in the registry
    (``HS_PLANT_COUNT`` of them; the zoo's, ``zoo = true``, last, from
    ``HS_PLANT_ZOO_FIRST``), ``HS_P_<plant>_<parameter>``, the index of each parameter in
    the plant's parameter vector, and -- where ``HS_PLANT_TABLE_DEFINE`` is defined before
    the include -- ``hs_plant_table[]``, the ``hs_plant_info`` entries.

    Raises
    ------
    NativeBuildError
        One line: the declaration is not valid TOML or not of the expected form.
    """
    try:
        decl = tomllib.loads(toml_text)
    except tomllib.TOMLDecodeError as exc:
        raise NativeBuildError(f"plants.toml is not valid TOML: {exc}") from None
    names = list(decl)
    zoo = [bool(decl[n].get("zoo", False)) for n in names]
    if zoo != sorted(zoo) or not any(zoo):
        raise NativeBuildError("plants.toml: the zoo's plants (zoo = true) must follow the others")
    first_zoo = names[zoo.index(True)]
    head = ["/* hs_plant_table.h -- GENERATED by controller_fmu/native/build.py from plants/plants.toml;",
            " * do not edit (edit plants.toml).  The registry's plants in order, the index of each",
            " * parameter in its plant's vector and, with HS_PLANT_TABLE_DEFINE, the hs_plant_info table. */",
            "#ifndef HS_PLANT_TABLE_H", "#define HS_PLANT_TABLE_H", "", '#include "hs_plants.h"', "",
            "enum {", *[f"    HS_PLANT_{n.upper()}," for n in names], "    HS_PLANT_COUNT", "};",
            f"#define HS_PLANT_ZOO_FIRST HS_PLANT_{first_zoo.upper()}", ""]
    body = ["#ifdef HS_PLANT_TABLE_DEFINE", "#include <math.h>", ""]
    entries = []
    for n in names:
        e = decl[n]
        try:
            params = e["params"]
            nu, ny, disc = int(e["n_u"]), int(e["n_y"]), 1 if e["discrete"] else 0
            cls, pcls = _c_string(e["class"]), _c_string(e["params_class"])
            spec = [(k, float(v["default"]), float(v.get("low", float("-inf"))), float(v.get("high", float("inf"))))
                    for k, v in params.items()]
        except (KeyError, TypeError, ValueError) as exc:
            raise NativeBuildError(f"plants.toml [{n}] lacks or misstates {exc}") from None
        if not re.fullmatch(r"[a-z][a-z0-9_]*", n) or not all(re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", k)
                                                               for k, *_ in spec):
            raise NativeBuildError(f"plants.toml [{n}]: a plant or parameter name is not a C identifier")
        head.append("enum { " + ", ".join(f"HS_P_{n}_{k}" for k, *_ in spec) + " };")
        # the parameter vector of the plant block holds HS_PLANT_MAX_PARAMS (hs_plants.h)
        head.append(f"typedef char hs_params_fit_{n}[{len(spec)} <= HS_PLANT_MAX_PARAMS ? 1 : -1];")
        body += [f"static const char *const hs_names_{n}[] = {{{', '.join(_c_string(k) for k, *_ in spec)}}};",
                 f"static const double hs_low_{n}[] = {{{', '.join(tables.c_double(lo) for _, _, lo, _ in spec)}}};",
                 f"static const double hs_high_{n}[] = {{{', '.join(tables.c_double(hi) for *_, hi in spec)}}};",
                 f"static const double hs_default_{n}[] = {{{', '.join(tables.c_double(d) for _, d, *_ in spec)}}};"]
        entries.append(f"    {{{_c_string(n)}, {nu}, {ny}, {disc}, {len(spec)}, hs_names_{n}, hs_low_{n}, "
                       f"hs_high_{n}, hs_default_{n}, {cls}, {pcls}}},")
    body += ["", "static const hs_plant_info hs_plant_table[HS_PLANT_COUNT] = {", *entries, "};",
             "#endif /* HS_PLANT_TABLE_DEFINE */"]
    return "\n".join(head + [""] + body + ["", "#endif /* HS_PLANT_TABLE_H */", ""])


def write_plant_table(src_dir: Path = SRC_DIR, toml_path: Path = PLANTS_TOML) -> Path:
    """Write ``src_dir/hs_plant_table.h`` from ``toml_path`` unless it already holds that text
    (atomically: a reader never sees half a header).  Returns its path."""
    out = Path(src_dir) / PLANT_TABLE
    try:
        text = plant_table(Path(toml_path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise NativeBuildError(f"cannot read the plants' declaration {toml_path}: {exc.strerror}") from None
    try:
        return tables.write_if_changed(out, text)
    except OSError as exc:
        raise NativeBuildError(f"cannot write the plant table {out} (plants.toml changed since it was "
                               f"generated): {exc.strerror}") from None


def write_settings_header(src_dir: Path = SRC_DIR) -> Path:
    """Write ``src_dir/hs_settings.h`` from the controller's ``settings.toml``
    (:func:`controller_fmu.native.tables.write_settings_header`)."""
    try:
        return tables.write_settings_header(src_dir)
    except ValueError as exc:
        raise NativeBuildError(str(exc)) from None


def write_vr_layout(src_dir: Path = SRC_DIR) -> Path:
    """Write ``src_dir/hs_vr_layout.h`` from the interface tables unless it already holds
    that text (:func:`.vrmap.write_layout_header`).  Loaded by path (``setup.py``), this
    module runs the generator as ``python -m controller_fmu.native.vrmap`` with the
    checkout on the child's path.  Returns its path.

    Raises
    ------
    NativeBuildError
        One line: an interface table does not fold into a layout, or the child failed.
    """
    if vrmap is not None:
        try:
            return vrmap.write_layout_header(src_dir)
        except vrmap.LayoutError as exc:
            raise NativeBuildError(f"the value-reference layout cannot be generated: {exc}") from None
    root = HERE.parents[1]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(root), os.environ.get("PYTHONPATH")])))
    proc = subprocess.run([sys.executable, "-m", "controller_fmu.native.vrmap", str(src_dir)], cwd=root, env=env,
                          capture_output=True, text=True)
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise NativeBuildError(f"the value-reference layout cannot be generated: {last}")
    return Path(src_dir) / VR_LAYOUT


def source_files(src_dir: Path = SRC_DIR) -> list[Path]:
    """The library's C sources, then its headers (sorted): what an FMU's ``sources/`` holds.

    The generated headers are brought up to date first (:func:`write_plant_table` from the
    ``plants/plants.toml`` beside the package and :func:`write_vr_layout` from the interface
    tables, when ``src_dir`` is the package's or lacks them).

    Parameters
    ----------
    src_dir : Path
        Folder of the sources (default: the package's ``native/src``).

    Returns
    -------
    list of Path
        ``*.c`` and ``*.h`` but :data:`EXCLUDED`, the C files first.
    """
    src_dir = Path(src_dir)
    own = src_dir.resolve() == SRC_DIR.resolve()
    if own or not (src_dir / PLANT_TABLE).is_file():
        write_plant_table(src_dir)
    if own or not (src_dir / tables.SETTINGS_HEADER).is_file():
        write_settings_header(src_dir)
    if (own and vrmap is not None) or not (src_dir / VR_LAYOUT).is_file():
        write_vr_layout(src_dir)
    c = sorted(p for p in src_dir.glob("*.c") if p.name not in EXCLUDED)
    h = sorted(p for p in src_dir.glob("*.h") if p.name not in EXCLUDED)
    return c + h


def _tool_flags(target: str) -> list[str]:
    """Flags of a target's compiler and linker, beyond :data:`COMMON_FLAGS`.

    The FMU libraries keep every symbol hidden but the FMI functions, which the FMI
    headers declare with ``visibility("default")`` (``-fvisibility=hidden``), and are
    stripped (``-s``; darwin64 also drops its local symbols, ``-Wl,-x``, and records
    ``@rpath/...`` as its install name instead of the build folder's path). The host
    library keeps default visibility: ctypes calls its ``hs_*`` functions.
    """
    if target in ("linux64", HOST):
        hidden = ["-fvisibility=hidden"] if target == "linux64" else []
        return ["-fPIC", "-shared", "-Wl,-Bsymbolic", "-Wl,--no-undefined", *hidden, "-s"]
    if target == "win64":
        return ["-shared", "-static-libgcc", "-s"]
    return ["-fPIC", "-shared", "-fvisibility=hidden", "-s", "-Wl,-x",
            f"-Wl,-install_name,@rpath/{LIBRARY_NAME}{SUFFIX['darwin64']}"]


def _platform_of(target: str) -> str:
    """The FMI platform a target's binary is for (the host library: linux64)."""
    return "linux64" if target == HOST else target


def _extra(target: str, src_dir: Path) -> list[Path]:
    """The files of :data:`HOST_EXTRA` (C files and headers) when ``target`` is the host library."""
    return [src_dir / name for name in HOST_EXTRA if (src_dir / name).is_file()] if target == HOST else []


def _c_sources(target: str, sources: list[Path]) -> list[Path]:
    c = [p for p in sources if p.suffix == ".c"]
    return c + [p for p in _extra(target, sources[0].parent) if p.suffix == ".c"]


def sources_digest(platform: str, src_dir: Path = SRC_DIR, include_dir: Path | None = None) -> str:
    """SHA-256 of everything a target's library is built from: the sources, the FMI
    headers (``include_dir``, default :func:`fmi2_include_dir`) and the flags (not the
    compiler: two machines give the same digest). ``platform`` is one of
    :data:`PLATFORMS` or :data:`HOST`."""
    headers = [_include(include_dir) / name for name in FMI2_HEADERS]
    h = hashlib.sha256()
    # the zig target is part of what is built (its glibc or macOS version), not of the compiler
    target = ZIG_TARGET.get(_platform_of(platform), "")
    h.update(f"v{INFO_VERSION} {platform} {target} {' '.join(COMMON_FLAGS)} {' '.join(_tool_flags(platform))}\n"
             .encode())
    sources = source_files(src_dir)
    extra_headers = [p for p in _extra(platform, Path(src_dir)) if p.suffix != ".c"]
    for p in _c_sources(platform, sources) + [p for p in sources if p.suffix != ".c"] + extra_headers + headers:
        h.update(f"{p.parent.name}/{p.name}\n".encode())
        h.update(hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()


# ---------------------------------------------------------------- compilers
def _zig() -> list[str] | None:
    if importlib.util.find_spec("ziglang") is not None:
        return [sys.executable, "-m", "ziglang", "cc"]
    z = shutil.which("zig")
    return [z, "cc"] if z else None


def _compiler(platform: str) -> list[str] | None:
    """The command that compiles for ``platform`` here, None when there is none."""
    if platform == HOST:
        return _compiler("linux64") if _host_is_linux64() else None
    if platform == "linux64":
        native = _host_is_linux64()
        if native and os.environ.get("CC"):
            return [os.environ["CC"]]
        zig = _zig()
        if zig:
            return zig + ["-target", ZIG_TARGET[platform]]
        cc = shutil.which("cc") or shutil.which("gcc")
        return [cc] if native and cc else None
    if platform == "win64":
        mingw = shutil.which("x86_64-w64-mingw32-gcc")
        if mingw:
            return [mingw]
        zig = _zig()
        return zig + ["-target", ZIG_TARGET[platform]] if zig else None
    if platform == "darwin64":
        zig = _zig()
        return zig + ["-target", ZIG_TARGET[platform]] if zig else None
    raise ValueError(f"platform = {platform!r} is unknown; allowed: {', '.join(PLATFORMS)}")


def _host_is_linux64() -> bool:
    return sys.platform.startswith("linux") and _pf.machine() in ("x86_64", "AMD64")


def _compiler_name(platform: str) -> str:
    cc = _compiler(platform) or ["none"]
    return f"zig cc -target {cc[-1]}" if "-target" in cc else Path(cc[0]).name


_IDENTITY: dict = {}


def compiler_identity(platform: str) -> str:
    """The compiler of ``platform`` with its version, as the build cache's key records it:
    ``zig 0.13.0 cc -target x86_64-macos.11.0``, ``x86_64-w64-mingw32-gcc (GCC) 12-win32
    x86_64-w64-mingw32``; the version is asked once per process."""
    cc = _compiler(platform)
    if cc is None:
        return "none"
    base = tuple(cc[:-2]) if "-target" in cc else (cc[0],)
    if base not in _IDENTITY:
        if "-target" in cc:    # [..., zig-or-ziglang, "cc"]: the same program answers "version"
            cmds = [list(base[:-1]) + ["version"]]
        else:
            cmds = [[cc[0], "--version"], [cc[0], "-dumpmachine"]]
        words = []
        for cmd in cmds:
            try:
                out = subprocess.run(cmd, capture_output=True, text=True, timeout=120).stdout
            except (OSError, subprocess.SubprocessError):
                out = ""
            words.append((out.strip().splitlines() or ["unknown"])[0].strip())
        _IDENTITY[base] = ("zig " if "-target" in cc else "") + " ".join(words)
    return _IDENTITY[base] + (f" cc -target {cc[-1]}" if "-target" in cc else "")


def _what_to_install(platform: str) -> str:
    return {"linux64": "a C compiler (cc) or the ziglang package",
            "win64": "x86_64-w64-mingw32-gcc (Debian: gcc-mingw-w64-x86-64) or the ziglang package",
            "darwin64": "the ziglang package (pip install ziglang)"}[_platform_of(platform)]


def _compile(target: str, sources: list[Path], out: Path, include_dir: Path, env: dict) -> None:
    cc = _compiler(target)
    if cc is None:
        raise NativeBuildError(f"cannot build the {target} native library: no compiler; "
                               f"install {_what_to_install(target)}")
    src_dir = sources[0].parent
    # the binaries name the sources relative to their folders, never the build machine's paths
    prefix_maps = [f"-ffile-prefix-map={src_dir}=src", f"-ffile-prefix-map={include_dir}=include"]
    cmd = cc + list(COMMON_FLAGS) + _tool_flags(target) + prefix_maps + [
        f"-I{src_dir}", f"-I{include_dir}", "-o", str(out)] + [str(p) for p in _c_sources(target, sources)]
    if _platform_of(target) != "darwin64":
        cmd.append("-lm")
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if proc.returncode != 0 or not out.exists():
        first = (proc.stderr.strip().splitlines() or ["(no output)"])
        errors = [ln for ln in first if "error" in ln.lower()] or first
        raise NativeBuildError(f"building the {target} native library failed ({' '.join(cc[-3:])}): "
                               f"{errors[0].strip()}")


# ------------------------------------------------------------------- checks
def _check_exports(path: Path, exported: list[str], has_fmi: bool, allowed=()) -> None:
    """An FMU library defines the FMI functions and nothing else a host could look up."""
    if not has_fmi:
        return
    foreign = [s for s in exported if not FMI_EXPORT.match(s) and s not in allowed]
    if foreign:
        raise NativeBuildError(f"{path.name} exports {', '.join(foreign[:5])}{' ...' if len(foreign) > 5 else ''}"
                               f"; allowed: the fmi2*/fmi3* functions only")
    missing = [f for f in FMI2_FUNCTIONS if f not in exported]
    if missing:
        raise NativeBuildError(f"{path.name} does not export {', '.join(missing[:5])}"
                               f"{' ...' if len(missing) > 5 else ''} ({len(missing)} FMI functions)")


def _check_linux64(path: Path, has_fmi: bool = True, fmu: bool = True) -> None:
    needed = elf_needed(path)
    extra = [n for n in needed if n not in LINUX_ALLOWED and not n.startswith("ld-linux")]
    if extra:
        raise NativeBuildError(f"{path.name} needs {', '.join(extra)}; allowed: {', '.join(LINUX_ALLOWED)}")
    zig = _compiler_name("linux64").startswith("zig")
    for sym in elf_undefined(path):
        if sym.endswith("(weak)"):
            continue
        if sym.startswith("Py") or "@GLIBC_" not in sym:
            raise NativeBuildError(f"{path.name} needs the symbol {sym}, which is not from libc/libm")
        if zig and glibc_version(sym) > LINUX_GLIBC:
            raise NativeBuildError(f"{path.name} needs {sym}, newer than the glibc "
                                   f"{'.'.join(map(str, LINUX_GLIBC))} it is built for")
    debug = [s for s in elf_sections(path) if s == ".symtab" or s.startswith(".debug")]
    if debug:
        raise NativeBuildError(f"{path.name} is not stripped (sections {', '.join(debug)})")
    if fmu:
        _check_exports(path, elf_defined(path), has_fmi)


def _check_host(path: Path, has_fmi: bool = True) -> None:
    _check_linux64(path, has_fmi, fmu=False)


def _check_win64(path: Path, has_fmi: bool = True) -> None:
    if not has_fmi:
        return
    machine, names = pe_exports(path)
    if machine != 0x8664:
        raise NativeBuildError(f"{path.name} is for machine {machine:#x}; expected: 0x8664 (x86-64)")
    missing = [f for f in FMI2_FUNCTIONS + FMI3_FUNCTIONS if f not in names]
    if missing:
        raise NativeBuildError(f"{path.name} does not export {', '.join(missing[:5])}"
                               f"{' ...' if len(missing) > 5 else ''} ({len(missing)} FMI functions)")
    bad = [d for d in pe_imports(path) if not WIN_SYSTEM_DLL.match(d)]
    if bad:
        raise NativeBuildError(f"{path.name} imports {', '.join(bad)}; allowed: system DLLs only")


def _check_darwin64(path: Path, has_fmi: bool = True) -> None:
    magic, cpu, ftype = macho_info(path)
    if (magic, cpu, ftype) != (0xFEEDFACF, 0x01000007, 6):
        raise NativeBuildError(f"{path.name} is not an x86_64 Mach-O dylib "
                               f"(magic {magic:#x}, cputype {cpu:#x}, filetype {ftype})")
    try:
        minos, name = macho_min_os(path), macho_install_name(path)
        symbols = macho_symbols(path)
    except ValueError as exc:
        raise NativeBuildError(f"{path.name}: {exc}") from None
    if minos[:2] != MACOS_MIN:
        raise NativeBuildError(f"{path.name} declares macOS {'.'.join(map(str, minos))} as its minimum; "
                               f"expected: {'.'.join(map(str, MACOS_MIN))}")
    if not name.startswith("@rpath/"):
        raise NativeBuildError(f"{path.name} records the install name {name}; expected: @rpath/...")
    local = [n for n, t in symbols if t & 0xE0 or not t & 0x01]   # debug entries, local symbols
    if local:
        raise NativeBuildError(f"{path.name} is not stripped ({len(local)} local or debug symbols, "
                               f"{local[0]} first)")
    # Mach-O names carry a leading underscore; every dylib defines the linker's two
    _check_exports(path, [n[1:] for n in macho_defined_external(path)], has_fmi,
                   allowed=("_mh_dylib_header", "__dso_handle"))


def _has_fmi(sources: list[Path]) -> bool:
    """The FMI layer is among the sources (without it, a library of the models only)."""
    return any(p.name == FMI_LAYER for p in sources)


_CHECKS = {"linux64": _check_linux64, "win64": _check_win64, "darwin64": _check_darwin64, HOST: _check_host}


# -------------------------------------------------------------------- build
def _lib_path(out_dir: Path, platform: str) -> Path:
    if platform == HOST:
        return Path(out_dir) / HOST / (HOST_LIBRARY_NAME + SUFFIX["linux64"])
    return Path(out_dir) / platform / (LIBRARY_NAME + SUFFIX[platform])


def _read_info(out_dir: Path) -> dict:
    try:
        info = json.loads((Path(out_dir) / INFO_FILE).read_text())
    except (OSError, ValueError):
        return {}
    return info if isinstance(info, dict) and info.get("version") == INFO_VERSION else {}


def _record(out_dir: Path, platform: str, entry: dict) -> None:
    """Record ``entry`` (file, sha256 of the sources, compiler) for ``platform`` in build_info.json
    (atomically)."""
    plats = _read_info(out_dir).get("platforms", {})
    plats[platform] = entry
    staging = Path(out_dir) / f"{INFO_FILE}.{os.getpid()}.{threading.get_ident()}.tmp"
    staging.write_text(json.dumps({"version": INFO_VERSION, "platforms": plats}, indent=1, sort_keys=True) + "\n")
    os.replace(staging, Path(out_dir) / INFO_FILE)


def _install_file(src: Path, dest: Path) -> None:
    """Copy ``src`` to ``dest`` atomically, readable by all (0755 under the usual umask)."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    staging = dest.with_name(dest.name + f".{os.getpid()}.{threading.get_ident()}.tmp")
    shutil.copyfile(src, staging)
    os.chmod(staging, store.file_mode(executable=True))
    os.replace(staging, dest)


def build_libraries(out_dir: Path = BIN_DIR, platforms=PLATFORMS, src_dir: Path = SRC_DIR,
                    include_dir: Path | None = None, log=None) -> dict:
    """Compile the library for each of ``platforms`` into ``out_dir/<platform>/`` and check it.

    Each library comes from the build cache (:mod:`.store`, area ``native``) when it holds
    one for the same sources digest and compiler identity (:func:`compiler_identity`)
    that passes the checks again; otherwise it is compiled in a temporary folder of the
    cache, checked, and kept there. It is then copied into place atomically and
    ``build_info.json`` records its sources' digest. zig's own caches are kept in the
    cache root too (:func:`.store.zig_cache_env`).

    Parameters
    ----------
    out_dir : Path
        Destination (default: the package's ``native/binaries``).
    platforms : iterable of str
        Some of ``linux64``, ``win64``, ``darwin64`` and :data:`HOST`.
    src_dir, include_dir : Path
        The C sources and the FMI 2.0 headers (default :func:`fmi2_include_dir`).
    log : callable, optional
        ``log(line)`` gets one line per library: compiled (with the time it took) or reused.

    Returns
    -------
    dict
        ``platform -> Path`` of each library built.

    Raises
    ------
    NativeBuildError
        One line: which platform, and the compiler's first error or what to install.
    """
    out_dir, src_dir, include_dir = Path(out_dir), Path(src_dir), _include(include_dir)
    sources = source_files(src_dir)
    if not any(p.suffix == ".c" for p in sources):
        raise NativeBuildError(f"no C sources in {src_dir}")
    built = {}
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="hs-native-") as tmp:
        env = store.zig_cache_env(os.environ, Path(tmp) / "zig")
        for platform in platforms:
            if platform not in TARGETS:
                raise NativeBuildError(f"platform = {platform!r} is unknown; allowed: {', '.join(TARGETS)}")
            built[platform] = _build_one(out_dir, platform, sources, include_dir, env, log)
    return built


def _build_one(out_dir: Path, target: str, sources: list[Path], include_dir: Path, env: dict, log) -> Path:
    digest = sources_digest(target, sources[0].parent, include_dir)
    name = _lib_path(out_dir, target).name
    has_fmi = _has_fmi(sources)
    key = {"target": target, "sources": digest, "compiler": compiler_identity(target)}
    start = time.monotonic()

    def build(folder: Path) -> None:
        _compile(target, sources, folder / name, include_dir, env)

    def verify(folder: Path) -> None:
        _CHECKS[target](folder / name, has_fmi)

    with store.entry("native", key, build, verify) as (folder, reused):
        dest = _lib_path(out_dir, target)
        _install_file(folder / name, dest)
    _record(out_dir, target, {"file": f"{dest.parent.name}/{dest.name}", "sha256": digest,
                              "compiler": _compiler_name(target)})
    if log is not None:
        how = f"reused from the build cache ({folder})" if reused else \
            f"compiled in {time.monotonic() - start:.0f} s ({key['compiler']})"
        log(f"hyperstable: {target} native library {how}")
    return dest


def stale_platforms(out_dir: Path = BIN_DIR, platforms=PLATFORMS, src_dir: Path = SRC_DIR,
                    include_dir: Path | None = None) -> dict:
    """``platform -> reason`` for each library that is missing or built from other sources."""
    info = _read_info(out_dir).get("platforms", {})
    out = {}
    for platform in platforms:
        lib = _lib_path(out_dir, platform)
        if not lib.exists():
            out[platform] = "missing"
        elif info.get(platform, {}).get("sha256") != sources_digest(platform, src_dir, include_dir):
            out[platform] = "stale (the sources changed since it was built)"
    return out


def _ensure(out_dir: Path, platform: str, reason: str, required: bool, rebuild: bool, src_dir: Path,
            include_dir: Path | None) -> bool:
    """Rebuild a stale or missing library when possible; False when a missing, optional one is
    left out; raises when it must be there or is stale."""
    stale = reason != "missing"
    if rebuild and _compiler(platform) is not None:
        try:
            build_libraries(out_dir, [platform], src_dir, include_dir)
            return True
        except (NativeBuildError, OSError) as exc:
            if stale or required:
                raise NativeBuildError(f"the {platform} native library is {reason} and rebuilding it "
                                       f"failed: {exc}") from None
    elif stale or required:
        where = "" if out_dir.resolve() == BIN_DIR.resolve() else f" --out {out_dir}"
        raise NativeBuildError(
            f"the {platform} native library in {out_dir} is {reason}; run "
            f"`{Path(sys.executable).name} -m controller_fmu.native.build{where}` with "
            f"{_what_to_install(platform)} available")
    return False


def library_paths(out_dir: Path = BIN_DIR, required=("linux64",), rebuild: bool = True,
                  src_dir: Path = SRC_DIR, include_dir: Path | None = None) -> dict:
    """The native FMU libraries, fresh: ``{'linux64': Path, 'win64': Path, 'darwin64': Path}``.

    A library built from other sources than today's is rebuilt (``rebuild``, when a
    compiler is there) or refused; a missing one is built when a compiler is there,
    and left out otherwise unless it is ``required``.

    Parameters
    ----------
    out_dir : Path
        Where the libraries are (default: the installed package's).
    required : iterable of str
        Platforms that must be there (default linux64; pass ``PLATFORMS`` for all three).
    rebuild : bool
        Rebuild stale or missing libraries when a compiler is available.

    Returns
    -------
    dict
        ``platform -> Path``, in the order linux64, win64, darwin64.

    Raises
    ------
    NativeBuildError
        One line naming the platform and the command to run.
    """
    out_dir = Path(out_dir)
    required = tuple(required)
    bad = stale_platforms(out_dir, PLATFORMS, src_dir, include_dir)
    skip = {p for p, reason in bad.items()
            if not _ensure(out_dir, p, reason, p in required, rebuild, src_dir, include_dir)}
    return {p: _lib_path(out_dir, p) for p in PLATFORMS if p not in skip}


def host_library(out_dir: Path = BIN_DIR, rebuild: bool = True, src_dir: Path = SRC_DIR,
                 include_dir: Path | None = None) -> Path | None:
    """The host library (every ``hs_*`` function, for ctypes; never put in an FMU), fresh; None
    when this host has none (not linux x86_64, or no compiler for a missing one).

    Raises
    ------
    NativeBuildError
        One line when it is stale and cannot be rebuilt.
    """
    if not _host_is_linux64():
        return None
    out_dir = Path(out_dir)
    reason = stale_platforms(out_dir, [HOST], src_dir, include_dir).get(HOST)
    if reason is not None and not _ensure(out_dir, HOST, reason, False, rebuild, src_dir, include_dir):
        return None
    return _lib_path(out_dir, HOST)


def build_for_install(out_dir: Path, log=print) -> dict:
    """What ``setup.py`` runs: every library that can be built here, linux64 required.

    A library already fresh in ``out_dir`` and built by the compiler that would build it
    now (linux64: zig for glibc 2.17, not an earlier ``cc`` build) is kept; the others
    come from the build cache or are compiled (:func:`build_libraries`, one ``log`` line
    each, with the time). A platform without a compiler is skipped with a message (the
    FMU then lacks that binary); a failing linux64 build raises.
    """
    out_dir = Path(out_dir)
    built = {}
    for platform in TARGETS:
        recorded = _read_info(out_dir).get("platforms", {}).get(platform, {}).get("compiler")
        if platform not in stale_platforms(out_dir, [platform]) and recorded == _compiler_name(platform):
            built[platform] = _lib_path(out_dir, platform)
            log(f"hyperstable: {platform} native library up to date in {out_dir}")
            continue
        if platform == HOST and not _host_is_linux64():
            continue
        try:
            built.update(build_libraries(out_dir, [platform], log=log))
        except NativeBuildError as exc:
            if platform == "linux64":
                raise
            log(f"hyperstable: {exc}; the native FMUs will have no {platform} binary")
    return built



def main(argv=None) -> int:
    """``python -m controller_fmu.native.build [--out DIR] [--platform P ...] [--check]``."""
    ap = argparse.ArgumentParser(prog="python -m controller_fmu.native.build",
                                 description="(re)build the native FMU libraries")
    ap.add_argument("--out", type=Path, default=BIN_DIR, help="destination (default: the package's)")
    ap.add_argument("--platform", action="append", choices=TARGETS,
                    help="platform to build (repeatable; default: all three and the host library)")
    ap.add_argument("--check", action="store_true", help="only report which libraries are stale")
    args = ap.parse_args(argv)
    platforms = args.platform or list(TARGETS)
    if args.check:
        bad = stale_platforms(args.out, platforms)
        for p in platforms:
            print(f"{p}: {bad.get(p, 'fresh')}")
        return 1 if bad else 0
    try:
        for p, path in build_libraries(args.out, platforms).items():
            print(f"{p}: {path}")
    except NativeBuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
