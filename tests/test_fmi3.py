"""FMI 3.0 FMUs of the native backend (``--fmi 3``, ``--fmi 3 --clock``) in fmpy.

* ``fmpy validate`` and ``hyperstable validate`` find no problem in any FMI 3.0 FMU:
  the controller (presets default and paper, 1, 2, 5 channels; clocked too) and every
  plant of the registry;
* the FMI 3.0 controller equals the FMI 2.0 one to 1e-12, every output at every
  sample, open loop (FMU2Slave against FMU3Slave on the same seeded inputs), also
  when one fmi3DoStep covers several sample periods;
* FMU states round-trip and serialise (also into another instance);
* the status rules: calls out of order, NULL arguments, nValues, unknown or wrong
  value references, a Discard that changes nothing, fmi3Reset; the clocked FMU's
  Event Mode rules (fmpy drives its clock here; the C host of test_fmi3_hosts.py
  runs it the standard's way).
"""
import ctypes
import math
import zipfile

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave, fmi3Float64, fmi3ValueReference
from fmpy.validation import validate_fmu as fmpy_validate

import plants
from controller_fmu.export import export_controller, export_plant
from controller_fmu.validate import validate_fmu
from hyperstable.cli import main
from test_controller import open_loop_inputs

OK, DISCARD, ERROR = 0, 2, 3
DIAGNOSTICS = ("u", "e", "a_hat", "b_hat", "f0_hat", "kp", "k1", "k2", "k3", "k4")


class F3:
    """One FMI 3.0 instance in fmpy, its log, and raw calls that return the status."""

    def __init__(self, path, unzipdir, event_mode=False, name="i", instantiate=True):
        self.md = read_model_description(str(path))
        self.dir = extract(str(path), unzipdir=str(unzipdir))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log = []
        self.s = FMU3Slave(guid=self.md.instantiationToken, unzipDirectory=self.dir,
                           modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        if instantiate:
            self.s.instantiate(loggingOn=True, eventModeUsed=event_mode, logMessage=self._logger)

    def _logger(self, env, status, category, message):
        self.log.append((status, message.decode()))

    def raw(self, fn, *args) -> int:
        return getattr(self.s.dll, fn)(self.s.component, *args)

    def floats(self, *names) -> list:
        vrs = (fmi3ValueReference * len(names))(*[self.vr[n] for n in names])
        n = sum(self.size(nm) for nm in names)
        values = (fmi3Float64 * n)()
        assert self.raw("fmi3GetFloat64", vrs, len(names), values, n) == OK
        return list(values)

    def size(self, name) -> int:
        v = next(v for v in self.md.modelVariables if v.name == name)
        return int(v.dimensions[0].start) if v.dimensions else 1

    def init(self):
        self.s.enterInitializationMode(startTime=0.0)
        self.s.exitInitializationMode()
        return self

    def step(self, k, r, y, adapt=None, h=1.0):
        self.s.setFloat64([self.vr["r"]], list(map(float, r)))
        self.s.setFloat64([self.vr["y"]], list(map(float, y)))
        if adapt is not None:
            self.s.setBoolean([self.vr["adapt"]], [adapt])
        self.s.doStep(k * 1.0, h)
        return self.floats(*DIAGNOSTICS)

    def messages(self, status=ERROR) -> str:
        return " | ".join(m for s, m in self.log if s == status)


def _fmu2(path, unzipdir):
    md = read_model_description(str(path))
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path), unzipdir=str(unzipdir)),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="two")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    return s, {v.name: v.valueReference for v in md.modelVariables}


def _step2(s, vr, n, k, r, y, adapt=None, h=1.0):
    s.setReal([vr[f"r[{i + 1}]"] for i in range(n)], list(map(float, r)))
    s.setReal([vr[f"y[{i + 1}]"] for i in range(n)], list(map(float, y)))
    if adapt is not None:
        s.setBoolean([vr["adapt"]], [adapt])
    s.doStep(k * 1.0, h)
    return s.getReal([vr[f"{d}[{i + 1}]"] for d in DIAGNOSTICS for i in range(n)])


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fmi3")
    out = tmp / "fmus"
    return {"tmp": tmp, "c2": export_controller(out, 2, name="c2"),
            "c3": export_controller(out, 2, name="c3", fmi=3),
            "c3c": export_controller(out, 2, name="c3c", fmi=3, clock=True)}


