"""The python-backend FMUs (pythonfmu, the Python core inside), built with the export API and run in fmpy.

The native backend has its own tests (tests/test_native_fmu.py); the command line exports native FMUs
by default, which the CLI tests here check too."""
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from fmpy.validation import validate_fmu as fmpy_validate

import plants
from controller_fmu.core import ControllerConfig, HyperstableController
from controller_fmu.export import export_controller, export_pi, export_plant
from controller_fmu.fmu.build import build_fmu
from controller_fmu.validate import validate_fmu
from fmi_helpers import FMICallException, Instance
from scenarios.scenario.spec import find
from scenarios.scenario.system import system_fmus


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    out = tmp_path_factory.mktemp("fmus")
    paths = {f"c{n}": export_controller(out, n, name=f"Controller{n}", backend="python") for n in (1, 2, 5)}
    paths["paper"] = export_controller(out, 2, "paper", name="PaperController", backend="python")
    for name in plants.names():
        paths[f"plant_{name}"] = export_plant(name, out, backend="python")
    paths["pi"] = export_pi(out, 2, backend="python")
    paths["reference"] = system_fmus(find("coupled3").shortened(20), fmu_backend="python")["reference"]
    paths["pass_c"] = build_fmu("passthrough", {"inputs": ["r[1]", "y[1]"], "outputs": ["u[1]"], "source": [1],
                                                "Ts": 1.0, "description": "pass-through"}, out, "PassC")
    return paths


def test_every_exported_fmu_validates(fmus):
    for key, path in fmus.items():
        assert fmpy_validate(str(path)) == [], key
        assert validate_fmu(path) == [], key


def test_project_validation_catches_a_tampered_fmu(fmus, tmp_path):
    src = fmus["c2"]
    bad = tmp_path / "Controller2.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(bad, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'name="eta"', b'name="eta_renamed"')
                data = data.replace(b'stepSize="1.0"', b'stepSize="2.0"')
            zout.writestr(item, data)
    problems = validate_fmu(bad)
    assert any("interface table" in p for p in problems)
    assert any("stepSize" in p for p in problems)


def test_controller_fmu_interface(fmus):
    inst = Instance(fmus["c2"])
    try:
        names = list(inst.vr)
        assert names[:5] == ["r[1]", "r[2]", "y[1]", "y[2]", "adapt"]
        for n in ("u[1]", "u[2]", "e[2]", "a_hat[1]", "b_hat[2]", "f0_hat[1]", "kp[2]", "k1[1]",
                  "k4[2]", "spr_ok[1]", "Ts", "lam1[2]", "eta", "forgetting", "seed", "output"):
            assert n in names, n
        md = inst.md
        assert md.defaultExperiment.stepSize == "1.0" or float(md.defaultExperiment.stepSize) == 1.0
        ts = next(v for v in md.modelVariables if v.name == "Ts")
        assert ts.unit == "s" and ts.causality == "parameter"
        assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
        assert float(next(v for v in md.modelVariables if v.name == "lam1[1]").start) == 0.415
    finally:
        inst.s.freeInstance()


def _inputs(samples, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.2, 1.0, (samples, 2)), rng.uniform(-0.5, 1.2, (samples, 2))


@pytest.mark.parametrize("sub", [1, 4])
def test_fmu_equals_core_step_by_step(fmus, sub):
    R, Y = _inputs(120)
    core = HyperstableController(ControllerConfig.default(2))
    inst = Instance(fmus["c2"]).init()
    names = ["r[1]", "r[2]", "y[1]", "y[2]"]
    h = 1.0 / sub
    try:
        for k in range(len(R)):
            u_core = core.step(R[k], Y[k])
            for j in range(sub):            # the same inputs over the sample's sub-steps
                inst.set_many(names, [*R[k], *Y[k]])
                inst.s.doStep(k + j * h, h)
                u_fmu = inst.get("u[1]", "u[2]")
                np.testing.assert_allclose(u_fmu, u_core, rtol=0, atol=1e-12)
            d = core.diagnostics()
            np.testing.assert_allclose(inst.get("a_hat[1]", "b_hat[2]", "k1[2]"),
                                       [d["a_hat"][0], d["b_hat"][1], d["k1"][1]], atol=1e-12)
        if sub != 1:
            warnings = [m for s, _, m in inst.log if s == 1]
            assert len(warnings) == 1 and "differs from the sample period" in warnings[0]
    finally:
        inst.close()


