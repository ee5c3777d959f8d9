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
:func:`library_paths` checks it each time: libraries built from other sources
(a developer edited a ``.c`` file in an editable checkout) are rebuilt when a
compiler is there, and refused with a one-line message saying what to run when
not -- a stale library is never used silently.

Every build is checked: the linux64 library needs nothing but libc and libm (no
Python symbol), the win64 DLL exports every FMI 2.0 function and imports only
system DLLs, the darwin64 file is an x86_64 Mach-O dylib.

The host library (:func:`host_library`, ``binaries/host/<platform>/``) holds the
models and the closed loop ``hs_loop.c`` for the Python process itself
(``--backend native``, through ctypes): it is built on first use, by the same
compiler with the same flags, and is never put into an FMU.

Run ``python -m controller_fmu.native.build`` to (re)build, ``--check`` to report.

The FMI 2.0 headers (``fmi2Functions.h``, ``fmi2FunctionTypes.h``,
``fmi2TypesPlatform.h``) are the standard's, as fmpy ships them in its
``c-code/`` folder (fmpy is a dependency, and a build requirement): see
:func:`fmi2_include_dir`.

The plants' table (``hs_plant_table.h``: names, shapes, parameter names, ranges and
defaults, one index per parameter) is not written by hand: :func:`write_plant_table`
generates it from ``plants/plants.toml``, the declaration the Python plants read too,
whenever :func:`source_files` lists the sources (git ignores the generated file).

This module uses the standard library (and ``tomli`` on Python 3.10) only: ``setup.py``
loads it by path before the package's dependencies are installed (it finds fmpy
without importing it).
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
import struct
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:          # Python 3.10
    import tomli as tomllib

__all__ = ["PLATFORMS", "LIBRARY_NAME", "NativeBuildError", "FMI2_HEADERS", "fmi2_include_dir",
           "PLANTS_TOML", "PLANT_TABLE", "plant_table", "write_plant_table", "source_files", "sources_digest",
           "library_paths", "build_libraries", "stale_platforms", "FMI2_FUNCTIONS", "FMI3_FUNCTIONS",
           "elf_needed", "elf_undefined", "HOST_LIBRARY", "host_platform", "host_library", "glibc_version",
           "LINUX_GLIBC", "pe_exports", "pe_imports", "macho_info", "main"]

HERE = Path(__file__).resolve().parent
SRC_DIR = HERE / "src"
BIN_DIR = HERE / "binaries"
INFO_FILE = "build_info.json"
#: the plants' declaration (``plants/plants.toml``, beside this package in a checkout and installed)
PLANTS_TOML = HERE.parents[1] / "plants" / "plants.toml"
#: the header generated from it into the sources
PLANT_TABLE = "hs_plant_table.h"
LIBRARY_NAME = "hyperstable_native"
PLATFORMS = ("linux64", "win64", "darwin64")
SUFFIX = {"linux64": ".so", "win64": ".dll", "darwin64": ".dylib"}
#: files of src/ that are not part of the library (the benchmark; the closed loop of the host library)
EXCLUDED = ("hs_bench.c", "hs_loop.c", "hs_loop.h")
#: the host library: the models and the compiled closed loop (hs_loop.c), loaded by the Python process
#: itself through ctypes (``--backend native``), never put into an FMU
HOST_LIBRARY = "hyperstable_host"
#: the host library is every C file of src/ but the benchmark and the FMI layers (``fmi*.c``)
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
ZIG_TARGET = {"linux64": "x86_64-linux-gnu.%d.%d" % LINUX_GLIBC, "win64": "x86_64-windows-gnu",
              "darwin64": "x86_64-macos"}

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


def _c_double(v) -> str:
    if v == float("inf"):
        return "HUGE_VAL"
    if v == float("-inf"):
        return "-HUGE_VAL"
    r = repr(float(v))
    return r if any(c in r for c in ".en") else r + ".0"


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
                 f"static const double hs_low_{n}[] = {{{', '.join(_c_double(lo) for _, _, lo, _ in spec)}}};",
                 f"static const double hs_high_{n}[] = {{{', '.join(_c_double(hi) for *_, hi in spec)}}};",
                 f"static const double hs_default_{n}[] = {{{', '.join(_c_double(d) for _, d, *_ in spec)}}};"]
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
    if not out.is_file() or out.read_text(encoding="utf-8") != text:
        try:
            fd, staging = tempfile.mkstemp(dir=out.parent, prefix=out.name + ".", suffix=".tmp")
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(text)
            os.replace(staging, out)
        except OSError as exc:
            raise NativeBuildError(f"cannot write the plant table {out} (plants.toml changed since it was "
                                   f"generated): {exc.strerror}") from None
    return out