# ---------------------------------------------------------------- validation
@pytest.mark.parametrize("preset", ["default", "paper"])
@pytest.mark.parametrize("channels", [1, 2, 5])
@pytest.mark.parametrize("clock", [False, True], ids=["step", "clocked"])
def test_controller_fmus_validate(tmp_path, preset, channels, clock):
    path = export_controller(tmp_path, channels, preset, name="C", fmi=3, clock=clock)
    assert fmpy_validate(str(path)) == []
    assert validate_fmu(path) == []
    md = read_model_description(str(path))
    arrays = {v.name: int(v.dimensions[0].start) for v in md.modelVariables if v.dimensions}
    assert {"r", "y", "u", "e", "kp", "spr_ok"} <= set(arrays) and set(arrays.values()) == {channels}
    assert float(md.coSimulation.fixedInternalStepSize) == 1.0
    assert bool(md.coSimulation.hasEventMode) == clock


@pytest.mark.parametrize("plant", plants.names())
def test_every_plant_validates(tmp_path, plant):
    path = export_plant(plant, tmp_path, fmi=3)
    assert fmpy_validate(str(path)) == []
    assert validate_fmu(path) == []
    md = read_model_description(str(path))
    assert (md.coSimulation.fixedInternalStepSize is not None) == bool(plants.get(plant).discrete)


def test_validate_reports_a_broken_fmi3_fmu(fmus, tmp_path):
    """The project's checks find an array whose Dimension disagrees with its start values."""
    bad = tmp_path / "bad.fmu"
    with zipfile.ZipFile(fmus["c3c"]) as z, zipfile.ZipFile(bad, "w") as out:
        for item in z.infolist():
            data = z.read(item)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'start="0.0 0.0">', b'start="0.0">', 1)
            out.writestr(item, data)
    problems = validate_fmu(bad)
    assert any("Dimension start must equal its 1 start values" in p for p in problems), problems


@pytest.mark.parametrize("key", ["c3", "c3c"])
def test_validate_runs_the_fmu_in_a_clean_process(fmus, tmp_path, key):
    """Without its resources/hyperstable_fmi3.txt the FMU cannot instantiate: the probe's run
    (clocked: through one tick in Event Mode) reports the FMU's own message."""
    bad = tmp_path / "bad.fmu"
    with zipfile.ZipFile(fmus[key]) as z, zipfile.ZipFile(bad, "w") as out:
        for item in z.infolist():
            if item.filename != "resources/hyperstable_fmi3.txt":
                out.writestr(item, z.read(item))
    problems = validate_fmu(bad)
    assert [p for p in problems if "in a clean process" in p and "hyperstable_fmi3.txt" in p], problems


def test_fmi2_description_is_the_same_and_ships_no_fmi3_code(fmus):
    """Both FMUs carry the same per-variable description (the GUID line aside); the FMI 2.0 FMU's
    sources and SourceFiles hold no FMI 3.0 file (they would need the FMI 3.0 headers)."""
    def desc(path):
        with zipfile.ZipFile(path) as z:
            text = z.read("resources/hyperstable_native.txt").decode()
            return [ln for ln in text.splitlines() if not ln.startswith("guid ")], z.namelist()
    (d2, names2), (d3, names3) = desc(fmus["c2"]), desc(fmus["c3"])
    assert d2 == d3
    assert not [n for n in names2 if "fmi3" in n] and "sources/fmi3_cosim.c" in names3
    assert "sources/buildDescription.xml" in names3 and "binaries/x86_64-windows/c3.dll" in names3


# ------------------------------------------------------- equal to FMI 2.0
@pytest.mark.parametrize("preset, n", [("default", 2), ("paper", 2), ("default", 5), ("default", 1)])
def test_fmi3_equals_fmi2_open_loop(tmp_path, preset, n):
    p2 = export_controller(tmp_path, n, preset, name="a2")
    p3 = export_controller(tmp_path, n, preset, name="a3", fmi=3)
    s2, vr2 = _fmu2(p2, tmp_path / "x2")
    f3 = F3(p3, tmp_path / "x3").init()
    moved = 0.0
    for k, r, y, adapt in open_loop_inputs(n, 150):
        out2, out3 = _step2(s2, vr2, n, k, r, y, adapt), f3.step(k, r, y, adapt)
        np.testing.assert_allclose(out3, out2, rtol=0, atol=1e-12, err_msg=f"sample {k}")
        moved = max(moved, abs(out3[0]))
    assert moved > 0.05
    assert f3.s.getBoolean([f3.vr["spr_ok"]], n) == [bool(x) for x in s2.getBoolean(
        [vr2[f"spr_ok[{i + 1}]"] for i in range(n)])]
    assert f3.floats("time") == [150.0]


def test_a_long_step_executes_every_instant(fmus):
    """fmi3DoStep over 7 Ts equals 7 steps of Ts with the inputs held, and FMI 2.0's long step."""
    tmp = fmus["tmp"]
    long3, short3 = F3(fmus["c3"], tmp / "l3").init(), F3(fmus["c3"], tmp / "s3").init()
    s2, vr2 = _fmu2(fmus["c2"], tmp / "l2")
    r, y = [0.7, -0.3], [0.1, 0.2]
    out_long = long3.step(0, r, y, h=7.0)
    for k in range(7):
        out_short = short3.step(k, r, y)
    assert out_long == out_short
    np.testing.assert_allclose(out_long, _step2(s2, vr2, 2, 0, r, y, h=7.0), rtol=0, atol=1e-12)
    assert "differs from the sample period" in long3.messages(1)    # the FMI 2.0 layer's warning, once


