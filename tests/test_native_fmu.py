"""The native FMUs (controller_fmu/native): the FMI 2.0 layer in C and the builder.

Every FMU is exported into tmp_path with XDG_CACHE_HOME in tmp_path too; each
instance is driven through fmpy's FMU2Slave, and through ctypes where fmpy cannot
pass the argument (NULL pointers, a bad resource location).
"""
from __future__ import annotations

import ctypes
import math
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.fmi2 import (FMU2Slave, fmi2Boolean, fmi2Real)
from fmpy.validation import validate_fmu  # noqa: E402

import plants  # noqa: E402
from controller_fmu.core import ControllerConfig  # noqa: E402
from controller_fmu.export import controller_settings, pi_settings, plant_identifier, plant_settings  # noqa: E402
from controller_fmu.native.export import DESCRIPTION_FILE, build_native_fmu  # noqa: E402
from fmi_helpers import Instance  # noqa: E402
from scenarios import paper_reference  # noqa: E402
from scenarios.cosim.master import Connection, FMUSpec, Master  # noqa: E402

OK, WARNING, DISCARD, ERROR = 0, 1, 2, 3
fmi2LastSuccessfulTime, fmi2Terminated, fmi2DoStepStatus = 2, 3, 0


@pytest.fixture(scope="module")
def space(tmp_path_factory):
    """A module folder with its own XDG cache (exports never touch the user's)."""
    root = tmp_path_factory.mktemp("native")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_CACHE_HOME", str(root / "cache"))
        yield root


@pytest.fixture(scope="module")
def ctrl_fmu(space):
    return build_native_fmu("controller", controller_settings(2, "default", 1.0), space / "ctrl",
                            "HyperstableController")


@pytest.fixture(scope="module")
def plant_fmu(space):
    return build_native_fmu("plant", plant_settings("paper", 1.0), space / "plant", "Plant_Paper")


class Slave(Instance):
    """One FMU instance in fmpy with its log; ``call`` returns the status instead of raising."""

    counter = 0

    def __init__(self, path, workdir, logging=True, name=None):
        Slave.counter += 1
        self.name = name or f"inst{Slave.counter}"
        super().__init__(path, self.name, logging, str(Path(workdir) / f"x{Slave.counter}"))

    def init(self, real=None, integer=None, boolean=None, start=0.0):
        self.s.setupExperiment(startTime=start)
        self.s.enterInitializationMode()
        for values, fn in ((real, self.s.setReal), (integer, self.s.setInteger), (boolean, self.s.setBoolean)):
            if values:
                fn([self.vr[k] for k in values], list(values.values()))
        return self.call("exitInitializationMode")

    def set(self, **values):
        self.s.setReal([self.vr[k.replace("_", "[") + "]"] for k in values], list(values.values()))

    def step(self, r, y, t, h=1.0):
        n = len(r)
        self.s.setReal([self.vr[f"r[{i + 1}]"] for i in range(n)] + [self.vr[f"y[{i + 1}]"] for i in range(n)],
                       list(r) + list(y))
        return self.call("doStep", t, h)

    def u(self, n=2):
        return self.get(*[f"u[{i + 1}]" for i in range(n)])

    state = Instance.state_bytes

    def free(self):
        self.s.freeInstance()


def _signals(samples=60, n=2, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.2, 1.0, (samples, n)), rng.uniform(-0.2, 1.2, (samples, n))


# ------------------------------------------------------------------ validation
@pytest.mark.parametrize("channels", [1, 2, 5])
@pytest.mark.parametrize("preset", ["default", "paper"])
def test_controller_fmu_validates(space, channels, preset):
    path = build_native_fmu("controller", controller_settings(channels, preset, 0.5), space / f"v{channels}{preset}",
                            "HyperstableController")
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert md.coSimulation.canHandleVariableCommunicationStepSize
    assert not md.coSimulation.needsExecutionTool
    assert md.defaultExperiment.stepSize == "0.5"
    with zipfile.ZipFile(path) as z:
        names = z.namelist()
    assert "binaries/linux64/HyperstableController.so" in names
    assert f"resources/{DESCRIPTION_FILE}" in names
    assert "sources/fmi2_cosim.c" in names
    assert len([v for v in md.modelVariables if v.name.startswith("u[")]) == channels