def test_nonfinite_input_is_discarded_and_changes_nothing(fmus):
    R, Y = _inputs(40, seed=3)
    names = ["r[1]", "r[2]", "y[1]", "y[2]"]
    ref = Instance(fmus["c2"], "ref").init()
    bad = Instance(fmus["c2"], "bad").init()
    try:
        for k in range(40):
            for inst in (ref, bad):
                inst.set_many(names, [*R[k], *Y[k]])
            if k == 20:
                for value in (float("nan"), float("inf")):
                    bad.set("y[2]", value)
                    with pytest.raises(FMICallException) as exc:
                        bad.s.doStep(float(k), 1.0)
                    assert exc.value.status == 2           # fmi2Discard, not Fatal
                    msg = bad.log[-1][2]
                    assert "y[2]" in msg and repr(value) in msg and "allowed" in msg
                bad.set_many(names, [*R[k], *Y[k]])
            for inst in (ref, bad):
                inst.s.doStep(float(k), 1.0)
            assert bad.get("u[1]", "u[2]") == ref.get("u[1]", "u[2]")
        assert not any("Traceback" in m for _, _, m in bad.log)
    finally:
        ref.close()
        bad.close()


@pytest.mark.parametrize("param,value,fragment", [
    ("lam1[2]", -1.0, "lam1[2] = -1.0 is out of range; allowed: [0, 1000]"),
    ("forgetting", 1.5, "forgetting = 1.5 is out of range; allowed: [0.5, 1]"),
    ("Ts", 0.0, "Ts = 0.0 is out of range; allowed: [1e-09, 1e+09]"),
    ("output", 7, "output = 7 is out of range; allowed: 0 (bipolar)"),
    ("hidden", 0, "hidden = 0 is out of range; allowed: [1, 256]"),
])
def test_invalid_parameter_is_refused_at_initialisation(fmus, param, value, fragment):
    inst = Instance(fmus["c2"], logging_on=False)
    try:
        inst.s.setupExperiment(startTime=0.0)
        inst.s.enterInitializationMode()
        inst.set(param, value)
        with pytest.raises(FMICallException) as exc:
            inst.s.exitInitializationMode()
        assert exc.value.status == 3                       # fmi2Error, not Fatal
        messages = [m for _, _, m in inst.log]
        assert any(fragment in m for m in messages), messages
        assert not any("Traceback" in m for m in messages)
        # the instance is still usable: fix the parameter and initialise
        inst.s.reset()
        inst.init()
        inst.s.doStep(0.0, 1.0)
    finally:
        inst.close()


def test_fixed_parameter_cannot_change_after_initialisation(fmus):
    inst = Instance(fmus["c2"]).init()
    try:
        with pytest.raises(FMICallException) as exc:
            inst.set("eta", 0.5)
        assert exc.value.status == 3
        assert "eta is a fixed parameter" in inst.log[-1][2]
    finally:
        inst.close()


def test_fmu_state_get_set_and_serialize_replay_bit_identically(fmus):
    R, Y = _inputs(60, seed=5)
    names = ["r[1]", "r[2]", "y[1]", "y[2]"]
    inst = Instance(fmus["c2"]).init()
    outs = ["u[1]", "u[2]", "a_hat[1]", "f0_hat[2]", "k3[1]"]
    try:
        for k in range(30):
            inst.set_many(names, [*R[k], *Y[k]])
            inst.s.doStep(float(k), 1.0)
        state = inst.s.getFMUstate()
        blob = inst.s.serializeFMUstate(state)
        first = []
        for k in range(30, 60):
            inst.set_many(names, [*R[k], *Y[k]])
            inst.s.doStep(float(k), 1.0)
            first.append(inst.get(*outs))
        for restore in ("state", "bytes"):
            if restore == "state":
                inst.s.setFMUstate(state)
            else:
                inst.s.setFMUstate(inst.s.deSerializeFMUstate(blob))
            again = []
            for k in range(30, 60):
                inst.set_many(names, [*R[k], *Y[k]])
                inst.s.doStep(float(k), 1.0)
                again.append(inst.get(*outs))
            assert again == first, restore
        inst.s.freeFMUstate(state)
        # a second instance restores the serialised state too
        other = Instance(fmus["c2"], "other").init()
        other.s.setFMUstate(other.s.deSerializeFMUstate(blob))
        other.set_many(names, [*R[30], *Y[30]])
        other.s.doStep(30.0, 1.0)
        assert other.get(*outs) == first[0]
        other.close()
    finally:
        inst.close()


