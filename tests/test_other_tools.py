"""The FMUs in other tools: libcosim (Open Simulation Platform) and SSP archives."""
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from scenarios.analysis.metrics import channel_metrics
from scenarios.cosim.master import FMUSpec, Master
from scenarios.scenario.spec import find
from scenarios.scenario.ssp import export_ssp
from scenarios.scenario.system import system_connections, system_fmus

STEPS = 600


@pytest.fixture(scope="module")
def paper():
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.ERROR)
    sc = find("paper").shortened(STEPS)
    return sc, system_fmus(sc)


def _jacobi(sc, fmus):
    m = Master([FMUSpec(n, fmus[n]) for n in ("reference", "controller", "plant")],
               system_connections(sc.n), sc.Ts, "jacobi")
    return m.run(sc.samples, record="controller")


def test_libcosim_runs_the_paper_loop_like_our_jacobi_master(paper):
    from scenarios.scenario.system import run_libcosim
    sc, fmus = paper
    lc = run_libcosim(sc, fmus=fmus)
    ours = _jacobi(sc, fmus)
    assert len(lc) == len(ours) == STEPS
    for col in ("u[1]", "u[2]", "a_hat[1]", "b_hat[2]", "f0_hat[1]", "k1[2]"):
        np.testing.assert_allclose(lc[col], ours[col], rtol=0, atol=1e-12, err_msg=col)
    # plant output after step k is the controller's input at step k + 1
    np.testing.assert_allclose(lc["plant.y[1]"][:-1], ours["y[1]"][1:], rtol=0, atol=1e-12)


def test_ssp_archive_runs_in_fmpy_and_libcosim(paper, tmp_path):
    from fmpy.ssp.simulation import simulate_ssp
    from scenarios.scenario.system import run_libcosim
    sc, fmus = paper
    path = export_ssp(sc, tmp_path / "paper.ssp")
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
        ssd = z.read("SystemStructure.ssd").decode()
    assert {"SystemStructure.ssd", "resources/Reference.fmu", "resources/HyperstableController.fmu",
            "resources/Plant_Paper.fmu"} <= names
    assert ssd.count("endElement=") == 3 * sc.n and "ParameterBinding" in ssd and 'name="lam1[1]"' in ssd
    # libcosim's SSP loader: the same run as the directly wired system and as our master
    lc = run_libcosim(sc, ssp=path)
    ours = _jacobi(sc, fmus)
    np.testing.assert_allclose(lc["u[1]"], ours["u[1]"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(lc["u[2]"], ours["u[2]"], rtol=0, atol=1e-12)
    # fmpy's simulate_ssp: Jacobi with every connector starting at 0.0, so not the same run, but
    # it runs the archive as it is and the controller tracks
    res = simulate_ssp(str(path), stop_time=STEPS * sc.Ts, step_size=sc.Ts)
    assert len(res) == STEPS
    r = np.stack([res["controller.r[1]"], res["controller.r[2]"]], axis=1)
    y = np.stack([res["controller.y[1]"], res["controller.y[2]"]], axis=1)
    assert np.isfinite(y).all() and res["controller.u[1]"][0] == 0.0   # r = y = 0 at the first step
    ratios = [m["ratio_to_floor"] for m in channel_metrics(r, y, (100, STEPS))]
    assert max(ratios) < 2.5, ratios


def test_export_ssp_cli(tmp_path):
    out = tmp_path / "s.ssp"
    proc = subprocess.run([sys.executable, "-m", "hyperstable", "export", "ssp", "paper", "--samples", "50",
                           "--out", str(out)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert zipfile.is_zipfile(out)
    bad = subprocess.run([sys.executable, "-m", "hyperstable", "export", "ssp", "paper", "--out",
                          str(tmp_path / "s.zip")], capture_output=True, text=True)
    assert bad.returncode == 2 and "must end in .ssp" in bad.stderr