@pytest.fixture(scope="module")
def native_plant_names(space):
    from controller_fmu.native.export import native_plants
    return native_plants()


@pytest.mark.parametrize("plant", plants.names())
def test_plant_fmu_validates(space, plant, native_plant_names):
    if plant not in native_plant_names:      # the builder refuses what the library lacks
        with pytest.raises(ValueError, match="no native implementation"):
            build_native_fmu("plant", plant_settings(plant, 1.0), space / f"p_{plant}", plant_identifier(plant))
        assert not (space / f"p_{plant}" / f"{plant_identifier(plant)}.fmu").exists()
        return
    path = build_native_fmu("plant", plant_settings(plant, 1.0), space / f"p_{plant}", plant_identifier(plant))
    assert validate_fmu(str(path)) == []
    s = Slave(path, space / "w")
    assert s.init() == OK
    cls = plants.get(plant)
    y0 = cls().y
    assert np.allclose(s.get(*[f"y[{i + 1}]" for i in range(cls.n_y)]), y0, rtol=0, atol=1e-12)
    u = [1.0] * cls.n_u
    s.s.setReal([s.vr[f"u[{i + 1}]"] for i in range(cls.n_u)], u)
    assert s.call("doStep", 0.0, 1.0) == OK
    ref = cls()
    want = ref.step(np.array(u), 1.0) if not cls.discrete else ref.step(np.array(u))
    assert np.allclose(s.get(*[f"y[{i + 1}]" for i in range(cls.n_y)]), want, rtol=0, atol=1e-12)
    s.free()


def test_the_paper_plants_are_native(native_plant_names):
    assert {"paper", "narendra", "quadruple_tank", "switching", "coupled3"} <= set(native_plant_names)


def test_small_kinds_validate_and_run(space):
    pi = build_native_fmu("pi", pi_settings(2), space / "pi", "DiscretePI")
    ref = build_native_fmu("reference", {"table": [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]], "Ts": 1.0},
                           space / "ref", "Reference")
    pas = build_native_fmu("passthrough", {"inputs": ["r[1]", "r[2]", "y[1]", "y[2]"], "outputs": ["u[1]", "u[2]"],
                                           "source": [2, 3], "Ts": 1.0}, space / "pas", "PassThrough")
    for p in (pi, ref, pas):
        assert validate_fmu(str(p)) == []
    s = Slave(ref, space / "w")
    assert s.init() == OK
    seen = [s.get("r[1]", "r[2]")]
    for k in range(4):
        assert s.call("doStep", float(k), 1.0) == OK
        seen.append(s.get("r[1]", "r[2]"))
    assert seen == [[1, 2], [3, 4], [5, 6], [5, 6], [5, 6]]
    s = Slave(pas, space / "w")
    assert s.init() == OK
    s.s.setReal([s.vr["y[1]"], s.vr["y[2]"]], [7.0, 8.0])
    assert s.get("u[1]", "u[2]") == [0.0, 0.0]        # copies only in doStep
    assert s.call("doStep", 0.0, 1.0) == OK
    assert s.get("u[1]", "u[2]") == [7.0, 8.0]
    from controller_fmu.core.pi import DiscretePI
    s = Slave(pi, space / "w")
    assert s.init() == OK
    core = DiscretePI([0.5] * 2, [0.3] * 2, [-5.0] * 2, [5.0] * 2)
    R, Y = _signals(20)
    for k in range(20):
        assert s.step(R[k], Y[k], float(k)) == OK
        assert np.allclose(s.u(), core.step(R[k], Y[k]), rtol=0, atol=1e-14)


# ------------------------------------------------------------- against python
def _loop(ctrl, plant, mode, samples, h=1.0, per=1):
    R = paper_reference(samples)
    conns = [Connection("plant", f"y[{i}]", "controller", f"y[{i}]") for i in (1, 2)]
    conns += [Connection("controller", f"u[{i}]", "plant", f"u[{i}]") for i in (1, 2)]
    m = Master([FMUSpec("controller", ctrl), FMUSpec("plant", plant)], conns, h, mode)
    inputs = {("controller", f"r[{i + 1}]"): np.repeat(R[:, i], per) for i in range(2)}
    return m.run(samples * per, inputs, record="controller")