def test_reset_returns_to_the_initial_state(fmus):
    R, Y = _inputs(10, seed=6)
    names = ["r[1]", "r[2]", "y[1]", "y[2]"]
    inst = Instance(fmus["c2"]).init()
    try:
        runs = []
        for _ in range(2):
            out = []
            for k in range(10):
                inst.set_many(names, [*R[k], *Y[k]])
                inst.s.doStep(float(k), 1.0)
                out.append(inst.get("u[1]", "u[2]"))
            runs.append(out)
            inst.s.reset()
            inst.init()
        assert runs[0] == runs[1]
    finally:
        inst.close()


def test_two_controllers_and_a_plant_in_one_process_stay_independent(fmus):
    R, Y = _inputs(30, seed=7)
    names = ["r[1]", "r[2]", "y[1]", "y[2]"]
    a = Instance(fmus["c2"], "a").init()
    b = Instance(fmus["paper"], "b").init()
    p = Instance(fmus["plant_paper"], "p").init()
    core_a = HyperstableController(ControllerConfig.default(2))
    core_b = HyperstableController(ControllerConfig.paper(2))
    plant = plants.create("paper")
    try:
        for k in range(30):
            a.set_many(names, [*R[k], *Y[k]])
            b.set_many(names, [*R[k], *Y[k]][::-1])
            p.set_many(["u[1]", "u[2]"], R[k])
            for inst in (a, b, p):
                inst.s.doStep(float(k), 1.0)
            np.testing.assert_allclose(a.get("u[1]", "u[2]"), core_a.step(R[k], Y[k]), atol=1e-12)
            rev = np.array([*R[k], *Y[k]][::-1])
            np.testing.assert_allclose(b.get("u[1]", "u[2]"), core_b.step(rev[:2], rev[2:]), atol=1e-12)
            np.testing.assert_allclose(p.get("y[1]", "y[2]"), plant.step(R[k]), atol=1e-12)
    finally:
        for inst in (a, b, p):
            inst.close()


def test_plant_fmu_steps_like_the_model_for_any_step_size(fmus):
    for sub in (1, 4):
        p = Instance(fmus["plant_paper"], f"p{sub}").init()
        model = plants.create("paper")
        h = 1.0 / sub
        try:
            for k in range(12):
                u = [0.1 * k, 0.05 * k]
                for j in range(sub):
                    p.set_many(["u[1]", "u[2]"], u)
                    p.s.doStep(k + j * h, h)
                    if j < sub - 1:   # held until the next sample instant
                        np.testing.assert_array_equal(p.get("y[1]", "y[2]"), model.y)
                np.testing.assert_allclose(p.get("y[1]", "y[2]"), model.step(u), atol=1e-12)
        finally:
            p.close()


