"""Build ``Tank2.fmu`` and ``Tank2FMI3.fmu``, the example plant FMUs of a user's own.

``tank2/tank2.c`` is a hand-written FMI 2.0 co-simulation FMU (two coupled
tanks, explicit Euler over each communication step) and
``tank2/modelDescription.xml`` its model description; ``tank2_fmi3/`` is its
FMI 3.0 twin, the same equations with array variables (``pump``, ``h``, ``A``,
``k`` of 2 elements).  This module compiles the C file against fmpy's FMI
headers with the system C compiler and zips the FMU (binary for this platform
plus ``sources/``)::

    python -m scenarios.examples.tank2_fmu scenarios/examples/Tank2.fmu
    python -m scenarios.examples.tank2_fmu scenarios/examples/Tank2FMI3.fmu --fmi 3

The model, for a re-implementation (the tests step it in Python too)::

    A1 dh1/dt = k1 pump1 - h1 + c (h2 - h1)
    A2 dh2/dt = k2 pump2 - h2 + c (h1 - h2)
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import fmpy

__all__ = ["build_tank2", "build_tank2_fmi3", "SOURCE_DIR", "SOURCE_DIR_FMI3", "START"]

SOURCE_DIR = Path(__file__).resolve().parent / "tank2"
SOURCE_DIR_FMI3 = Path(__file__).resolve().parent / "tank2_fmi3"
#: the parameters' start values (as in modelDescription.xml and tank2.c; the FMI 3.0 twin has A = [A1, A2],
#: k = [k1, k2], the same c, and h_max = 100)
START = {"A1": 5.0, "A2": 6.0, "k1": 1.0, "k2": 1.0, "c": 0.3}


def build_tank2(out, cc: str | None = None) -> Path:
    """Compile ``tank2.c`` (FMI 2.0) and write the FMU to ``out`` (a ``.fmu`` path).

    Parameters
    ----------
    out : path
        The ``.fmu`` file to write (its folder is created).
    cc : str, optional
        C compiler (default ``$CC``, ``cc`` or ``gcc``).

    Returns
    -------
    Path
    """
    return _build(out, SOURCE_DIR, "tank2.c", "Tank2", f"binaries/{fmpy.platform}", {}, cc)


def build_tank2_fmi3(out, cc: str | None = None) -> Path:
    """Compile ``tank2_fmi3.c`` (FMI 3.0) and write the FMU to ``out``; as :func:`build_tank2`.

    The binary goes to ``binaries/<arch>-<os>/`` and the sources with
    ``sources/buildDescription.xml``, as FMI 3.0 wants them.
    """
    return _build(out, SOURCE_DIR_FMI3, "tank2_fmi3.c", "Tank2FMI3", f"binaries/{fmpy.platform_tuple}",
                  {"sources/buildDescription.xml": SOURCE_DIR_FMI3 / "buildDescription.xml"}, cc)


def _build(out, folder: Path, source: str, identifier: str, binaries: str, extra: dict, cc) -> Path:
    out = Path(out)
    if out.suffix != ".fmu":
        raise ValueError(f"out = {str(out)!r}: the FMU file name must end in .fmu")
    cc = cc or os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise OSError("no C compiler found (set CC)")
    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    with tempfile.TemporaryDirectory(prefix=f"{identifier}_") as tmp:
        lib = Path(tmp) / f"{identifier}{fmpy.sharedLibraryExtension}"
        cmd = [cc, "-shared", "-fPIC", "-O2", "-Wall", "-Wextra", f"-I{headers}", "-o", str(lib),
               str(folder / source), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise OSError(f"compiling {source} failed ({' '.join(cmd)}): {proc.stderr.strip()}")
        out.parent.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
            z.write(folder / "modelDescription.xml", "modelDescription.xml")
            z.write(lib, f"{binaries}/{lib.name}")
            z.write(folder / source, f"sources/{source}")
            for name, path in extra.items():
                z.write(path, name)
    return out


if __name__ == "__main__":  # pragma: no cover - a build command
    args = sys.argv[1:]
    fmi3 = args[-2:] == ["--fmi", "3"]
    args = args[:-2] if fmi3 else args
    default = Path(__file__).resolve().parent / ("Tank2FMI3.fmu" if fmi3 else "Tank2.fmu")
    print((build_tank2_fmi3 if fmi3 else build_tank2)(args[0] if args else str(default)))
