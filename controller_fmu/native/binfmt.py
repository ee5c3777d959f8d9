"""Readers of the three binary formats the native libraries come in: ELF, PE and Mach-O.

What :mod:`.build` checks on every library it builds or reuses (and what the tests
read): the shared objects and symbols an ELF file needs and defines (``readelf``,
``nm``), its sections; the exports and imports of a PE DLL; the file type, the
defined external symbols, the minimum macOS version and the install name of a
Mach-O dylib. PE and Mach-O are read in Python, so no cross-toolchain is needed.

Standard library only (loaded by :mod:`.build` before the package's dependencies are
installed). A malformed file raises ``ValueError``.
"""
from __future__ import annotations

import re
import struct
import subprocess
from pathlib import Path

__all__ = ["elf_needed", "elf_undefined", "elf_defined", "elf_sections", "glibc_version", "pe_exports",
           "pe_imports", "macho_info", "macho_commands", "macho_symbols", "macho_defined_external", "macho_min_os",
           "macho_install_name"]


# --------------------------------------------------------------------- ELF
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


def elf_defined(path: Path) -> list[str]:
    """Names of the dynamic symbols an ELF shared object defines (``nm -D --defined-only``): what
    a host can look up in it."""
    out = subprocess.run(["nm", "-D", "--defined-only", str(path)], capture_output=True, text=True,
                         check=True).stdout
    return [line.split()[-1] for line in out.splitlines() if len(line.split()) >= 3]


def elf_sections(path: Path) -> list[str]:
    """Section names of an ELF file (``readelf -S -W``): a stripped library has no ``.symtab``
    and no ``.debug_*``."""
    out = subprocess.run(["readelf", "-S", "-W", str(path)], capture_output=True, text=True, check=True).stdout
    return re.findall(r"^\s*\[\s*\d+\]\s+(\S+)", out, re.M)


# ---------------------------------------------------------------------- PE
def _pe_sections(data: bytes):
    pe = struct.unpack_from("<I", data, 0x3C)[0]
    if data[:2] != b"MZ" or data[pe:pe + 4] != b"PE\0\0":
        raise ValueError("not a PE file")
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
        raise ValueError(f"RVA {rva:#x} outside every section")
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


# ------------------------------------------------------------------ Mach-O
def macho_info(path: Path) -> tuple[int, int, int]:
    """``(magic, cputype, filetype)`` of a Mach-O file (x86_64 dylib: 0xfeedfacf, 0x01000007, 6)."""
    magic, cpu, _sub, ftype = struct.unpack("<IIII", Path(path).read_bytes()[:16])
    return magic, cpu, ftype


LC_SYMTAB, LC_ID_DYLIB, LC_VERSION_MIN_MACOSX, LC_BUILD_VERSION = 0x2, 0xD, 0x24, 0x32


def macho_commands(path: Path) -> list[tuple[int, bytes]]:
    """The load commands of a 64-bit Mach-O file: ``(cmd, the command's bytes)``."""
    data = Path(path).read_bytes()
    if data[:4] != b"\xcf\xfa\xed\xfe":
        raise ValueError(f"{Path(path).name} is not a 64-bit little-endian Mach-O file")
    ncmds, sizeofcmds = struct.unpack_from("<II", data, 16)
    at, out = 32, []
    for _ in range(ncmds):
        cmd, size = struct.unpack_from("<II", data, at)
        if size < 8 or at + size > 32 + sizeofcmds:
            raise ValueError(f"{Path(path).name}: a load command runs past the header")
        out.append((cmd, data[at:at + size]))
        at += size
    return out


def macho_symbols(path: Path) -> list[tuple[str, int]]:
    """The symbol table of a Mach-O file: ``(name, n_type)`` per entry (nlist_64)."""
    data = Path(path).read_bytes()
    out = []
    for cmd, body in macho_commands(path):
        if cmd == LC_SYMTAB:
            symoff, nsyms, stroff, _strsize = struct.unpack_from("<IIII", body, 8)
            for i in range(nsyms):
                strx, ntype = struct.unpack_from("<IB", data, symoff + 16 * i)
                end = data.index(b"\0", stroff + strx)
                out.append((data[stroff + strx:end].decode("ascii", "replace"), ntype))
    return out


def macho_defined_external(path: Path) -> list[str]:
    """Names of the external symbols a Mach-O file defines (N_EXT, N_SECT; not debug entries)."""
    return [n for n, t in macho_symbols(path) if not t & 0xE0 and t & 0x01 and t & 0x0E == 0x0E]


def macho_min_os(path: Path) -> tuple[int, int, int]:
    """The minimum macOS a Mach-O file declares, ``(major, minor, patch)``, from LC_BUILD_VERSION
    (or the older LC_VERSION_MIN_MACOSX); the version is packed as xxxx.yy.zz nibbles."""
    for cmd, body in macho_commands(path):
        if cmd in (LC_BUILD_VERSION, LC_VERSION_MIN_MACOSX):
            v = struct.unpack_from("<I", body, 12 if cmd == LC_BUILD_VERSION else 8)[0]
            return v >> 16, (v >> 8) & 0xFF, v & 0xFF
    raise ValueError(f"{Path(path).name} declares no minimum macOS version")


def macho_install_name(path: Path) -> str:
    """The install name of a Mach-O dylib (LC_ID_DYLIB): the path a loader records for it."""
    for cmd, body in macho_commands(path):
        if cmd == LC_ID_DYLIB:
            off = struct.unpack_from("<I", body, 8)[0]
            return body[off:body.index(b"\0", off)].decode("ascii", "replace")
    raise ValueError(f"{Path(path).name} has no install name (not a dylib)")