def source_files(src_dir: Path = SRC_DIR) -> list[Path]:
    """The library's C sources, then its headers (sorted): what an FMU's ``sources/`` holds.

    The generated plant table is brought up to date first (:func:`write_plant_table`
    from the ``plants/plants.toml`` beside the package, when ``src_dir`` is the package's).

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
    if src_dir.resolve() == SRC_DIR.resolve() or not (src_dir / PLANT_TABLE).is_file():
        write_plant_table(src_dir)
    c = sorted(p for p in src_dir.glob("*.c") if p.name not in EXCLUDED)
    h = sorted(p for p in src_dir.glob("*.h") if p.name not in EXCLUDED)
    return c + h


def _tool_flags(platform: str) -> list[str]:
    if platform == "linux64":
        return ["-fPIC", "-shared", "-Wl,-Bsymbolic", "-Wl,--no-undefined"]
    if platform == "win64":
        return ["-shared", "-static-libgcc", "-s"]
    return ["-fPIC", "-shared"]


def sources_digest(platform: str, src_dir: Path = SRC_DIR, include_dir: Path | None = None) -> str:
    """SHA-256 of everything a platform's library is built from: the sources, the FMI
    headers (``include_dir``, default :func:`fmi2_include_dir`) and the flags (not the
    compiler: two machines give the same digest)."""
    headers = [_include(include_dir) / name for name in FMI2_HEADERS]
    h = hashlib.sha256()
    h.update(f"v{INFO_VERSION} {platform} {' '.join(COMMON_FLAGS)} {' '.join(_tool_flags(platform))}\n"
             .encode())
    for p in source_files(src_dir) + headers:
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
    if platform == "linux64":
        native = sys.platform.startswith("linux") and _pf.machine() in ("x86_64", "AMD64")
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


def _compiler_name(platform: str) -> str:
    cc = _compiler(platform) or ["none"]
    return f"zig cc -target {cc[-1]}" if "-target" in cc else Path(cc[0]).name


def _what_to_install(platform: str) -> str:
    return {"linux64": "a C compiler (cc) or the ziglang package",
            "win64": "x86_64-w64-mingw32-gcc (Debian: gcc-mingw-w64-x86-64) or the ziglang package",
            "darwin64": "the ziglang package (pip install ziglang)"}[platform]


def _compile(platform: str, sources: list[Path], out: Path, include_dir: Path, env: dict) -> None:
    cc = _compiler(platform)
    if cc is None:
        raise NativeBuildError(f"cannot build the {platform} native library: no compiler; "
                               f"install {_what_to_install(platform)}")
    c_files = [str(p) for p in sources if p.suffix == ".c"]
    cmd = cc + list(COMMON_FLAGS) + _tool_flags(platform) + [f"-I{sources[0].parent}", f"-I{include_dir}",
                                                          "-o", str(out)] + c_files
    if platform != "darwin64":
        cmd.append("-lm")
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if proc.returncode != 0 or not out.exists():
        first = (proc.stderr.strip().splitlines() or ["(no output)"])
        errors = [ln for ln in first if "error" in ln.lower()] or first
        raise NativeBuildError(f"building the {platform} native library failed ({' '.join(cc[-3:])}): "
                               f"{errors[0].strip()}")


# ------------------------------------------------------------------- checks
def elf_needed(path: Path) -> list[str]:
    """The DT_NEEDED entries of an ELF shared object (``readelf -d``)."""
    out = subprocess.run(["readelf", "-d", str(path)], capture_output=True, text=True, check=True).stdout
    return re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", out)


def elf_undefined(path: Path) -> list[str]:
    """Undefined dynamic symbols of an ELF shared object (``nm -D --undefined-only``),
    with their version (``sin@GLIBC_2.2.5``); weak ones are marked ``(weak)``."""
    out = subprocess.run(["nm", "-D", "--undefined-only", str(path)], capture_output=True, text=True,
                         check=True).stdout
    syms = []
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 2:
            syms.append(parts[-1] + (" (weak)" if parts[-2] in ("w", "v") else ""))
    return syms


def glibc_version(symbol: str) -> tuple[int, ...]:
    """The glibc version a versioned symbol needs: ``exp@GLIBC_2.29`` -> ``(2, 29)``; () if none."""
    m = re.search(r"@+GLIBC_(\d+(?:\.\d+)*)", symbol)
    return tuple(int(x) for x in m.group(1).split(".")) if m else ()


def _check_linux64(path: Path) -> None:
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


def _pe_sections(data: bytes):
    pe = struct.unpack_from("<I", data, 0x3C)[0]
    if data[:2] != b"MZ" or data[pe:pe + 4] != b"PE\0\0":
        raise NativeBuildError("not a PE file")
    machine, nsec = struct.unpack_from("<HH", data, pe + 4)
    opt_size = struct.unpack_from("<H", data, pe + 20)[0]
    opt = pe + 24
    magic = struct.unpack_from("<H", data, opt)[0]
    dd = opt + (112 if magic == 0x20B else 96)
    dirs = [struct.unpack_from("<II", data, dd + 8 * i) for i in range(2)]
    secs = []
    for i in range(nsec):
        s = opt + opt_size + 40 * i
        vsize, va, rsize, raw = struct.unpack_from("<IIII", data, s + 8)
        secs.append((va, max(vsize, rsize), raw))

    def off(rva):
        for va, size, raw in secs:
            if va <= rva < va + size:
                return rva - va + raw
        raise NativeBuildError(f"RVA {rva:#x} outside every section")
    return machine, magic, dirs, off


def _cstr(data: bytes, at: int) -> str:
    return data[at:data.index(b"\0", at)].decode("ascii", "replace")


def pe_exports(path: Path) -> tuple[int, list[str]]:
    """``(machine, exported names)`` of a PE DLL (machine 0x8664: x86-64), read in Python."""
    data = Path(path).read_bytes()
    machine, _, dirs, off = _pe_sections(data)
    rva, size = dirs[0]
    if not size:
        return machine, []
    e = off(rva)
    n_names, names_rva = struct.unpack_from("<I", data, e + 24)[0], struct.unpack_from("<I", data, e + 32)[0]
    names = [_cstr(data, off(struct.unpack_from("<I", data, off(names_rva) + 4 * i)[0]))
             for i in range(n_names)]
    return machine, names


def pe_imports(path: Path) -> list[str]:
    """Names of the DLLs a PE file imports."""
    data = Path(path).read_bytes()
    _, _, dirs, off = _pe_sections(data)
    rva, size = dirs[1]
    out, at = [], off(rva) if size else None
    while at is not None:
        desc = struct.unpack_from("<IIIII", data, at)
        if not any(desc):
            break
        out.append(_cstr(data, off(desc[3])))
        at += 20
    return out


def _check_win64(path: Path) -> None:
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


def macho_info(path: Path) -> tuple[int, int, int]:
    """``(magic, cputype, filetype)`` of a Mach-O file (x86_64 dylib: 0xfeedfacf, 0x01000007, 6)."""
    magic, cpu, _sub, ftype = struct.unpack("<IIII", Path(path).read_bytes()[:16])
    return magic, cpu, ftype


def _check_darwin64(path: Path) -> None:
    magic, cpu, ftype = macho_info(path)
    if (magic, cpu, ftype) != (0xFEEDFACF, 0x01000007, 6):
        raise NativeBuildError(f"{path.name} is not an x86_64 Mach-O dylib "
                               f"(magic {magic:#x}, cputype {cpu:#x}, filetype {ftype})")


def _has_fmi(sources: list[Path]) -> bool:
    """The FMI layer is among the sources (without it, a library of the models only)."""
    return any(p.name == FMI_LAYER for p in sources)


_CHECKS = {"linux64": _check_linux64, "win64": _check_win64, "darwin64": _check_darwin64}


# -------------------------------------------------------------------- build
def _lib_path(out_dir: Path, platform: str) -> Path:
    return Path(out_dir) / platform / (LIBRARY_NAME + SUFFIX[platform])


def _read_info(out_dir: Path) -> dict:
    try:
        info = json.loads((Path(out_dir) / INFO_FILE).read_text())
    except (OSError, ValueError):
        return {}
    return info if isinstance(info, dict) and info.get("version") == INFO_VERSION else {}


def build_libraries(out_dir: Path = BIN_DIR, platforms=PLATFORMS, src_dir: Path = SRC_DIR,
                    include_dir: Path | None = None) -> dict:
    """Compile the library for each of ``platforms`` into ``out_dir/<platform>/`` and check it.

    Each library is built in a temporary folder and moved into place only once it
    passed its checks; ``build_info.json`` then records its sources' digest.

    Parameters
    ----------
    out_dir : Path
        Destination (default: the package's ``native/binaries``).
    platforms : iterable of str
        Some of ``linux64``, ``win64``, ``darwin64``.
    src_dir, include_dir : Path
        The C sources and the FMI 2.0 headers (default :func:`fmi2_include_dir`).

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
        env = dict(os.environ)
        # zig's cache stays in the build's own folder unless the caller chose one
        env.setdefault("ZIG_GLOBAL_CACHE_DIR", str(Path(tmp) / "zig-global"))
        env.setdefault("ZIG_LOCAL_CACHE_DIR", str(Path(tmp) / "zig-local"))
        for platform in platforms:
            if platform not in PLATFORMS:
                raise NativeBuildError(f"platform = {platform!r} is unknown; allowed: {', '.join(PLATFORMS)}")
            digest = sources_digest(platform, src_dir, include_dir)
            tmp_lib = Path(tmp) / platform / (LIBRARY_NAME + SUFFIX[platform])
            tmp_lib.parent.mkdir()
            _compile(platform, sources, tmp_lib, include_dir, env)
            if platform != "win64" or _has_fmi(sources):
                _CHECKS[platform](tmp_lib)
            dest = _lib_path(out_dir, platform)
            dest.parent.mkdir(parents=True, exist_ok=True)
            staging = dest.with_name(dest.name + f".{os.getpid()}.{threading.get_ident()}.tmp")
            shutil.copyfile(tmp_lib, staging)
            os.replace(staging, dest)
            info = _read_info(out_dir)
            plats = info.get("platforms", {})
            plats[platform] = {"file": f"{platform}/{dest.name}", "sha256": digest,
                               "compiler": _compiler_name(platform)}
            staging = out_dir / f"{INFO_FILE}.{os.getpid()}.{threading.get_ident()}.tmp"
            staging.write_text(json.dumps({"version": INFO_VERSION, "platforms": plats}, indent=1,
                                          sort_keys=True) + "\n")
            os.replace(staging, out_dir / INFO_FILE)
            built[platform] = dest
    return built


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


def library_paths(out_dir: Path = BIN_DIR, required=("linux64",), rebuild: bool = True,
                  src_dir: Path = SRC_DIR, include_dir: Path | None = None) -> dict:
    """The native libraries, fresh: ``{'linux64': Path, 'win64': Path, 'darwin64': Path}``.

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
    skip = set()
    for platform, reason in bad.items():
        stale = reason != "missing"
        if rebuild and _compiler(platform) is not None:
            try:
                build_libraries(out_dir, [platform], src_dir, include_dir)
                continue
            except (NativeBuildError, OSError) as exc:
                if stale or platform in required:
                    raise NativeBuildError(f"the {platform} native library is {reason} and rebuilding it "
                                           f"failed: {exc}") from None
        elif stale or platform in required:
            where = "" if out_dir.resolve() == BIN_DIR.resolve() else f" --out {out_dir}"
            raise NativeBuildError(
                f"the {platform} native library in {out_dir} is {reason}; run "
                f"`{Path(sys.executable).name} -m controller_fmu.native.build{where}` with "
                f"{_what_to_install(platform)} available")
        skip.add(platform)
    return {p: _lib_path(out_dir, p) for p in PLATFORMS if p not in skip}


def build_for_install(out_dir: Path, log=print) -> dict:
    """What ``setup.py`` runs: every platform that can be built here, linux64 required.

    Libraries already fresh in the source tree's ``binaries/`` and built by the compiler
    that would build them now (linux64: zig for glibc 2.17, not an earlier ``cc`` build)
    are copied rather than rebuilt.  A platform without a compiler is skipped with a
    message (the FMU then lacks that binary); a failing linux64 build raises.
    """
    out_dir = Path(out_dir)
    built = {}

    def reusable(folder: Path, platform: str) -> bool:
        recorded = _read_info(folder).get("platforms", {}).get(platform, {}).get("compiler")
        return platform not in stale_platforms(folder, [platform]) and recorded == _compiler_name(platform)

    for platform in PLATFORMS:
        if out_dir.resolve() != BIN_DIR.resolve() and reusable(BIN_DIR, platform):
            dest = _lib_path(out_dir, platform)
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(_lib_path(BIN_DIR, platform), dest)
            info = _read_info(out_dir)
            plats = info.get("platforms", {})
            plats[platform] = _read_info(BIN_DIR)["platforms"][platform]
            (out_dir / INFO_FILE).write_text(json.dumps({"version": INFO_VERSION, "platforms": plats},
                                                        indent=1, sort_keys=True) + "\n")
            built[platform] = dest
            continue
        if reusable(out_dir, platform):
            built[platform] = _lib_path(out_dir, platform)
            continue
        try:
            built.update(build_libraries(out_dir, [platform]))
        except NativeBuildError as exc:
            if platform == "linux64":
                raise
            log(f"hyperstable: {exc}; the native FMUs will have no {platform} binary")
    return built


def host_platform() -> str | None:
    """The platform of :data:`PLATFORMS` this Python process runs on (None when none: ARM, other systems)."""
    if _pf.machine().lower() not in ("x86_64", "amd64"):
        return None
    if sys.platform.startswith("linux"):
        return "linux64"
    if sys.platform == "win32":
        return "win64"
    return "darwin64" if sys.platform == "darwin" else None


def host_library(out_dir: Path = BIN_DIR, src_dir: Path = SRC_DIR) -> Path:
    """The host library (every C file of the sources but ``hs_bench.c`` and the FMI layers ``fmi*.c``)
    for this process, built on first use and when its sources changed.

    It is compiled by the compiler and with the flags of the FMU library of the host
    platform, so that the compiled loop rounds as the FMUs do; the file name carries the
    digest of its sources, so that processes running side by side (Dask workers) never
    load a half-written or an older library.

    Raises
    ------
    NativeBuildError
        One line: no supported host platform, no compiler, or the compiler's first error.
    """
    platform = host_platform()
    if platform is None:
        raise NativeBuildError(f"the native loop runs on x86_64 Linux, Windows or macOS; this is "
                               f"{sys.platform} on {_pf.machine()}")
    src_dir = Path(src_dir)
    if src_dir.resolve() == SRC_DIR.resolve():
        write_plant_table(src_dir)
    sources = sorted(p for p in src_dir.glob("*.c") if p.name != "hs_bench.c" and not p.name.startswith("fmi"))
    sources += sorted(src_dir.glob("*.h"))
    h = hashlib.sha256(f"host {platform} {_compiler_name(platform)} {' '.join(COMMON_FLAGS)} "
                       f"{' '.join(_tool_flags(platform))}\n".encode())
    for p in sources:
        h.update(f"{p.name}\n".encode())
        h.update(hashlib.sha256(p.read_bytes()).digest())
    dest = Path(out_dir) / "host" / platform / f"{HOST_LIBRARY}-{h.hexdigest()[:16]}{SUFFIX[platform]}"
    if dest.is_file():
        return dest
    dest.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="hs-host-") as tmp:
        env = dict(os.environ)
        env.setdefault("ZIG_GLOBAL_CACHE_DIR", str(Path(tmp) / "zig-global"))
        env.setdefault("ZIG_LOCAL_CACHE_DIR", str(Path(tmp) / "zig-local"))
        lib = Path(tmp) / dest.name
        _compile(platform, sources, lib, _include(None), env)
        staging = dest.with_name(dest.name + f".{os.getpid()}.{threading.get_ident()}.tmp")
        shutil.copyfile(lib, staging)
        os.replace(staging, dest)
    for old in dest.parent.glob(f"{HOST_LIBRARY}-*{SUFFIX[platform]}"):
        if old != dest:     # built from older sources (a process that still has it loaded keeps its copy)
            with contextlib.suppress(OSError):
                old.unlink()
    return dest


def main(argv=None) -> int:
    """``python -m controller_fmu.native.build [--out DIR] [--platform P ...] [--check]``."""
    ap = argparse.ArgumentParser(prog="python -m controller_fmu.native.build",
                                 description="(re)build the native FMU libraries")
    ap.add_argument("--out", type=Path, default=BIN_DIR, help="destination (default: the package's)")
    ap.add_argument("--platform", action="append", choices=PLATFORMS,
                    help="platform to build (repeatable; default: all three)")
    ap.add_argument("--check", action="store_true", help="only report which libraries are stale")
    args = ap.parse_args(argv)
    platforms = args.platform or list(PLATFORMS)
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
