"""Build ``Faulty.fmu`` (``faulty_plant.c``) and its damaged variants for the isolation and inspect tests.

``build(folder, variant)`` compiles the C file against fmpy's FMI 2.0 headers
(as ``scenarios/examples/tank2_fmu.py`` does for the example plant) and zips it
with a model description written here.  Variants: ``ok``; ``no_dostep`` (the
library lacks ``fmi2DoStep``); ``text`` (the binary is a text file);
``truncated`` (the binary cut to a third); ``guid`` (modelDescription.xml's
GUID is not the library's); ``dup_vr`` (two parameters on one value
reference); ``zip_abs`` and ``zip_dotdot`` (an archive entry outside the
folder).
"""
from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

import fmpy

SOURCE = Path(__file__).resolve().parent / "faulty_plant.c"
GUID = "{1b7e4c3a-9f20-4d8e-8a55-0c6f3e2d1a90}"
VARIANTS = ("ok", "no_dostep", "text", "truncated", "guid", "dup_vr", "zip_abs", "zip_dotdot")

_VARIABLE = ('    <ScalarVariable name="{name}" valueReference="{vr}" causality="{causality}" '
             'variability="{variability}"{initial}><Real start="0.0"/></ScalarVariable>')


def model_description(guid: str = GUID, at_vr: int = 4) -> str:
    """``Faulty``'s model description: input ``u``, output ``y``, parameters ``fault``, ``where``, ``at``."""
    rows = [("u", 0, "input", "continuous", ""), ("y", 1, "output", "continuous", ' initial="exact"'),
            ("fault", 2, "parameter", "fixed", ' initial="exact"'),
            ("where", 3, "parameter", "fixed", ' initial="exact"'),
            ("at", at_vr, "parameter", "fixed", ' initial="exact"')]
    variables = "\n".join(_VARIABLE.format(name=n, vr=vr, causality=c, variability=v, initial=i)
                          for n, vr, c, v, i in rows)
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Faulty" guid="{guid}" variableNamingConvention="flat"
  numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Faulty" canHandleVariableCommunicationStepSize="true"/>
  <DefaultExperiment startTime="0.0" stopTime="300.0" stepSize="1.0"/>
  <ModelVariables>
{variables}
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="2" dependencies=""/></Outputs>
  </ModelStructure>
</fmiModelDescription>
"""


def _compile(out: Path, defines=()) -> Path:
    cc = shutil.which("cc") or shutil.which("gcc")
    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    cmd = [cc, "-shared", "-fPIC", "-O1", "-w", f"-I{headers}", *[f"-D{d}" for d in defines],
           "-o", str(out), str(SOURCE)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise OSError(f"compiling {SOURCE.name} failed: {proc.stderr.strip()}")
    return out


def build(folder, variant: str = "ok", name: str | None = None) -> Path:
    """Write the FMU ``variant`` of :data:`VARIANTS` into ``folder`` (as ``name``, default ``Faulty.fmu``)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    lib = _compile(folder / f"Faulty_{variant}{fmpy.sharedLibraryExtension}",
                   ["OMIT_DOSTEP"] if variant == "no_dostep" else [])
    data = lib.read_bytes()
    if variant == "text":
        data = b"This is not a shared library, only some text.\n" * 20
    elif variant == "truncated":
        data = data[:len(data) // 3]
    md = model_description(guid="{00000000-0000-4000-8000-000000000000}" if variant == "guid" else GUID,
                           at_vr=3 if variant == "dup_vr" else 4)
    out = folder / (name or "Faulty.fmu")
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", md)
        z.writestr(f"binaries/{fmpy.platform}/Faulty{fmpy.sharedLibraryExtension}", data)
        if variant == "zip_abs":
            z.writestr("/tmp/hyperstable_zip_slip.txt", "outside")
        elif variant == "zip_dotdot":
            z.writestr("resources/../../hyperstable_zip_slip.txt", "outside")
    lib.unlink()
    return out