@pytest.mark.parametrize("mode", ["gauss-seidel", "jacobi"])
def test_closed_loop_equals_python_backend(space, mode):
    from controller_fmu.fmu.build import build_fmu
    settings = controller_settings(2, "default", 1.0)
    if mode == "jacobi":
        settings["config"] = ControllerConfig.from_dict(settings["config"]).replace(input_delay=2).to_dict()
    ps = plant_settings("paper", 1.0)
    folder = space / f"loop_{mode}"
    native = (build_native_fmu("controller", settings, folder / "n", "HyperstableController"),
              build_native_fmu("plant", ps, folder / "n", "Plant_Paper"))
    python = (build_fmu("controller", settings, folder / "p", "HyperstableController"),
              build_fmu("plant", ps, folder / "p", "Plant_Paper"))
    a, b = _loop(*native, mode, 5000), _loop(*python, mode, 5000)
    assert len(a) == len(b) == 5000
    for name in ("u[1]", "u[2]", "y[1]", "y[2]", "e[1]", "a_hat[2]", "b_hat[1]", "f0_hat[2]", "kp[1]", "k1[1]",
                 "k4[2]", "spr_ok[1]"):
        assert np.max(np.abs(np.asarray(a[name]) - np.asarray(b[name]))) <= 1e-9, name
    assert np.ptp(np.asarray(a["u[1]"])) > 0.1       # the loop did something


def test_quarter_steps_equal_full_steps(ctrl_fmu, plant_fmu):
    full = _loop(ctrl_fmu, plant_fmu, "gauss-seidel", 300)
    quarter = _loop(ctrl_fmu, plant_fmu, "gauss-seidel", 300, h=0.25, per=4)
    for name in ("u[1]", "u[2]", "y[1]", "y[2]", "k4[1]"):
        assert np.array_equal(np.asarray(full[name]), np.asarray(quarter[name])[::4]), name


def test_off_period_step_warns_once(ctrl_fmu, space):
    s = Slave(ctrl_fmu, space / "w")
    assert s.init() == OK
    for k in range(8):
        assert s.step([0.5, 0.5], [0.1, 0.1], k * 0.25, 0.25) == OK
    warnings = s.messages(WARNING)
    assert len(warnings) == 1 and "differs from the sample period" in warnings[0]
    s.free()


# ----------------------------------------------------------------- bad input
@pytest.mark.parametrize("bad", [math.nan, math.inf, 2e6])
def test_bad_input_discards_and_changes_nothing(ctrl_fmu, space, bad):
    R, Y = _signals(30)
    s, twin = Slave(ctrl_fmu, space / "w"), Slave(ctrl_fmu, space / "w")
    assert s.init() == OK and twin.init() == OK
    for k in range(10):
        assert s.step(R[k], Y[k], float(k)) == OK
        assert twin.step(R[k], Y[k], float(k)) == OK
    s.s.setReal([s.vr[n] for n in ("r[1]", "r[2]", "y[1]", "y[2]")], list(R[10]) + list(Y[10]))
    before = s.state()
    assert s.step([R[10][0], bad], Y[10], 10.0) == DISCARD
    msg = s.messages(DISCARD)[-1]
    assert "r[2]" in msg and "step discarded, state unchanged" in msg and "t = 10.0" in msg
    value = ctypes.c_double()
    s.s.fmi2GetRealStatus(s.s.component, fmi2LastSuccessfulTime, ctypes.byref(value))
    assert value.value == 10.0
    terminated = fmi2Boolean(1)
    assert s.s.fmi2GetBooleanStatus(s.s.component, fmi2Terminated, ctypes.byref(terminated)) == OK
    assert terminated.value == 0
    s.s.setReal([s.vr["r[2]"]], [R[10][1]])         # the inputs as before, so the states compare equal
    assert s.state() == before
    for k in range(10, 30):                          # the retry of the same step works
        assert s.step(R[k], Y[k], float(k)) == OK
        assert twin.step(R[k], Y[k], float(k)) == OK
        assert s.u() == twin.u()
    s.free()
    twin.free()


