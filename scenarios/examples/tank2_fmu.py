"""Build ``Tank2.fmu``, the example plant FMU of a user's own, from ``tank2/``.

``tank2/tank2.c`` is a hand-written FMI 2.0 co-simulation FMU (two coupled
tanks, explicit Euler over each communication step) and
``tank2/modelDescription.xml`` its model description; this module compiles the
C file against fmpy's FMI 2.0 headers with the system C compiler and zips the
FMU (binary for this platform plus ``sources/``)::

    python -m scenarios.examples.tank2_fmu scenarios/examples/Tank2.fmu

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

__all__ = ["build_tank2", "SOURCE_DIR", "START"]

SOURCE_DIR = Path(__file__).resolve().parent / "tank2"
#: the parameters' start values (as in modelDescription.xml and tank2.c)
START = {"A1": 5.0, "A2": 6.0, "k1": 1.0, "k2": 1.0, "c": 0.3}


def build_tank2(out, cc: str | None = None) -> Path:
    """Compile ``tank2.c`` and write the FMU to ``out`` (a ``.fmu`` path).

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
    out = Path(out)
    if out.suffix != ".fmu":
        raise ValueError(f"out = {str(out)!r}: the FMU file name must end in .fmu")
    cc = cc or os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise OSError("no C compiler found (set CC)")
    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    with tempfile.TemporaryDirectory(prefix="tank2_") as tmp:
        lib = Path(tmp) / f"Tank2{fmpy.sharedLibraryExtension}"
        cmd = [cc, "-shared", "-fPIC", "-O2", "-Wall", "-Wextra", f"-I{headers}", "-o", str(lib),
               str(SOURCE_DIR / "tank2.c"), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise OSError(f"compiling tank2.c failed ({' '.join(cmd)}): {proc.stderr.strip()}")
        out.parent.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
            z.write(SOURCE_DIR / "modelDescription.xml", "modelDescription.xml")
            z.write(lib, f"binaries/{fmpy.platform}/{lib.name}")
            z.write(SOURCE_DIR / "tank2.c", "sources/tank2.c")
    return out


if __name__ == "__main__":  # pragma: no cover - a build command
    target = sys.argv[1] if len(sys.argv) > 1 else str(Path(__file__).resolve().parent / "Tank2.fmu")
    print(build_tank2(target))