# ---------------------------------------------------------------- FMU state
@pytest.mark.parametrize("key", ["c3", "c3c"])
def test_fmu_state_round_trips_and_serialises(fmus, key):
    tmp, clocked = fmus["tmp"], key == "c3c"
    a = F3(fmus[key], tmp / f"st_{key}", event_mode=clocked).init()
    inputs = list(open_loop_inputs(2, 60))

    def run(f, ks):
        out = []
        for k, r, y, _ in (inputs[i] for i in ks):
            if clocked:     # the tick at k: Event Mode, clock, inputs, update; then the step to k + 1
                f.s.setClock([f.vr["clock"]], [True])
                f.s.setFloat64([f.vr["r"]], list(r))
                f.s.setFloat64([f.vr["y"]], list(y))
                f.s.updateDiscreteStates()
                out.append(f.floats(*DIAGNOSTICS))
                f.s.enterStepMode()
                f.s.doStep(k * 1.0, 1.0)
                f.s.enterEventMode()
            else:
                out.append(f.step(k, r, y))
        return out
    run(a, range(30))
    state = a.s.getFMUState()
    blob = a.s.serializeFMUState(state)
    first = run(a, range(30, 60))
    a.s.setFMUState(state)
    assert run(a, range(30, 60)) == first
    b = F3(fmus[key], tmp / f"st2_{key}", event_mode=clocked, name="other")
    b.s.setFMUState(b.s.deserializeFMUState(blob))
    assert run(b, range(30, 60)) == first                 # bit for bit, in another instance
    damaged = bytearray(blob)
    damaged[len(damaged) // 2] ^= 1
    st = ctypes.c_void_p()
    buf = ctypes.create_string_buffer(bytes(damaged), len(damaged))
    assert b.raw("fmi3DeserializeFMUState", ctypes.cast(buf, ctypes.POINTER(ctypes.c_uint8)), len(damaged),
                 ctypes.byref(st)) == ERROR
    assert "nothing was changed" in b.messages()
    a.s.freeFMUState(state)


# -------------------------------------------------------------- status rules
def _vrs(*vrs):
    return (fmi3ValueReference * len(vrs))(*vrs)


def _floats(*xs):
    return (fmi3Float64 * len(xs))(*xs)


def test_calls_out_of_order_and_bad_arguments_are_errors_that_change_nothing(fmus):
    f = F3(fmus["c3"], fmus["tmp"] / "rules")
    b = ctypes.c_bool()
    t = fmi3Float64()
    assert f.raw("fmi3DoStep", 0.0, 1.0, True, ctypes.byref(b), ctypes.byref(b), ctypes.byref(b),
                 ctypes.byref(t)) == ERROR
    assert "illegal call sequence" in f.messages()
    f.init()
    r, u, adapt, ts = f.vr["r"], f.vr["u"], f.vr["adapt"], f.vr["Ts"]
    assert f.raw("fmi3SetFloat64", _vrs(r), 1, _floats(1.0, 2.0, 3.0), 3) == ERROR      # nValues
    assert "nValues = 3" in f.messages()
    assert f.raw("fmi3SetFloat64", None, 1, _floats(1.0, 2.0), 2) == ERROR              # NULL
    assert f.raw("fmi3SetFloat64", _vrs(r, 999), 2, _floats(1.0, 2.0, 3.0), 3) == ERROR # unknown vr
    assert f.raw("fmi3SetFloat64", _vrs(r, u), 2, _floats(1.0, 2.0, 3.0, 4.0), 4) == ERROR  # an output
    assert "fmi3SetFloat64: u[1] is an output" in f.messages()
    assert f.raw("fmi3SetFloat64", _vrs(ts), 1, _floats(2.0), 1) == ERROR               # fixed, after init
    assert f.raw("fmi3SetFloat64", _vrs(0), 1, _floats(2.0), 1) == ERROR                # time
    assert f.raw("fmi3GetFloat64", _vrs(adapt), 1, _floats(0.0), 1) == ERROR            # a Boolean
    assert f.raw("fmi3GetInt8", _vrs(r), 1, None, 0) == ERROR
    assert f.floats("r") == [0.0, 0.0]                                                  # none had an effect
    assert f.raw("fmi3EnterEventMode") == ERROR and "no Event Mode" in f.messages()
    with pytest.raises(Exception):
        F3(fmus["c3"], fmus["tmp"] / "rules2", event_mode=True)     # hasEventMode = false


def test_discard_leaves_the_state_untouched_and_reset_starts_over(fmus):
    tmp = fmus["tmp"]
    f, ref = F3(fmus["c3"], tmp / "d1").init(), F3(fmus["c3"], tmp / "d2").init()
    for k in range(5):
        assert f.step(k, [0.5, -0.5], [0.0, 0.1]) == ref.step(k, [0.5, -0.5], [0.0, 0.1])
    before = f.floats(*DIAGNOSTICS)
    f.s.setFloat64([f.vr["r"]], [math.nan, 0.0])
    b = ctypes.c_bool()
    t = fmi3Float64()
    assert f.raw("fmi3DoStep", 5.0, 1.0, True, ctypes.byref(b), ctypes.byref(b), ctypes.byref(b),
                 ctypes.byref(t)) == DISCARD
    assert t.value == 5.0 and f.floats(*DIAGNOSTICS) == before and "state unchanged" in f.messages(DISCARD)
    assert f.step(5, [0.5, -0.5], [0.2, 0.1]) == ref.step(5, [0.5, -0.5], [0.2, 0.1])   # the retry
    f.s.reset()
    f.init()
    fresh = F3(fmus["c3"], tmp / "d3").init()
    assert f.step(0, [1.0, 1.0], [0.0, 0.0]) == fresh.step(0, [1.0, 1.0], [0.0, 0.0])


def test_clocked_event_mode_rules(fmus):
    tmp = fmus["tmp"]
    with pytest.raises(Exception):
        F3(fmus["c3c"], tmp / "k0")                        # a clocked FMU needs eventModeUsed
    f = F3(fmus["c3c"], tmp / "k1", event_mode=True)
    f.s.enterInitializationMode(startTime=0.0)
    f.s.setFloat64([f.vr["Ts"]], [0.5])
    assert f.raw("fmi3ExitInitializationMode") == ERROR and "intervalVariability = constant" in f.messages()
    f.s.setFloat64([f.vr["Ts"]], [1.0])
    f.s.exitInitializationMode()                           # now in Event Mode, the tick at 0 due
    b = ctypes.c_bool()
    t = fmi3Float64()
    step = (ctypes.byref(b), ctypes.byref(b), ctypes.byref(b), ctypes.byref(t))
    assert f.raw("fmi3DoStep", 0.0, 1.0, True, *step) == ERROR                          # Event Mode
    assert f.raw("fmi3SetFloat64", _vrs(f.vr["r"]), 1, _floats(1.0, 1.0), 2) == ERROR   # clock inactive
    assert "is clocked" in f.messages()
    f.s.enterStepMode()
    assert f.raw("fmi3DoStep", 0.0, 1.0, True, *step) == ERROR and "ticks at t = 0" in f.messages()
    f.s.enterEventMode()
    f.s.setClock([f.vr["clock"]], [True])
    f.s.setFloat64([f.vr["r"]], [1.0, 1.0])
    assert f.s.updateDiscreteStates()[0] is False
    f.s.enterStepMode()
    assert f.raw("fmi3DoStep", 0.0, 2.0, True, *step) == ERROR and "passes the clock's next tick" in f.messages()
    f.s.doStep(0.0, 0.5)
    f.s.enterEventMode()
    clock = (ctypes.c_bool * 1)(True)
    assert f.raw("fmi3SetClock", _vrs(f.vr["clock"]), 1, clock) == ERROR                # t = 0.5: no tick
    assert f.floats("time") == [0.5]


# ----------------------------------------------------------------------- CLI
def test_cli_writes_fmi3_and_refuses_what_cannot_be(tmp_path, capsys):
    assert main(["export", "controller", "--fmi", "3", "--clock", "--channels", "1", "--out", str(tmp_path)]) == 0
    md = read_model_description(str(tmp_path / "HyperstableController.fmu"))
    assert md.fmiVersion == "3.0" and md.coSimulation.hasEventMode
    assert main(["export", "plant", "paper", "--fmi", "3", "--out", str(tmp_path)]) == 0
    for argv, words in ((["export", "controller", "--clock"], ["--clock", "--fmi 3"]),
                        (["export", "plant", "paper", "--fmi", "3", "--backend", "python"], ["python", "FMI 2.0"]),
                        (["export", "controller", "--fmi", "2", "--out", str(tmp_path)], ["another interface"])):
        capsys.readouterr()
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("hyperstable: error:") and "\n" not in err, err
        assert all(w in err for w in words), err


def test_readme_fmi3_interface_table_is_the_generated_one():
    from pathlib import Path
    from controller_fmu.core import ControllerConfig
    from controller_fmu.interface import controller_interface, fmi3_markdown_table
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = text.split("<!-- fmi3-interface-table -->\n")[1].split("\n<!-- /fmi3-interface-table -->")[0]
    assert section == fmi3_markdown_table(controller_interface(ControllerConfig.default(2)))
