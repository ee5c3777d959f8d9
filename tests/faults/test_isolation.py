"""Python backend: each FMU runs only the code it ships, and leaves the host's import
state as it found it."""
from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

from fault_support import Slave, drive

from controller_fmu.export import controller_settings
from controller_fmu.fmu.build import build_fmu

ROOT = Path(__file__).resolve().parents[2]


def test_host_sys_path_and_modules_unchanged_after_free(fault_fmus, tmp_path):
    path = fault_fmus("python", "controller")
    s = Slave(path, "iso", workdir=tmp_path, instantiate=False)
    path_before, modules_before = list(sys.path), dict(sys.modules)
    s.s.instantiate(callbacks=s.cb, loggingOn=True)
    s.init()
    drive(s, 0, 3)
    s.s.terminate()
    s.s.freeInstance()
    assert sys.path == path_before
    assert set(sys.modules) == set(modules_before), set(sys.modules) ^ set(modules_before)
    assert all(sys.modules[k] is m for k, m in modules_before.items())


def test_host_that_imported_the_project_runs_the_fmus_own_copy(fault_fmus, tmp_path):
    """The test process imported controller_fmu from the checkout; the FMU must not use it."""
    import controller_fmu.core as host_core
    path = fault_fmus("python", "controller")
    s = Slave(path, "own", workdir=tmp_path).init()
    try:
        drive(s, 0, 2)
        # the FMU's core is not the host's module object: patch the host's and see no effect
        original = host_core.HyperstableController.step_values
        host_core.HyperstableController.step_values = lambda *a, **k: (_ for _ in ()).throw(
            RuntimeError("the host's copy ran"))
        try:
            drive(s, 2, 4)
        finally:
            host_core.HyperstableController.step_values = original
    finally:
        s.free()


def _patched_package(tmp_path: Path) -> Path:
    """A copy of the project whose controller always outputs u = 0.125 (another code version)."""
    copy = tmp_path / "copy"
    for folder in ("controller_fmu", "plants"):
        shutil.copytree(ROOT / folder, copy / folder, ignore=shutil.ignore_patterns("__pycache__", "binaries"))
    ctl = copy / "controller_fmu" / "core" / "controller.py"
    text = ctl.read_text() + textwrap.dedent("""

        _orig_step_values = HyperstableController.step_values


        def _patched_step_values(self, r, y):
            _orig_step_values(self, r, y)
            u = self._v["u"]
            for i in range(len(u)):
                u[i] = 0.125


        HyperstableController.step_values = _patched_step_values
        """)
    ctl.write_text(text)
    return copy


def test_two_code_versions_in_one_process_each_run_their_own(tmp_path):
    copy = _patched_package(tmp_path)
    out_a, out_b = tmp_path / "a", tmp_path / "b"
    build_fmu("controller", controller_settings(2), out_a, "ControllerA")
    code = (f"import sys; sys.path.insert(0, {str(copy)!r}); sys.path.insert(1, {str(ROOT)!r}); "
            "from controller_fmu.fmu.build import build_fmu; from controller_fmu.export import controller_settings; "
            f"build_fmu('controller', controller_settings(2), {str(out_b)!r}, 'ControllerB')")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    a = Slave(out_a / "ControllerA.fmu", "a", workdir=tmp_path).init()
    b = Slave(out_b / "ControllerB.fmu", "b", workdir=tmp_path).init()
    a2 = Slave(out_a / "ControllerA.fmu", "a2", workdir=tmp_path).init()
    try:
        ua = [row["u[1]"] for row in drive(a, 0, 5)]
        ub = [row["u[1]"] for row in drive(b, 0, 5)]
        ua2 = [row["u[1]"] for row in drive(a2, 0, 5)]
        assert ub == [0.125] * 5                   # B runs the patched copy it ships
        assert ua == ua2 and 0.125 not in ua       # A runs its own, even after B was loaded
    finally:
        for s in (a, b, a2):
            s.free()