def test_bad_input_message_equals_python_backend(ctrl_fmu, space):
    from controller_fmu.fmu.build import build_fmu
    py = build_fmu("controller", controller_settings(2, "default", 1.0), space / "pymsg", "HyperstableController")
    msgs = []
    for path in (ctrl_fmu, py):
        s = Slave(path, space / "w")
        assert s.init() == OK
        assert s.step([math.nan, 0.0], [0.0, 0.0], 0.0) == DISCARD
        msgs.append(s.messages(DISCARD)[-1])
        s.free()
    assert msgs[0] == msgs[1]


def test_plant_bad_input_discards(plant_fmu, space):
    s = Slave(plant_fmu, space / "w")
    assert s.init() == OK
    s.s.setReal([s.vr["u[1]"]], [math.nan])
    assert s.call("doStep", 0.0, 1.0) == DISCARD
    assert "u[1] = nan is not finite" in s.messages(DISCARD)[-1]
    s.s.setReal([s.vr["u[1]"]], [0.5])
    assert s.call("doStep", 0.0, 1.0) == OK
    s.free()


# ------------------------------------------------------------ invalid settings
def test_invalid_parameter_is_an_error_at_initialisation(ctrl_fmu, space):
    s = Slave(ctrl_fmu, space / "w")
    assert s.init(real={"eta": -1.0}) == ERROR
    msg = s.messages(ERROR)[-1]
    assert "eta" in msg and "allowed" in msg
    # still in initialisation mode: a corrected value is accepted
    s.s.setReal([s.vr["eta"]], [0.15])
    assert s.call("exitInitializationMode") == OK
    s.free()
    s = Slave(ctrl_fmu, space / "w")
    assert s.init(real={"Ts": 0.0}) == ERROR
    assert "Ts = 0.0 is out of range" in s.messages(ERROR)[-1]
    s = Slave(ctrl_fmu, space / "w")
    assert s.init(integer={"output": 7}) == ERROR
    assert "output = 7" in s.messages(ERROR)[-1]


def test_invalid_plant_parameter(space):
    path = build_native_fmu("plant", plant_settings("quadruple_tank", 1.0), space / "qt", "Plant_QuadrupleTank")
    s = Slave(path, space / "w")
    assert s.init(real={"gamma1": 1.5}) == ERROR
    assert "gamma1 = 1.5 is out of range; allowed: [0, 1]" in s.messages(ERROR)[-1]


# ----------------------------------------------------------------- call order
def test_call_order_and_arguments(ctrl_fmu, space):
    s = Slave(ctrl_fmu, space / "w")
    assert s.call("doStep", 0.0, 1.0) == ERROR                      # before initialisation
    assert "illegal call sequence" in s.messages(ERROR)[-1]
    assert s.call("exitInitializationMode") == ERROR
    assert s.init() == OK
    assert s.call("setupExperiment", None, 0.0) == ERROR
    assert s.call("enterInitializationMode") == ERROR
    assert s.call("setReal", [s.vr["u[1]"]], [1.0]) == ERROR         # an output
    assert "is an output" in s.messages(ERROR)[-1]
    assert s.call("setReal", [s.vr["eta"]], [0.2]) == ERROR          # a fixed parameter after init
    assert "fixed parameter" in s.messages(ERROR)[-1]
    assert s.call("getReal", [10**6]) == ERROR                       # unknown value reference
    assert s.call("getReal", [s.vr["adapt"]]) == ERROR               # wrong type
    assert s.call("getString", [0]) == ERROR
    assert s.call("setString", [0], ["x"]) == ERROR
    assert s.call("doStep", 0.0, 0.0) == ERROR                       # h = 0
    assert s.call("doStep", 0.0, -1.0) == ERROR
    assert s.step([0.5, 0.5], [0.0, 0.0], 0.0) == OK
    assert s.call("doStep", 0.0, 1.0) == ERROR                       # time backwards
    assert "expected 1.0" in s.messages(ERROR)[-1]
    assert s.call("doStep", 2.0, 1.0) == ERROR                       # a gap
    t0 = time.perf_counter()
    assert s.call("doStep", 1.0, 1e300) == ERROR                     # huge h: prompt refusal
    assert time.perf_counter() - t0 < 1.0
    assert "at most" in s.messages(ERROR)[-1]
    assert s.step([0.5, 0.5], [0.0, 0.0], 1.0) == OK                 # none of that changed anything
    assert s.call("terminate") == OK
    assert s.call("doStep", 2.0, 1.0) == ERROR                       # after terminate
    assert s.call("reset") == OK
    assert s.init() == OK
    assert s.step([0.5, 0.5], [0.0, 0.0], 0.0) == OK
    s.free()


