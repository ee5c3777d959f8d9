"""Python backend: the FMU cache checks its entries, the export writes atomically."""
from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from fault_support import Slave, drive

from controller_fmu.export import controller_settings
from controller_fmu.fmu import build
from controller_fmu.validate import validate_fmu

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "xdg"
    monkeypatch.setenv("XDG_CACHE_HOME", str(folder))
    return folder / "hyperstable"


def _run_fmu(path, tmp_path):
    s = Slave(path, "c", workdir=tmp_path).init()
    try:
        return [row["u[1]"] for row in drive(s, 0, 3)]
    finally:
        s.free()


def test_tests_never_use_the_users_cache():
    home_cache = Path(os.path.expanduser("~")) / ".cache"
    assert os.environ.get("XDG_CACHE_HOME"), "tests/conftest.py must set XDG_CACHE_HOME for the session"
    assert not Path(os.environ["XDG_CACHE_HOME"]).resolve().is_relative_to(home_cache.resolve())


@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty", "record"])
def test_damaged_cached_fmu_is_rebuilt(cache, tmp_path, damage):
    settings = controller_settings(2)
    first = build.cached_fmu("controller", settings, "HyperstableController")
    good = first.read_bytes()
    if damage == "truncate":
        first.write_bytes(good[: len(good) // 3])
    elif damage == "garbage":
        first.write_bytes(b"\0" * len(good))
    elif damage == "empty":
        first.write_bytes(b"")
    else:
        first.with_name(first.name + ".sha256").write_text("0" * 64)
    again = build.cached_fmu("controller", settings, "HyperstableController")
    assert validate_fmu(again) == []
    assert _run_fmu(again, tmp_path)


@pytest.mark.parametrize("damage", ["truncate", "garbage"])
def test_damaged_export_library_is_rebuilt(cache, tmp_path, damage):
    lib = build.export_library()
    good = lib.read_bytes()
    lib.write_bytes(good[:4096] if damage == "truncate" else b"\x7fELF" + b"\0" * 100)
    out = build.build_fmu("controller", controller_settings(2), tmp_path / "out", "HyperstableController")
    assert hashlib.sha256(build.export_library().read_bytes()).hexdigest() == hashlib.sha256(good).hexdigest()
    code = ("import sys; sys.path[:0] = %r; from fault_support import Slave, drive; "
            "s = Slave(%r, 'x').init(); drive(s, 0, 3); s.free()") % (
        [str(ROOT), str(Path(__file__).parent), str(Path(__file__).parent.parent)], str(out))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr       # no SIGBUS, no traceback: the run exits 0


def test_cache_key_includes_the_python_environment(cache, monkeypatch):
    settings = controller_settings(2)
    first = build.cached_fmu("controller", settings, "HyperstableController")
    env = build.python_environment()
    monkeypatch.setattr(build, "python_environment", lambda: dict(env, prefix="/some/other/venv"))
    other = build.cached_fmu("controller", settings, "HyperstableController")
    assert other.parent != first.parent
    assert {"prefix", "version", "site"} <= set(env)


_KILLER = """
import os, signal, sys, zipfile
sys.path.insert(0, {root!r})
from controller_fmu.export import controller_settings
from controller_fmu.fmu.build import build_fmu
real = zipfile.ZipFile.write
count = [0]
def write(self, *a, **k):
    count[0] += 1
    if count[0] == 20:
        os.kill(os.getpid(), signal.SIGKILL)     # killed mid-write
    return real(self, *a, **k)
zipfile.ZipFile.write = write
build_fmu("controller", controller_settings(3), {out!r}, "HyperstableController")
"""


def test_killed_export_leaves_the_previous_fmu_intact(tmp_path):
    out = tmp_path / "out"
    previous = build.build_fmu("controller", controller_settings(2), out, "HyperstableController")
    digest = hashlib.sha256(previous.read_bytes()).hexdigest()
    proc = subprocess.run([sys.executable, "-c", _KILLER.format(root=str(ROOT), out=str(out))],
                          capture_output=True, text=True)
    assert proc.returncode == -signal.SIGKILL
    assert hashlib.sha256(previous.read_bytes()).hexdigest() == digest
    assert validate_fmu(previous) == []


_EXPORT = """
import sys
sys.path.insert(0, {root!r})
from controller_fmu.export import controller_settings
from controller_fmu.fmu.build import build_fmu
for _ in range(3):
    build_fmu("controller", controller_settings({n}), {out!r}, "HyperstableController")
"""


def test_two_concurrent_exports_leave_one_valid_fmu(tmp_path):
    out = tmp_path / "out"
    procs = [subprocess.Popen([sys.executable, "-c", _EXPORT.format(root=str(ROOT), n=n, out=str(out))],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE) for n in (2, 3)]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err.decode()
    fmu = out / "HyperstableController.fmu"
    assert validate_fmu(fmu) == []
    import zipfile
    with zipfile.ZipFile(fmu) as z:
        n = json.loads(z.read("resources/hyperstable_fmu.json"))["config"]["n"]
    assert n in (2, 3)
    assert [p.name for p in out.iterdir()] == ["HyperstableController.fmu"]   # no temporary left
