"""The supervisor (D25) through both controller FMUs (native and python backend) in the fmpy
master: its outputs ``mode[i]`` and ``delay[i]`` (Integer) recorded, the same numbers from both
backends and the in-process core, and one ``logStatusWarning`` per change naming the channel,
the evidence and the action -- the same lines from both backends.  FMI 2.0 and 3.0."""
from __future__ import annotations

import numpy as np
import pytest

import plants
from controller_fmu.core import ControllerConfig, HyperstableController
from controller_fmu.core.reference.supervise import change_message
from controller_fmu.export import controller_settings, plant_settings
from controller_fmu.native.export import build_native_fmu
from scenarios.cosim.master import Connection, FMUSpec, Master
from supervisor_cases import square

SAMPLES, PERIOD = 1500, 150


@pytest.fixture(scope="module")
def space(tmp_path_factory):
    """A module folder (the exports' cache is the session's own: tests/conftest.py)."""
    return tmp_path_factory.mktemp("fmu_sup")


def _settings():
    s = controller_settings(1, "default", 1.0)
    s["config"] = ControllerConfig.from_dict(s["config"]).replace(seed=0, delay_max=8).to_dict()
    return s


def _core_run():
    """The core on the inverse-response plant: its u, mode, delay per sample and its change lines."""
    c = HyperstableController(ControllerConfig.from_dict(_settings()["config"]))
    p, R = plants.create("inverse_response"), square(SAMPLES, PERIOD)
    U, M, D, lines = [], [], [], []
    for k in range(SAMPLES):
        before = c.supervision_counts()
        U.append(c.step(R[k], p.y)[0])
        lines += c.supervision_changes(before)
        s = c.supervision()
        M.append(s["mode"][0])
        D.append(s["delay"][0])
        p.step(U[-1:], 1.0)
    return np.array(U), np.array(M), np.array(D), lines


def _fmus(space, backend: str, fmi: str):
    folder = space / f"{backend}_{fmi}"
    if backend == "native":
        kw = {"fmi": 2 if fmi == "2.0" else 3}
        return (build_native_fmu("controller", _settings(), folder, "HyperstableController", **kw),
                build_native_fmu("plant", plant_settings("inverse_response", 1.0), folder, "Plant_Inverse", **kw))
    from controller_fmu.fmu.build import build_fmu
    return (build_fmu("controller", _settings(), folder, "HyperstableController"),
            build_fmu("plant", plant_settings("inverse_response", 1.0), folder, "Plant_Inverse"))


def _cosim(ctrl, plant):
    conns = [Connection("plant", "y[1]", "controller", "y[1]"), Connection("controller", "u[1]", "plant", "u[1]")]
    m = Master([FMUSpec("controller", ctrl), FMUSpec("plant", plant)], conns, 1.0, "gauss-seidel", logging_on=True)
    table = m.run(SAMPLES, {("controller", "r[1]"): square(SAMPLES, PERIOD)[:, 0]}, record="controller")
    return table, [w for w in m.warnings if w.startswith("supervisor")]


@pytest.fixture(scope="module")
def core():
    return _core_run()


@pytest.mark.parametrize("backend, fmi", [("native", "2.0"), ("native", "3.0"), ("python", "2.0")])
def test_mode_and_delay_are_outputs_and_each_change_is_logged_once(space, core, backend, fmi):
    U, M, D, lines = core
    # the case goes through the conservative law and back with another delay (D25's modes 0 -> 1 -> 0)
    assert set(M) == {0, 1} and set(D) == {1, 3} and len(lines) >= 2
    table, warnings = _cosim(*_fmus(space, backend, fmi))
    np.testing.assert_allclose(np.asarray(table["u[1]"]), U, rtol=0, atol=1e-9)
    assert np.array_equal(np.asarray(table["mode[1]"]), M)
    assert np.array_equal(np.asarray(table["delay[1]"]), D)
    assert warnings == lines


#: The two ways to mode 2 (tests/supervisor_cases.py): the bank settles on the delay that failed
#: (a bank of delay 1 only on a dead time of 3), or on one of its two longest delays with the loop
#: too still to learn more (delays 1 and 2 on a 0.97 resonance); the words the message gives.
FOR_GOOD = {"failed": ("dead_time", {"delay": 3.0}, 1, 100, "which failed before"),
            "edge": ("resonant", {"rho": 0.97}, 2, 200, "one of its two longest")}


def _for_good_fmus(space, backend: str, case: str):
    plant, params, delay_max = FOR_GOOD[case][:3]
    s = _settings()
    s["config"] = ControllerConfig.from_dict(s["config"]).replace(delay_max=delay_max).to_dict()
    folder = space / f"good_{case}_{backend}"
    ps = plant_settings(plant, 1.0, params)
    if backend == "native":
        return (build_native_fmu("controller", s, folder, "HyperstableController"),
                build_native_fmu("plant", ps, folder, "Plant"))
    from controller_fmu.fmu.build import build_fmu
    return build_fmu("controller", s, folder, "HyperstableController"), build_fmu("plant", ps, folder, "Plant")


@pytest.mark.parametrize("case", sorted(FOR_GOOD))
@pytest.mark.parametrize("backend", ["native", "python"])
def test_the_change_to_conservative_for_good_is_logged(space, backend, case):
    """Modes 0 -> 1 -> 2: both changes are logged, the one to mode 2 with its evidence."""
    ctrl, plant = _for_good_fmus(space, backend, case)
    period, words = FOR_GOOD[case][3:]
    conns = [Connection("plant", "y[1]", "controller", "y[1]"), Connection("controller", "u[1]", "plant", "u[1]")]
    m = Master([FMUSpec("controller", ctrl), FMUSpec("plant", plant)], conns, 1.0, "gauss-seidel", logging_on=True)
    table = m.run(2000, {("controller", "r[1]"): square(2000, period)[:, 0]}, record="controller")
    lines = [w for w in m.warnings if w.startswith("supervisor")]
    assert list(np.unique(np.asarray(table["mode[1]"]))) == [0, 1, 2]
    assert len(lines) == 2 and "mode 1" in lines[0] and "mode 2" in lines[1] and words in lines[1], lines


def test_the_c_message_is_the_python_one():
    """hs_controller_supervisor_message writes change_message's text for every transition."""
    import ctypes

    from controller_fmu.native.ctypes_controller import compile_shared, load_library
    import tempfile
    from pathlib import Path
    with tempfile.TemporaryDirectory() as tmp:
        lib = load_library(compile_shared(Path(tmp) / "libhs.so"))
        fn = lib.hs_controller_supervisor_message
        fn.restype = ctypes.c_char_p
        fn.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.c_int, ctypes.c_longlong] + [ctypes.c_int] * 6
        buf = ctypes.create_string_buffer(400)
        for args in [(0, 17, 0, 1, 1, 1, 1, 0), (1, 900, 1, 1, 0, 3, 3, 0), (0, 5, 1, 2, 2, 2, 3, 1),
                     (0, 6, 1, 2, 2, 2, 8, 0), (2, 123456, 0, 1, 0, 4, 4, 0)]:
            assert fn(buf, 400, *args).decode() == change_message(*args), args
