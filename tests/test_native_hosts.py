"""Native FMUs in hosts without Python: a plain C host (tests/c_host/host_native.c) on
linux64 and, under wine, on win64.

* linux64, under ``env -i PATH=/usr/bin:/bin``: the same u as fmpy (1e-12), 50 runs
  exit 0, no libpython loaded;
* win64 host + win64 DLL under wine: the same u as linux64 (1e-12);
* the FMU's ``sources/`` alone, compiled with ``cc`` and the FMI headers' include
  path, give the same u as the shipped linux64 binary;
* 8 threads doing their first fmi2Instantiate at once: 20 runs exit 0, equal u.
"""
import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave

from controller_fmu.core import ControllerConfig
from controller_fmu.native.export import build_native_fmu

HERE = Path(__file__).resolve().parent
HOST = HERE / "c_host" / "host_native.c"
FMI_HEADERS = Path(__import__("fmpy").__file__).parent / "c-code"   # fmpy's copy, not the package's
CLEAN_ENV = ["env", "-i", "PATH=/usr/bin:/bin"]
STEPS, N, TS = 400, 2, 1.0


def _wine():
    for w in (shutil.which("wine64"), "/usr/lib/wine/wine64", shutil.which("wine")):
        if w and os.access(w, os.X_OK):
            return w
    return None


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("native_hosts")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_CACHE_HOME", str(tmp / "cache"))
        fmus = {"controller": build_native_fmu("controller", {"config": ControllerConfig.default(N).to_dict(),
                                                              "Ts": TS}, tmp / "fmus", "hs_ctrl"),
                "plant": build_native_fmu("plant", {"plant": "paper", "params": {}, "Ts": TS}, tmp / "fmus",
                                          "hs_paper")}
    dirs, mds = {}, {}
    for key, path in fmus.items():
        d = tmp / f"x_{key}"
        with zipfile.ZipFile(path) as z:
            z.extractall(d)
        dirs[key], mds[key] = d, read_model_description(str(d / "modelDescription.xml"))
    cc = shutil.which("cc") or shutil.which("gcc")
    host = tmp / "host_native"
    subprocess.run([cc, "-std=c99", "-O1", "-Wall", "-Werror", f"-I{FMI_HEADERS}", "-o", str(host), str(HOST),
                    "-ldl", "-pthread"], check=True, capture_output=True)
    rng = np.random.default_rng(2024)
    R = np.repeat(rng.uniform(-1.0, 1.0, (STEPS // 50, N)), 50, axis=0)   # random steps every 50 samples
    ref = tmp / "ref.csv"
    ref.write_text("\n".join(",".join(repr(float(x)) for x in row) for row in R) + "\n")
    return {"tmp": tmp, "host": host, "dirs": dirs, "mds": mds, "R": R, "ref": ref}


def _vrs(md, names):
    by = {v.name: v.valueReference for v in md.modelVariables}
    return [by[n] for n in names]


def _chan(name):
    return [f"{name}[{i + 1}]" for i in range(N)]


def _lib(setup, key, platform="linux64"):
    suffix = {"linux64": ".so", "win64": ".dll"}[platform]
    return setup["dirs"][key] / "binaries" / platform / (setup["mds"][key].coSimulation.modelIdentifier + suffix)


def _config(setup, path, plant_fmu, libs=None, uris=None):
    """The host's config; libs/uris override the library paths and resource URIs."""
    keys = ["controller"] + (["plant"] if plant_fmu else [])
    lines = [f"{N} {STEPS} {int(plant_fmu)} {TS!r}"]
    for key in keys:
        lib = (libs or {}).get(key) or _lib(setup, key)
        uri = (uris or {}).get(key) or (setup["dirs"][key] / "resources").as_uri()
        lines.append(f"{lib} {uri} {setup['mds'][key].guid}")
    c = setup["mds"]["controller"]
    lines += [" ".join(map(str, _vrs(c, _chan(k)))) for k in ("r", "y", "u")]
    if plant_fmu:
        p = setup["mds"]["plant"]
        lines += [" ".join(map(str, _vrs(p, _chan(k)))) for k in ("u", "y")]
    path.write_text("\n".join(lines) + "\n")
    return path


def _read_u(csv):
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert data.shape == (STEPS, 1 + 2 * N)
    return data[:, 1:1 + N]


def _host_plant(y, u):
    # the host's plant, the same operations as host_native.c
    return [0.6 * y[i] + 0.1 * y[(i + 1) % N] + 0.5 * u[i] for i in range(N)]


def _slave(setup, key, name):
    md = setup["mds"][key]
    s = FMU2Slave(guid=md.guid, unzipDirectory=str(setup["dirs"][key]),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    return s


def _fmpy_u(setup, plant_fmu):
    """The same closed loop, the FMUs in fmpy."""
    c = _slave(setup, "controller", "c")
    p = _slave(setup, "plant", "p") if plant_fmu else None
    cm, R = setup["mds"]["controller"], setup["R"]
    cr, cy, cu = (_vrs(cm, _chan(k)) for k in ("r", "y", "u"))
    if p:
        pu, py = (_vrs(setup["mds"]["plant"], _chan(k)) for k in ("u", "y"))
    y, U = [0.0] * N, []
    for k in range(STEPS):
        t = k * TS
        if p:
            y = p.getReal(py)
        c.setReal(cr, [float(x) for x in R[k]])
        c.setReal(cy, y)
        c.doStep(t, TS)
        u = c.getReal(cu)
        U.append(u)
        if p:
            p.setReal(pu, u)
            p.doStep(t, TS)
        else:
            y = _host_plant(y, u)
    for s in (c, p) if p else (c,):
        s.terminate()
        s.freeInstance()
    return np.array(U)


def _run(cmd, **kw):
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300, **kw)


@pytest.mark.parametrize("plant_fmu", [False, True], ids=["host_plant", "plant_fmu"])
def test_linux_host_without_python_equals_fmpy(setup, plant_fmu):
    tmp = setup["tmp"]
    cfg = _config(setup, tmp / f"cfg_{plant_fmu}.txt", plant_fmu)
    expected = _fmpy_u(setup, plant_fmu)
    assert np.abs(expected).max() > 0.05          # the controller did act
    runs = 50 if not plant_fmu else 5
    first = None
    for i in range(runs):
        out = tmp / f"u_{plant_fmu}_{i}.csv"
        proc = _run(CLEAN_ENV + [str(setup["host"]), "run", str(cfg), str(setup["ref"]), str(out)])
        assert proc.returncode == 0, proc.stderr[-2000:]
        text = out.read_text()
        if first is None:
            first = text
            np.testing.assert_allclose(_read_u(out), expected, rtol=0, atol=1e-12)
        else:
            assert text == first   # every run the same, bit for bit


def test_linux_host_loads_no_libpython(setup):
    cfg = _config(setup, setup["tmp"] / "cfg_ld.txt", True)
    proc = _run(CLEAN_ENV + ["LD_DEBUG=libs", str(setup["host"]), "run", str(cfg), str(setup["ref"]),
                             str(setup["tmp"] / "u_ld.csv")])
    assert proc.returncode == 0, proc.stderr[-2000:]
    loaded = [ln for ln in proc.stderr.splitlines() if "calling init:" in ln]
    assert any("hs_ctrl.so" in ln for ln in loaded)          # LD_DEBUG did report the loads
    assert not [ln for ln in loaded if "python" in ln.lower()], loaded


def test_sources_alone_give_the_shipped_binary_u(setup):
    tmp = setup["tmp"]
    sources = sorted((setup["dirs"]["controller"] / "sources").glob("*.c"))
    fresh = tmp / "fresh" / "hs_ctrl_fresh.so"
    fresh.parent.mkdir()
    cc = shutil.which("cc") or shutil.which("gcc")
    # nothing but the FMI headers' include path (the way tools compile source FMUs)
    proc = _run([cc, "-shared", "-fPIC", f"-I{FMI_HEADERS}", "-o", str(fresh)] + [str(s) for s in sources] +
                ["-lm"])
    assert proc.returncode == 0, proc.stderr[-2000:]
    shipped, rebuilt = tmp / "u_shipped.csv", tmp / "u_fresh.csv"
    for lib, out in ((_lib(setup, "controller"), shipped), (fresh, rebuilt)):
        cfg = _config(setup, tmp / f"cfg_{out.stem}.txt", False, libs={"controller": lib})
        proc = _run(CLEAN_ENV + [str(setup["host"]), "run", str(cfg), str(setup["ref"]), str(out)])
        assert proc.returncode == 0, proc.stderr[-2000:]
    np.testing.assert_allclose(_read_u(rebuilt), _read_u(shipped), rtol=0, atol=1e-12)


def test_eight_threads_instantiate_at_once(setup):
    cfg = _config(setup, setup["tmp"] / "cfg_threads.txt", False)
    for i in range(20):
        proc = _run(CLEAN_ENV + [str(setup["host"]), "threads", str(cfg), str(setup["ref"]), "8"])
        assert proc.returncode == 0, proc.stdout + proc.stderr[-2000:]
        assert proc.stdout.count("same u as thread 0") == 8


# -------------------------------------------------------------------- wine
def _winpath(p: Path) -> str:
    return "Z:" + str(p).replace("/", "\\")


def wine_host(tmp: Path, source: Path, include: Path, exe_name: str, flags=("-O1",)):
    """A win64 C host built from ``source`` with mingw and a wine prefix of its own in ``tmp``
    (yields ``{"wine", "exe", "env"}``); afterwards the prefix's wineserver is stopped and
    waited for, and the server folder wine leaves in /tmp removed. Skips without wine or mingw."""
    w, mingw = _wine(), shutil.which("x86_64-w64-mingw32-gcc")
    if not w or not mingw:
        pytest.skip("wine64 or x86_64-w64-mingw32-gcc missing (.ci/install_native_tools.sh installs them)")
    exe = tmp / exe_name
    subprocess.run([mingw, "-std=c99", *flags, "-Wall", f"-I{include}", "-static-libgcc", "-o", str(exe),
                    str(source)], check=True, capture_output=True)
    home = tmp / "wine_home"
    home.mkdir()
    env = {"PATH": "/usr/bin:/bin", "HOME": str(home), "WINEPREFIX": str(tmp / "wineprefix"),
           "WINEDEBUG": "-all", "WINEDLLOVERRIDES": "mscoree,mshtml,winemenubuilder.exe=d",
           "XDG_CACHE_HOME": str(home / ".cache"), "XDG_CONFIG_HOME": str(home / ".config"),
           "XDG_DATA_HOME": str(home / ".local" / "share")}
    yield {"wine": w, "exe": exe, "env": env}
    server = shutil.which("wineserver") or "/usr/lib/wine/wineserver64"
    if os.access(server, os.X_OK):   # stop this prefix's wineserver (ours alone) and wait for it
        subprocess.run([server, "-k"], env=env, capture_output=True, timeout=60)
        subprocess.run([server, "-w"], env=env, capture_output=True, timeout=60)
    _remove_wine_server_dir(Path(env["WINEPREFIX"]))


@pytest.fixture(scope="module")
def wine(setup):
    yield from wine_host(setup["tmp"], HOST, FMI_HEADERS, "host_native.exe")


def _remove_wine_server_dir(prefix: Path) -> None:
    """wineserver keeps its socket in ``/tmp/wine-XXXXXX/server-<dev>-<inode of the prefix>``
    (in /tmp whatever TMPDIR says) and leaves the folder behind when it exits: remove this
    prefix's, and its parent when nothing else is in it."""
    if not prefix.is_dir():
        return
    st = prefix.stat()
    for server_dir in Path("/tmp").glob(f"wine-*/server-{st.st_dev:x}-{st.st_ino:x}"):
        shutil.rmtree(server_dir, ignore_errors=True)
        try:
            server_dir.parent.rmdir()    # only if empty
        except OSError:
            pass


# the closed loop with the paper plant's FMU amplifies any difference of rounding (to 1e-8
# within 400 samples with libm's tanh, which differs by an ulp between msvcrt and glibc): it
# holds because the controller's tanh is hs_tanh (hs_math.c), the same bits on every platform
@pytest.mark.parametrize("plant_fmu", [False, True], ids=["host_plant", "plant_fmu"])
def test_win64_under_wine_equals_linux64(setup, wine, plant_fmu):
    tmp = setup["tmp"]
    keys = ["controller"] + (["plant"] if plant_fmu else [])
    libs = {k: _winpath(_lib(setup, k, "win64")) for k in keys}
    uris = {k: "file:///" + _winpath(setup["dirs"][k] / "resources").replace("\\", "/") for k in keys}
    cfg = _config(setup, tmp / f"cfg_win_{plant_fmu}.txt", plant_fmu, libs=libs, uris=uris)
    out = tmp / f"u_win_{plant_fmu}.csv"
    proc = _run([wine["wine"], str(wine["exe"]), "run", _winpath(cfg), _winpath(setup["ref"]), _winpath(out)],
                env=wine["env"])
    assert proc.returncode == 0, proc.stdout + proc.stderr[-2000:]
    linux = tmp / f"u_linux_{plant_fmu}.csv"
    cfg_l = _config(setup, tmp / f"cfg_lin_{plant_fmu}.txt", plant_fmu)
    proc = _run(CLEAN_ENV + [str(setup["host"]), "run", str(cfg_l), str(setup["ref"]), str(linux)])
    assert proc.returncode == 0, proc.stderr[-2000:]
    u_win, u_lin = _read_u(out), _read_u(linux)
    assert np.abs(u_lin).max() > 0.05
    np.testing.assert_allclose(u_win, u_lin, rtol=0, atol=1e-12)
