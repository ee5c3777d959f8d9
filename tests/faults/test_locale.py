"""Native and python FMUs in a host whose locale writes a decimal comma.

A C host (tests/faults/host_locale.c) calls ``setlocale`` first, as GUI tools on German
or French desktops do, then runs the native controller and plant FMUs in a closed loop:
on linux64 with ``setlocale(LC_ALL, "")`` under ``LC_ALL=de_DE.UTF-8`` and
``fr_FR.UTF-8``, on win64 under wine with ``setlocale(LC_ALL, "German_Germany.1252")``.
Each run must give the same bits of ``u`` and ``y`` as the C locale, and a refused
parameter's message must print its numbers with a '.'.  The host's own ``printf`` of 1.5
must give "1,5", or the run would prove nothing.  The python backend runs in fmpy in this
process with the C library's locale set to German for the test (restored after).
"""
from __future__ import annotations

import locale
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description
from test_native_hosts import _winpath, wine_host

from controller_fmu.fmu.build import _fmi_headers
from fault_support import Slave, drive

HOST = Path(__file__).with_name("host_locale.c")
LOCALES = ("de_DE.UTF-8", "fr_FR.UTF-8")


def _have_locale(name: str) -> bool:
    saved = locale.setlocale(locale.LC_NUMERIC)
    try:
        locale.setlocale(locale.LC_NUMERIC, name)
        return True
    except locale.Error:
        return False
    finally:
        locale.setlocale(locale.LC_NUMERIC, saved)


needs_locales = pytest.mark.skipif(not all(map(_have_locale, LOCALES)),
                                   reason="de_DE.UTF-8 / fr_FR.UTF-8 missing (.ci/install_native_tools.sh "
                                          "generates them)")


@pytest.fixture(scope="module")
def fmus(fault_fmus, tmp_path_factory):
    """The unpacked native controller and plant FMUs: folder, model description, vrs argument."""
    root = tmp_path_factory.mktemp("locale")
    out = {}
    for kind in ("controller", "plant"):
        d = root / kind
        with zipfile.ZipFile(fault_fmus("native", kind)) as z:
            z.extractall(d)
        out[kind] = (d, read_model_description(str(d / "modelDescription.xml")))
    vr = {k: {v.name: v.valueReference for v in md.modelVariables} for k, (_, md) in out.items()}
    names = [("controller", n) for n in ("r[1]", "r[2]", "y[1]", "y[2]", "u[1]", "u[2]")]
    names += [("plant", n) for n in ("u[1]", "u[2]", "y[1]", "y[2]")] + [("controller", "forgetting")]
    return {"root": root, "fmus": out, "vrs": ",".join(str(vr[k][n]) for k, n in names)}


def _args(fmus, platform: str, path=lambda p: str(p), uri=lambda p: p.as_uri()) -> list[str]:
    args = []
    for kind in ("controller", "plant"):
        d, md = fmus["fmus"][kind]
        suffix = {"linux64": ".so", "win64": ".dll"}[platform]
        args += [path(d / "binaries" / platform / (md.coSimulation.modelIdentifier + suffix)), uri(d / "resources"),
                 md.guid]
    return args + [fmus["vrs"]]


def _parse(stdout: str) -> dict:
    lines = stdout.splitlines()
    return {"point": next(ln[6:] for ln in lines if ln.startswith("point ")),
            "steps": [ln for ln in lines if ln.startswith("step ")],
            "logs": [ln for ln in lines if ln.startswith("log ")],
            "fails": [ln for ln in lines if ln.startswith("FAIL")]}


def _check_run(run: dict, reference: dict, point: str) -> None:
    assert run["point"] == point, "the host's locale did not take effect: the run would prove nothing"
    assert not run["fails"], run["fails"]
    assert len(run["steps"]) == 200 and run["steps"] == reference["steps"]
    refused = [ln for ln in run["logs"] if "forgetting = 0.25" in ln]
    assert refused and "allowed: [0.5, 1]" in refused[0], run["logs"]
    assert not any(",5" in ln for ln in run["logs"]), run["logs"]


@pytest.fixture(scope="module")
def linux_host(tmp_path_factory):
    cc = shutil.which("cc") or shutil.which("gcc")
    exe = tmp_path_factory.mktemp("host_locale") / "host_locale"
    subprocess.run([cc, "-std=c99", "-D_POSIX_C_SOURCE=200809L", "-Wall", "-Werror", f"-I{_fmi_headers()}",
                    "-o", str(exe), str(HOST), "-ldl"], check=True, capture_output=True)
    return exe


def _run_linux(host, fmus, lc_all: str) -> dict:
    env = {"PATH": "/usr/bin:/bin", "LC_ALL": lc_all}
    proc = subprocess.run([str(host), "", *_args(fmus, "linux64")], capture_output=True, text=True,
                          timeout=120, env=env)
    assert proc.returncode == 0, (proc.returncode, proc.stdout[-2000:], proc.stderr[-2000:])
    return _parse(proc.stdout)


@needs_locales
@pytest.mark.parametrize("name", LOCALES)
def test_linux64_host_with_a_decimal_comma_locale_gives_the_c_locale_numbers(linux_host, fmus, name):
    reference = _run_linux(linux_host, fmus, "C")
    assert reference["point"] == "1.5"
    _check_run(_run_linux(linux_host, fmus, name), reference, "1,5")


@pytest.fixture(scope="module")
def wine(fmus):
    yield from wine_host(fmus["root"], HOST, _fmi_headers(), "host_locale.exe", flags=())


def _run_wine(wine, fmus, name: str) -> dict:
    args = _args(fmus, "win64", path=_winpath, uri=lambda p: "file:///" + _winpath(p).replace("\\", "/"))
    proc = subprocess.run([wine["wine"], str(wine["exe"]), name, *args], capture_output=True, text=True,
                          timeout=300, env=wine["env"])
    assert proc.returncode == 0, (proc.returncode, proc.stdout[-2000:], proc.stderr[-2000:])
    return _parse(proc.stdout)


def test_win64_under_wine_with_the_german_c_runtime_locale_gives_the_c_locale_numbers(wine, fmus):
    """mingw's C runtime (msvcrt) under wine honours "German_Germany.1252" (not "de-DE", a
    UCRT name); the host's printf proves it took effect."""
    reference = _run_wine(wine, fmus, "C")
    assert reference["point"] == "1.5"
    _check_run(_run_wine(wine, fmus, "German_Germany.1252"), reference, "1,5")


@needs_locales
@pytest.mark.parametrize("backend_name", ["python", "native"])
def test_fmus_in_fmpy_under_a_german_c_locale_step_as_in_the_c_locale(fault_fmus, tmp_path, backend_name):
    """This process's C library set to German (LC_ALL, restored after): both backends
    instantiate, and step to the same outputs as in the C locale."""
    path = fault_fmus(backend_name, "controller")

    def run():
        s = Slave(path, workdir=tmp_path).init()
        try:
            return drive(s, 0, 30, seed=4)
        finally:
            s.free()
    reference = run()
    saved = locale.setlocale(locale.LC_ALL)
    try:
        locale.setlocale(locale.LC_ALL, "de_DE.UTF-8")
        assert locale.localeconv()["decimal_point"] == ","
        german = run()
    finally:
        locale.setlocale(locale.LC_ALL, saved)
    assert german == reference