def test_huge_step_of_continuous_plant_returns(space):
    path = build_native_fmu("plant", plant_settings("quadruple_tank", 1.0), space / "qt2", "Plant_QuadrupleTank")
    s = Slave(path, space / "w")
    assert s.init() == OK
    t0 = time.perf_counter()
    assert s.call("doStep", 0.0, 1e300) == ERROR
    assert time.perf_counter() - t0 < 1.0
    assert s.call("doStep", 0.0, 1.0) == OK
    s.free()


def test_status_queries(ctrl_fmu, space):
    s = Slave(ctrl_fmu, space / "w")
    assert s.init() == OK
    assert s.step([0.5, 0.5], [0.0, 0.0], 0.0, 1.0) == OK
    b, r, st = fmi2Boolean(1), fmi2Real(0.0), ctypes.c_int(0)
    assert s.s.fmi2GetBooleanStatus(s.s.component, fmi2Terminated, ctypes.byref(b)) == OK and b.value == 0
    assert s.s.fmi2GetRealStatus(s.s.component, fmi2LastSuccessfulTime, ctypes.byref(r)) == OK and r.value == 1.0
    lib, c = _lib(s), _component(s)
    assert lib.fmi2GetStatus(c, fmi2DoStepStatus, ctypes.byref(st)) == DISCARD
    assert lib.fmi2GetIntegerStatus(c, fmi2LastSuccessfulTime, ctypes.byref(st)) == DISCARD
    assert lib.fmi2GetBooleanStatus(c, fmi2LastSuccessfulTime, ctypes.byref(b)) == DISCARD
    assert lib.fmi2GetRealStatus(c, fmi2Terminated, ctypes.byref(r)) == DISCARD
    assert lib.fmi2CancelStep(c) == ERROR
    s.free()


# --------------------------------------------------------------------- state
def test_state_round_trip_equals_twin(ctrl_fmu, space):
    R, Y = _signals(60)
    a, b = Slave(ctrl_fmu, space / "w"), Slave(ctrl_fmu, space / "w")
    assert a.init() == OK and b.init() == OK
    for k in range(20):
        assert a.step(R[k], Y[k], float(k)) == OK
    st = a.s.getFMUstate()
    raw = a.s.serializeFMUstate(st)
    ref = []
    for k in range(20, 40):
        assert a.step(R[k], Y[k], float(k)) == OK
        ref.append(a.u())
    a.s.setFMUstate(st)                                  # rewind in place
    a.s.freeFMUstate(st)
    again = []
    for k in range(20, 40):
        assert a.step(R[k], Y[k], float(k)) == OK
        again.append(a.u())
    assert again == ref
    copy = b.s.deSerializeFMUstate(raw)                  # into another instance
    b.s.setFMUstate(copy)
    b.s.freeFMUstate(copy)
    assert b.state() == raw
    other = []
    for k in range(20, 40):
        assert b.step(R[k], Y[k], float(k)) == OK
        other.append(b.u())
    assert other == ref
    a.free()
    b.free()