def test_export_cli_writes_valid_fmus(tmp_path):
    exe = [sys.executable, "-m", "hyperstable"]
    proc = subprocess.run(exe + ["export", "controller", "--channels", "3", "--name", "C3",
                                 "--out", str(tmp_path)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    proc = subprocess.run(exe + ["export", "plant", "paper", "--out", str(tmp_path)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    proc = subprocess.run(exe + ["validate", str(tmp_path / "C3.fmu"), str(tmp_path / "Plant_Paper.fmu")],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.count("no problems found") == 2
    listing = subprocess.run(exe + ["export", "plant", "--list"], capture_output=True, text=True)
    assert "paper" in listing.stdout
    bad = subprocess.run(exe + ["export", "controller", "--name", "1bad", "--out", str(tmp_path)],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "model identifier" in bad.stderr


def test_export_works_from_an_installed_package(tmp_path):
    """Build a wheel, install it into a folder and export from there, outside the checkout."""
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    wheels, target, out = tmp_path / "wheels", tmp_path / "site", tmp_path / "out"
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run(pip + ["wheel", "--no-deps", "--no-build-isolation", "-w", str(wheels), str(root)],
                   check=True, capture_output=True)
    wheel = next(wheels.glob("hyperstable-*.whl"))
    subprocess.run(pip + ["install", "--no-deps", "--target", str(target), str(wheel)],
                   check=True, capture_output=True)
    code = ("import sys, controller_fmu, hyperstable.cli as cli; print(controller_fmu.__file__); "
            f"sys.exit(cli.main(['export', 'controller', '--out', {str(out)!r}]))")
    env = {"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(str(target))
    fmu = out / "HyperstableController.fmu"
    assert validate_fmu(fmu) == []
    inst = Instance(fmu, "installed").init()
    try:
        inst.set_many(["r[1]", "r[2]", "y[1]", "y[2]"], [1.0, 0.5, 0.0, 0.0])
        inst.s.doStep(0.0, 1.0)
        core = HyperstableController()
        assert inst.get("u[1]", "u[2]") == core.step([1.0, 0.5], [0.0, 0.0]).tolist()
    finally:
        inst.close()


def test_outputs_after_initialisation_equal_their_start_values(fmus):
    inst = Instance(fmus["c2"]).init()
    try:
        for v in inst.md.modelVariables:
            if v.causality != "output":
                continue
            get = {"Boolean": inst.s.getBoolean, "Integer": inst.s.getInteger}.get(v.type, inst.s.getReal)
            got = get([v.valueReference])[0]
            start = ({"true": True, "false": False}.get(v.start, v.start) if v.type == "Boolean"
                     else int(v.start) if v.type == "Integer" else float(v.start))
            assert got == start, v.name
    finally:
        inst.close()


def test_fast_and_python_paths_see_the_same_values(fmus):
    """fmi2Set/GetReal of inputs and u bypass Python; mixed requests go through it."""
    inst = Instance(fmus["c2"])
    try:
        inst.s.setupExperiment(startTime=0.0)
        inst.s.enterInitializationMode()
        inst.s.setReal([inst.vr["r[1]"], inst.vr["eta"]], [0.7, 0.1])      # mixed: through Python
        inst.s.exitInitializationMode()
        assert inst.get("r[1]") == [0.7]                                     # fast read
        assert inst.get("r[1]", "eta") == [0.7, 0.1]                         # Python read
        inst.set_many(["r[2]", "y[1]", "y[2]"], [0.4, 0.1, 0.2])             # fast write
        inst.s.doStep(0.0, 1.0)
        core = HyperstableController(ControllerConfig.default(2, eta=0.1))
        u = core.step([0.7, 0.4], [0.1, 0.2]).tolist()
        assert inst.get("u[1]", "u[2]") == u                                 # fast read of outputs
        assert inst.get("u[2]", "kp[1]") == [u[1], core.diagnostics()["kp"][0]]
        with pytest.raises(FMICallException):
            inst.s.setReal([inst.vr["u[1]"]], [1.0])                         # an output is not settable
    finally:
        inst.close()


def test_readme_interface_table_is_the_generated_one():
    from pathlib import Path
    from controller_fmu.interface import controller_interface, markdown_table
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = text.split("<!-- interface-table -->\n")[1].split("\n<!-- /interface-table -->")[0]
    assert section == markdown_table(controller_interface(ControllerConfig.default(2)))


def test_adapt_input_freezes_the_estimates_in_the_fmu(fmus):
    R, Y = _inputs(40, seed=8)
    names = ["r[1]", "r[2]", "y[1]", "y[2]"]
    inst = Instance(fmus["c2"]).init()
    try:
        for k in range(40):
            if k == 20:
                inst.set("adapt", False)
                frozen = inst.get("a_hat[1]", "b_hat[2]", "k1[1]", "k4[2]")
            inst.set_many(names, [*R[k], *Y[k]])
            inst.s.doStep(float(k), 1.0)
        assert inst.get("a_hat[1]", "b_hat[2]", "k1[1]", "k4[2]") == frozen
        assert inst.s.getBoolean([inst.vr["adapt"]]) == [False]
    finally:
        inst.close()


@pytest.mark.parametrize("key,inputs", [("plant_paper", ["u[1]", "u[2]"]), ("plant_quadruple_tank", ["u[1]", "u[2]"]),
                                        ("pi", ["r[1]", "r[2]", "y[1]", "y[2]"])])
def test_plant_and_pi_fmu_state_replay(fmus, key, inputs):
    rng = np.random.default_rng(11)
    U = rng.uniform(0.5, 3.0, (30, len(inputs)))
    inst = Instance(fmus[key], key).init()
    outs = [n for n in inst.vr if n.startswith(("y[", "u["))
            and next(v for v in inst.md.modelVariables if v.name == n).causality == "output"]
    try:
        for k in range(15):
            inst.set_many(inputs, U[k])
            inst.s.doStep(float(k), 1.0)
        state = inst.s.deSerializeFMUstate(inst.s.serializeFMUstate(inst.s.getFMUstate()))
        runs = []
        for _ in range(2):
            out = []
            for k in range(15, 30):
                inst.set_many(inputs, U[k])
                inst.s.doStep(float(k), 1.0)
                out.append(inst.get(*outs))
            runs.append(out)
            inst.s.setFMUstate(state)
        assert runs[0] == runs[1] and len(outs) > 0
    finally:
        inst.close()
