"""The cases that need a plain C host (tests/faults/host_faults.c): threads, NULL
arguments and call sequences, for both backends, in an empty environment."""
from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from controller_fmu.fmu.build import _fmi_headers

HOST = Path(__file__).with_name("host_faults.c")
CLEAN_ENV = ["env", "-i", "PATH=/usr/bin:/bin"]


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    exe = tmp_path_factory.mktemp("host_faults") / "host_faults"
    subprocess.run([cc, "-O1", "-Wall", "-pthread", f"-I{_fmi_headers()}", "-o", str(exe), str(HOST), "-ldl"],
                   check=True, capture_output=True)
    return exe


def _unpacked(path: Path, dest: Path) -> list[str]:
    with zipfile.ZipFile(path) as z:
        z.extractall(dest)
    md = read_model_description(str(dest / "modelDescription.xml"))
    lib = dest / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    return [str(lib), (dest / "resources").as_uri(), md.guid]


def _run(host, mode, args, *extra):
    return subprocess.run(CLEAN_ENV + [str(host), mode, *args, *map(str, extra)], capture_output=True,
                          text=True, timeout=120)


def test_eight_threads_first_instantiate_at_once(backend, fault_fmus, host, tmp_path):
    """20 of 20 runs of 8 threads, each making the process's first fmi2Instantiate at once, exit 0."""
    args = _unpacked(fault_fmus(backend, "controller"), tmp_path / "x")
    codes = []
    for _ in range(20):
        proc = _run(host, "threads", args, 8)
        codes.append(proc.returncode)
        assert proc.returncode == 0, (proc.returncode, proc.stdout, proc.stderr[-2000:])
    assert codes == [0] * 20


@pytest.mark.parametrize("mode", ["nulls", "sequence"])
def test_c_host_cases(backend, fault_fmus, host, tmp_path, mode):
    args = _unpacked(fault_fmus(backend, "controller"), tmp_path / "x")
    proc = _run(host, mode, args)
    assert proc.returncode == 0, (proc.returncode, proc.stdout, proc.stderr[-3000:])
    assert "FAIL" not in proc.stdout