def test_crafted_state_is_refused_and_nothing_changes(ctrl_fmu, space):
    R, Y = _signals(40)
    s, twin = Slave(ctrl_fmu, space / "w"), Slave(ctrl_fmu, space / "w")
    assert s.init() == OK and twin.init() == OK
    for k in range(10):
        assert s.step(R[k], Y[k], float(k)) == OK
        assert twin.step(R[k], Y[k], float(k)) == OK
    raw = s.state()
    before = raw
    damaged = [raw[:len(raw) // 2], raw[:10], b"", raw + b"\0", raw[:100] + bytes([raw[100] ^ 1]) + raw[101:],
               b"X" + raw[1:]]
    for blob in damaged:
        if not blob:
            continue
        try:
            s.s.deSerializeFMUstate(blob)
        except FMICallException as exc:
            assert exc.status == ERROR
        else:
            raise AssertionError("a damaged state was accepted")
    # a well-formed state (checksum right) whose parameter eta is not the one its model block uses
    import struct
    crafted = bytearray(raw)
    at = 104 + 8 * s.vr["eta"]
    crafted[at:at + 8] = struct.pack("<d", 0.3)
    crafted[96:104] = bytes(8)
    crafted[96:104] = struct.pack("<Q", _fnv1a(bytes(crafted)))
    with pytest.raises(FMICallException):
        s.s.deSerializeFMUstate(bytes(crafted))
    assert s.state() == before
    for k in range(10, 40):
        assert s.step(R[k], Y[k], float(k)) == OK
        assert twin.step(R[k], Y[k], float(k)) == OK
        assert s.u() == twin.u()
    assert any("unchanged" in m or "nothing was changed" in m for m in s.messages(ERROR))
    s.free()
    twin.free()


def test_state_of_another_fmu_is_refused(ctrl_fmu, plant_fmu, space):
    c, p = Slave(ctrl_fmu, space / "w"), Slave(plant_fmu, space / "w")
    assert c.init() == OK and p.init() == OK
    with pytest.raises(FMICallException):
        c.s.deSerializeFMUstate(p.state())
    c.free()
    p.free()


def test_reset_and_independent_instances(ctrl_fmu, space):
    R, Y = _signals(30)
    a, b = Slave(ctrl_fmu, space / "w"), Slave(ctrl_fmu, space / "w")
    assert a.init() == OK and b.init() == OK
    first = []
    for k in range(30):
        assert a.step(R[k], Y[k], float(k)) == OK
        assert b.step(Y[k], R[k], float(k)) == OK                 # other inputs, interleaved
        first.append(a.u())
    assert a.call("reset") == OK
    assert a.init() == OK
    for k in range(30):
        assert a.step(R[k], Y[k], float(k)) == OK
        assert a.u() == first[k]
    a.free()
    b.free()


# ------------------------------------------------------------- C-level checks
def _lib(s: Slave):
    """The instance's library through ctypes, with argument types of its own (not fmpy's)."""
    lib = ctypes.CDLL(str(Path(s.dir) / "binaries" / "linux64" / f"{s.md.coSimulation.modelIdentifier}.so"))
    lib.fmi2Instantiate.restype = ctypes.c_void_p
    lib.fmi2Instantiate.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p,
                                    ctypes.c_void_p, ctypes.c_int, ctypes.c_int]
    lib.fmi2FreeInstance.argtypes = [ctypes.c_void_p]
    for name in ("fmi2GetReal", "fmi2SetReal"):
        getattr(lib, name).argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p]
    lib.fmi2GetFMUstate.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    for name in ("fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus", "fmi2GetBooleanStatus"):
        getattr(lib, name).argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p]
    lib.fmi2CancelStep.argtypes = [ctypes.c_void_p]
    return lib


def _component(s: Slave) -> int:
    c = s.s.component
    return c.value if isinstance(c, ctypes.c_void_p) else c


