"""The native FMU recognises its own state objects (a registry of the pointers each instance
made), checked under AddressSanitizer: a C host (tests/faults/host_state_registry.c) hands
the controller FMU states whose size field or bytes it changed, a foreign object under a
header's size, another instance's state and a state freed once already; every one is
refused with fmi2Error, the good states still work, and ASan (with LeakSanitizer: the
states left at fmi2FreeInstance are freed) reports nothing.

The library is built here from the package's sources with ``-fsanitize=address`` (the
build module's own flags, not its cache: this library is for this test only).
"""
from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from controller_fmu.native.build import COMMON_FLAGS, SRC_DIR, fmi2_include_dir, source_files

HOST = Path(__file__).with_name("host_state_registry.c")
ASAN = ["-fsanitize=address", "-fno-omit-frame-pointer", "-g"]


@pytest.fixture(scope="module")
def asan_build(tmp_path_factory):
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler")
    out = tmp_path_factory.mktemp("asan")
    lib, host = out / "hyperstable_native_asan.so", out / "host_state_registry"
    sources = [str(p) for p in source_files() if p.suffix == ".c"]
    include = [f"-I{SRC_DIR}", f"-I{fmi2_include_dir()}"]
    subprocess.run([cc, *COMMON_FLAGS, *ASAN, "-fPIC", "-shared", *include, "-o", str(lib), *sources, "-lm"],
                   check=True, capture_output=True)
    subprocess.run([cc, "-std=c99", "-D_POSIX_C_SOURCE=200809L", "-Wall", *ASAN, *include, "-o", str(host),
                    str(HOST), "-ldl"], check=True, capture_output=True)
    return lib, host


def test_state_objects_an_importer_should_not_hand_back_are_refused_without_an_asan_report(
        fault_fmus, asan_build, tmp_path):
    lib, host = asan_build
    with zipfile.ZipFile(fault_fmus("native", "controller")) as z:
        z.extractall(tmp_path / "fmu")
    md = read_model_description(str(tmp_path / "fmu" / "modelDescription.xml"))
    env = {"PATH": "/usr/bin:/bin", "ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0:exitcode=99"}
    proc = subprocess.run([str(host), str(lib), (tmp_path / "fmu" / "resources").as_uri(), md.guid],
                          capture_output=True, text=True, timeout=120, env=env)
    assert "AddressSanitizer" not in proc.stderr and "LeakSanitizer" not in proc.stderr, proc.stderr[-4000:]
    assert proc.returncode == 0, (proc.returncode, proc.stdout, proc.stderr[-3000:])
    assert "FAIL" not in proc.stdout
    checks = int(proc.stdout.split("checks ")[-1])
    assert checks >= 40, proc.stdout
    # the refusals name what is wrong
    for text in ("was not made by this instance or was already freed", "size field is",
                 "damaged (checksum)", "bad magic"):
        assert text in proc.stderr, (text, proc.stderr[-3000:])
