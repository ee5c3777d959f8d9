"""The FMUs in a host that is a plain C program (no Python in the process until the FMU loads it)."""
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from controller_fmu.export import export_controller, export_plant
from controller_fmu.fmu.build import _fmi_headers
from scenarios import paper_reference
from scenarios.cosim.master import Connection, FMUSpec, Master

HOST_SOURCE = Path(__file__).with_name("c_host") / "host.c"
STEPS = 2000
CLEAN_ENV = ["env", "-i", "PATH=/usr/bin:/bin"]


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("chost")
    cc = shutil.which("cc") or shutil.which("gcc")
    host = tmp / "host"
    subprocess.run([cc, "-O1", "-Wall", f"-I{_fmi_headers()}", "-o", str(host), str(HOST_SOURCE), "-ldl"],
                   check=True, capture_output=True)
    fmus = {"controller": export_controller(tmp / "fmus", backend="python"),
            "plant": export_plant("paper", tmp / "fmus", backend="python")}
    dirs = {}
    for key, path in fmus.items():
        d = tmp / f"x_{key}"
        with zipfile.ZipFile(path) as z:
            z.extractall(d)
        dirs[key] = d
    R = paper_reference(STEPS)
    ref_csv = tmp / "ref.csv"
    ref_csv.write_text("\n".join(",".join(repr(float(x)) for x in row) for row in R) + "\n")
    return {"tmp": tmp, "host": host, "fmus": fmus, "dirs": dirs, "R": R, "ref": ref_csv}


def _config(setup, dirs, path):
    lines = [f"2 {STEPS}"]
    vrs = {}
    for key in ("controller", "plant"):
        d = dirs[key]
        md = read_model_description(str(d / "modelDescription.xml"))
        mid = md.coSimulation.modelIdentifier
        lines.append(f"{d / 'binaries' / 'linux64' / (mid + '.so')} {(d / 'resources').as_uri()} {md.guid} {key}")
        vrs[key] = {v.name: v.valueReference for v in md.modelVariables}
    c, p = vrs["controller"], vrs["plant"]
    lines.append(" ".join(str(c[f"r[{i}]"]) for i in (1, 2)))
    lines.append(" ".join(str(c[f"y[{i}]"]) for i in (1, 2)))
    lines.append(" ".join(str(c[f"u[{i}]"]) for i in (1, 2)))
    lines.append(" ".join(str(p[f"u[{i}]"]) for i in (1, 2)))
    lines.append(" ".join(str(p[f"y[{i}]"]) for i in (1, 2)))
    path.write_text("\n".join(lines) + "\n")
    return path


def _run(setup, config, out, env=CLEAN_ENV):
    return subprocess.run(env + [str(setup["host"]), str(config), str(setup["ref"]), str(out)],
                          capture_output=True, text=True, timeout=120)


def test_c_host_runs_the_paper_loop_like_fmpy_and_never_crashes_at_exit(setup):
    config = _config(setup, setup["dirs"], setup["tmp"] / "config.txt")
    out = setup["tmp"] / "out.csv"
    proc = _run(setup, config, out)
    assert proc.returncode == 0, proc.stderr
    host = np.loadtxt(out, delimiter=",", skiprows=1)
    assert host.shape == (STEPS, 5)
    conns = [Connection("plant", f"y[{i}]", "controller", f"y[{i}]") for i in (1, 2)]
    conns += [Connection("controller", f"u[{i}]", "plant", f"u[{i}]") for i in (1, 2)]
    R = setup["R"]
    ref = Master([FMUSpec("controller", setup["fmus"]["controller"]), FMUSpec("plant", setup["fmus"]["plant"])],
                 conns, 1.0).run(STEPS, {("controller", "r[1]"): R[:, 0], ("controller", "r[2]"): R[:, 1]})
    np.testing.assert_allclose(host[:, 1], ref["u[1]"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(host[:, 2], ref["u[2]"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(host[:, 3], ref["y[1]"], rtol=0, atol=1e-12)
    # 50 runs in a row, each a fresh process that loads Python through the FMU, all exit 0
    codes = [_run(setup, config, setup["tmp"] / f"o{i}.csv").returncode for i in range(49)]
    assert codes == [0] * 49


def test_missing_python_runtime_fails_instantiate_with_a_message(setup):
    tmp = setup["tmp"]
    broken = {}
    for key, d in setup["dirs"].items():
        b = tmp / f"broken_{key}"
        if not b.exists():
            shutil.copytree(d, b)
        rt = b / "resources" / "python_runtime.txt"
        lines = [("lib=/nonexistent/libpython3.99.so" if l.startswith("lib=") else l)
                 for l in rt.read_text().splitlines()]
        rt.write_text("\n".join(lines) + "\n")
        broken[key] = b
    config = _config(setup, broken, tmp / "config_broken.txt")
    proc = _run(setup, config, tmp / "never.csv")
    assert proc.returncode == 3, proc.stderr          # instantiate returned NULL; no crash, no signal
    assert "fmi2Instantiate" in proc.stderr and "/nonexistent/libpython3.99.so" in proc.stderr
    assert "HYPERSTABLE_PYTHON_LIB" in proc.stderr
    # pointing the FMU at a Python by the environment makes the same FMUs run
    real = next(l[4:] for l in (setup["dirs"]["controller"] / "resources" / "python_runtime.txt")
                .read_text().splitlines() if l.startswith("lib="))
    proc = _run(setup, config, tmp / "fixed.csv", env=CLEAN_ENV + [f"HYPERSTABLE_PYTHON_LIB={real}"])
    assert proc.returncode == 0, proc.stderr
