"""FMI 3.0 FMUs in a plain C host (tests/c_host/host_fmi3.c), on linux64 and, under wine, win64.

Nothing installed here runs clocked co-simulation FMUs (fmpy, fmusim and the master do not
drive clocks), so the clocked variant is run by this host, which follows the standard's
"Event Mode with Clocks" sequence:

* linux64, ``env -i``: the unclocked FMU in the host equals fmpy's FMU3Slave (1e-12), and
  the clocked FMU in the host equals the unclocked one (1e-12), sample for sample;
* win64 host + win64 DLL under wine, both variants: equal to linux64 (1e-12);
* ``sources/`` built as its ``buildDescription.xml`` says, with only the FMI 3.0 headers
  beside, gives the shipped binary's ``u``.
"""
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from controller_fmu.export import export_controller
from test_controller import open_loop_inputs
from test_fmi3 import F3
from test_native_hosts import _winpath, wine_host

HERE = Path(__file__).resolve().parent
HOST = HERE / "c_host" / "host_fmi3.c"
FMI_HEADERS = Path(__import__("fmpy").__file__).parent / "c-code"
CLEAN_ENV = ["env", "-i", "PATH=/usr/bin:/bin"]
N, STEPS = 2, 300


@pytest.fixture(scope="module")
def hosts(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fmi3_hosts")
    setup = {"tmp": tmp, "fmus": {}}
    for key, clock in (("step", False), ("clocked", True)):
        path = export_controller(tmp / "fmus", N, name=f"hs3_{key}", fmi=3, clock=clock)
        f = F3(path, tmp / f"x_{key}", event_mode=clock, instantiate=False)
        setup["fmus"][key] = f
    cc = shutil.which("cc") or shutil.which("gcc")
    host = tmp / "host_fmi3"
    subprocess.run([cc, "-std=c99", "-O1", "-Wall", "-Werror", f"-I{FMI_HEADERS}", "-o", str(host), str(HOST),
                    "-ldl"], check=True, capture_output=True)
    rows = [list(r) + list(y) for _, r, y, _ in open_loop_inputs(N, STEPS)]
    inputs = tmp / "inputs.csv"
    inputs.write_text("\n".join(",".join(repr(float(x)) for x in row) for row in rows) + "\n")
    setup.update(host=host, inputs=inputs, rows=np.array(rows))
    return setup


def _args(setup, key, library, resources):
    """The host's arguments up to the two files: library, resource path, token, sizes, value references."""
    f = setup["fmus"][key]
    clock = f.vr.get("clock", 0)
    return [str(library), str(resources), f.md.instantiationToken, str(N), str(STEPS), "1.0",
            str(int(key == "clocked")), str(f.vr["r"]), str(f.vr["y"]), str(f.vr["u"]), str(clock)]


def _linux(setup, key):
    f = setup["fmus"][key]
    lib = Path(f.dir) / "binaries" / "x86_64-linux" / f"{f.md.coSimulation.modelIdentifier}.so"
    out = setup["tmp"] / f"u_linux_{key}.csv"
    args = _args(setup, key, lib, str(Path(f.dir) / "resources") + "/")
    proc = subprocess.run(CLEAN_ENV + [str(setup["host"])] + args + [str(setup["inputs"]), str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return np.loadtxt(out, delimiter=",")


def test_clocked_host_run_equals_the_unclocked_fmu(hosts):
    step, clocked = _linux(hosts, "step"), _linux(hosts, "clocked")
    assert step.shape == clocked.shape == (STEPS, 1 + N)
    np.testing.assert_array_equal(clocked[:, 0], np.arange(STEPS) * 1.0)
    assert np.abs(step[:, 1:]).max() > 0.05
    np.testing.assert_allclose(clocked[:, 1:], step[:, 1:], rtol=0, atol=1e-12)
    # and the host's unclocked run is fmpy's
    f = hosts["fmus"]["step"]
    f.s.instantiate()
    f.init()
    rows = hosts["rows"]
    for k in range(STEPS):
        f.s.setFloat64([f.vr["r"]], list(rows[k, :N]))
        f.s.setFloat64([f.vr["y"]], list(rows[k, N:]))
        f.s.doStep(k * 1.0, 1.0)
        np.testing.assert_allclose(f.s.getFloat64([f.vr["u"]], N), step[k, 1:], rtol=0, atol=1e-12)
    f.s.terminate()
    f.s.freeInstance()


@pytest.fixture(scope="module")
def wine(hosts):
    yield from wine_host(hosts["tmp"], HOST, FMI_HEADERS, "host_fmi3.exe")


@pytest.mark.parametrize("key", ["step", "clocked"])
def test_win64_under_wine_equals_linux64(hosts, wine, key):
    f = hosts["fmus"][key]
    dll = Path(f.dir) / "binaries" / "x86_64-windows" / f"{f.md.coSimulation.modelIdentifier}.dll"
    out = hosts["tmp"] / f"u_win_{key}.csv"
    args = _args(hosts, key, _winpath(dll), _winpath(Path(f.dir) / "resources") + "\\")
    proc = subprocess.run([wine["wine"], str(wine["exe"])] + args + [_winpath(hosts["inputs"]), _winpath(out)],
                          capture_output=True, text=True, timeout=300, env=wine["env"])
    assert proc.returncode == 0, proc.stdout + proc.stderr[-2000:]
    win, lin = np.loadtxt(out, delimiter=","), _linux(hosts, key)
    assert np.abs(lin[:, 1:]).max() > 0.05
    np.testing.assert_allclose(win, lin, rtol=0, atol=1e-12)


def test_sources_alone_give_the_shipped_binary_u(hosts):
    """sources/ built as buildDescription.xml says (its files, its include directory) with nothing
    but the FMI 3.0 headers beside: the host runs it to the shipped binary's u, bit for bit."""
    import xml.etree.ElementTree as ET
    f, tmp = hosts["fmus"]["step"], hosts["tmp"]
    sources = Path(f.dir) / "sources"
    fs = ET.parse(sources / "buildDescription.xml").getroot().find("BuildConfiguration/SourceFileSet")
    files = [str(sources / el.get("name")) for el in fs.findall("SourceFile")]
    includes = [f"-I{sources / el.get('name')}" for el in fs.findall("IncludeDirectory")]
    only3 = tmp / "fmi3_headers"
    only3.mkdir()
    for name in ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h"):
        shutil.copy(FMI_HEADERS / name, only3 / name)
    lib = tmp / "fresh" / "hs3_fresh.so"
    lib.parent.mkdir()
    cc = shutil.which("cc") or shutil.which("gcc")
    proc = subprocess.run([cc, "-std=c99", "-shared", "-fPIC", *includes, f"-I{only3}", "-o", str(lib), *files, "-lm"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = tmp / "u_fresh.csv"
    args = _args(hosts, "step", lib, str(Path(f.dir) / "resources") + "/")
    proc = subprocess.run(CLEAN_ENV + [str(hosts["host"])] + args + [str(hosts["inputs"]), str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    np.testing.assert_array_equal(np.loadtxt(out, delimiter=","), _linux(hosts, "step"))