def _fnv1a(data: bytes) -> int:
    h = 14695981039346656037
    for b in data:
        h = ((h ^ b) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    return h


def test_null_arguments_and_bad_instantiate(ctrl_fmu, space):
    s = Slave(ctrl_fmu, space / "w")
    assert s.init() == OK
    lib, c = _lib(s), _component(s)
    vr = (ctypes.c_uint * 1)(0)
    val = (ctypes.c_double * 1)()
    assert lib.fmi2GetReal(c, None, ctypes.c_size_t(1), val) == ERROR
    assert lib.fmi2GetReal(c, vr, ctypes.c_size_t(1), None) == ERROR
    assert lib.fmi2SetReal(c, None, ctypes.c_size_t(1), val) == ERROR
    assert lib.fmi2GetReal(c, None, ctypes.c_size_t(0), None) == OK
    assert lib.fmi2GetFMUstate(c, None) == ERROR
    assert lib.fmi2GetBooleanStatus(c, fmi2Terminated, None) == ERROR
    assert sum("must not be NULL" in m for m in s.messages(ERROR)) >= 5
    cb = ctypes.byref(s.cb)
    res = Path(s.dir) / "resources"
    guid = s.md.guid.encode()
    uri = res.as_uri().encode()
    good = lib.fmi2Instantiate(b"x", 1, guid, uri, cb, 0, 0)
    assert good is not None
    lib.fmi2FreeInstance(good)
    for name, typ, g, loc in ((b"x", 1, guid, None), (b"x", 1, guid, b""), (b"x", 1, b"", uri),
                              (b"x", 1, b"{wrong}", uri), (b"x", 0, guid, uri), (b"", 1, guid, uri),
                              (b"x", 1, guid, b"http://host/x"), (b"x", 1, guid, b"relative/path")):
        n = len(s.log)
        assert lib.fmi2Instantiate(name, typ, g, loc, cb, 0, 0) is None
        assert len(s.log) > n and s.log[-1][0] == ERROR
    # other spellings of the same folder
    for form in ("file:" + str(res), "file://localhost" + str(res), res.as_uri() + "/"):
        inst = lib.fmi2Instantiate(b"x", 1, guid, form.encode(), cb, 0, 0)
        assert inst is not None, form
        lib.fmi2FreeInstance(inst)
    s.free()


def test_resource_path_with_percent_escapes(ctrl_fmu, space):
    s = Slave(ctrl_fmu, space / "with space %")
    assert "%20" in (Path(s.dir) / "resources").as_uri()
    assert s.init() == OK
    assert s.step([0.5, 0.5], [0.0, 0.0], 0.0) == OK
    s.free()


def test_damaged_description_is_refused(ctrl_fmu, space):
    s = Slave(ctrl_fmu, space / "w")
    lib = _lib(s)
    res = Path(s.dir) / "resources"
    desc = res / DESCRIPTION_FILE
    text = desc.read_text()
    for bad in (text.replace("hyperstable_native 1", "hyperstable_native 2"), text[: len(text) // 2],
                text.replace("end\n", "end\nextra\n"), text.replace(" Real input ", " Real  input ", 1)):
        desc.write_text(bad)
        n = len(s.log)
        assert lib.fmi2Instantiate(b"x", 1, s.md.guid.encode(), res.as_uri().encode(), ctypes.byref(s.cb), 0,
                                   0) is None
        assert "hyperstable_native.txt" in s.log[n][2]
    desc.write_text(text)
    s.free()


# ------------------------------------------------------------------- builder
def test_export_is_atomic_and_guid_follows_settings(space):
    out = space / "atomic"
    a = build_native_fmu("controller", controller_settings(1, "default", 1.0), out, "C")
    guid_a = read_model_description(str(a)).guid
    first = a.read_bytes()
    with pytest.raises(ValueError):
        build_native_fmu("controller", {"config": {"n": 1, "eta": -1.0}, "Ts": 1.0}, out, "C")
    assert a.read_bytes() == first                         # a failed export leaves the FMU as it was
    assert sorted(p.name for p in out.iterdir()) == ["C.fmu"]
    b = build_native_fmu("controller", controller_settings(1, "paper", 1.0), out, "C")
    assert read_model_description(str(b)).guid != guid_a
    c = build_native_fmu("controller", controller_settings(1, "default", 1.0), out, "C")
    assert read_model_description(str(c)).guid == guid_a
    with pytest.raises(ValueError, match="identifier"):
        build_native_fmu("controller", controller_settings(1, "default", 1.0), out, "1bad")


def test_linux_binary_needs_no_python(ctrl_fmu, space):
    from controller_fmu.native.build import elf_needed, elf_undefined
    d = extract(str(ctrl_fmu), unzipdir=str(space / "nm"))
    lib = Path(d) / "binaries" / "linux64" / "HyperstableController.so"
    assert set(elf_needed(lib)) <= {"libc.so.6", "libm.so.6"}
    assert not [name for name in elf_undefined(lib) if name.startswith("Py")]


def test_windows_resource_uris(space):
    """The URI parser as the win64 library compiles it (_WIN32): drive letters, wine's Z:."""
    import shutil
    import subprocess
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    src = Path(__file__).resolve().parents[1] / "controller_fmu" / "native" / "src"
    main = space / "uri_main.c"
    main.write_text('''#include <stdio.h>
#include "hs_fmu_desc.h"
int main(int argc, char **argv) {
    char path[512], msg[512];
    int i;
    for (i = 1; i < argc; i++) {
        if (hs_uri_to_path(argv[i], path, sizeof path, msg, sizeof msg)) printf("ERROR %s\\n", msg);
        else printf("%s\\n", path);
    }
    return 0;
}
''')
    exe = space / "uri_main"
    subprocess.run([cc, "-std=c99", "-D_WIN32", f"-I{src}", "-o", str(exe), str(main), str(src / "hs_fmu_desc.c"),
                    str(src / "hs_locale.c"), "-lm"], check=True)
    uris = ["file:///C:/Users/a%20b/resources", "file:///Z:/tmp/x/resources/", "file://localhost/D:/r",
            "file:/E:/r", "file:///tmp/unix", "file://server/share", "C:/no/scheme", "file:///x%4"]
    out = subprocess.run([str(exe), *uris], capture_output=True, text=True, check=True).stdout.splitlines()
    assert out[:5] == ["C:/Users/a b/resources", "Z:/tmp/x/resources", "D:/r", "E:/r", "/tmp/unix"]
    assert all(line.startswith("ERROR") for line in out[5:])


def test_sources_compile_into_an_equal_library(ctrl_fmu, space):
    import shutil
    import subprocess
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    d = Path(extract(str(ctrl_fmu), unzipdir=str(space / "src_build")))
    headers = Path(fmpy.__file__).parent / "c-code"
    lib = d / "binaries" / "linux64" / "HyperstableController.so"
    shipped = Slave(ctrl_fmu, space / "w")
    subprocess.run([cc, "-shared", "-fPIC", "-std=c99", "-ffp-contract=off", "-O2", f"-I{headers}", "-o",
                    str(lib), *sorted(map(str, (d / "sources").glob("*.c"))), "-lm"], check=True)
    rebuilt_zip = space / "rebuilt.fmu"
    with zipfile.ZipFile(rebuilt_zip, "w") as z:
        for p in d.rglob("*"):
            if p.is_file():
                z.write(p, str(p.relative_to(d)))
    rebuilt = Slave(rebuilt_zip, space / "w")
    R, Y = _signals(50)
    assert shipped.init() == OK and rebuilt.init() == OK
    for k in range(50):
        assert shipped.step(R[k], Y[k], float(k)) == OK and rebuilt.step(R[k], Y[k], float(k)) == OK
        assert np.allclose(shipped.u(), rebuilt.u(), rtol=0, atol=1e-12)
    shipped.free()
    rebuilt.free()


def test_a_description_beyond_the_channel_arrays_is_refused_at_instantiate(tmp_path):
    """A pass-through with more inputs than the FMI layer's per-channel arrays (64) is refused, not overrun."""
    inputs = [f"x[{i}]" for i in range(1, 66)]
    settings = {"inputs": inputs, "outputs": ["y"], "source": [64], "Ts": 1.0, "description": "too wide"}
    path = build_native_fmu("passthrough", settings, tmp_path, "Wide")
    md = read_model_description(str(path))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path), unzipdir=str(tmp_path / "x")),
                      modelIdentifier="Wide", instanceName="wide")
    with pytest.raises(Exception):
        slave.instantiate()
