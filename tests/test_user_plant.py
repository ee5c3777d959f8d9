"""Bring your own plant (issue 15): scenarios whose plant is an FMU the project's exporter did not make.

Two plant FMUs with names of their own: one written here with pythonfmu
directly (a discrete nonlinear 2x2 plant), one compiled here from C against the
FMI 2.0 headers (``scenarios/examples/tank2``: two coupled tanks, continuous
time, explicit Euler over each communication step, stepped at ``Ts / 10``).
Each co-simulated run equals the same equations stepped the same way in
process, to 1e-12.
"""
import argparse
import math
import re
import shutil
import zipfile
from dataclasses import replace

import numpy as np
import pytest

from controller_fmu.core import HyperstableController
from scenarios.analysis import plots
from scenarios.cosim.loop import ResultTable, run_loop
from scenarios.cosim.master import FMUSpec, Master
from scenarios.cosim.user_plant import add_inspect_parser, check_plant_fmu, substeps
from scenarios.examples.tank2_fmu import START as TANK2_START
from scenarios.examples.tank2_fmu import build_tank2
from scenarios.scenario.runner import controller_config, run_scenario
from scenarios.scenario.spec import ScenarioError, load
from scenarios.studies.pi_tuning import pi_baseline

SAMPLES = 300

# ------------------------------------------------------------------ the plants
MIXER_SCRIPT = '''
import math
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real


class UserMixerPlant(Fmi2Slave):
    """A discrete nonlinear 2x2 plant, one sample per doStep."""

    author = "a user"
    description = "two mixing vessels, discrete time"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.pump1 = self.pump2 = 0.0
        self.h1 = self.h2 = 0.0
        self.A1, self.b1, self.b2, self.g = 0.7, 0.5, 0.4, 0.15
        for name in ("pump1", "pump2"):
            self.register_variable(Real(name, causality=Fmi2Causality.input,
                                        variability=Fmi2Variability.continuous))
        for name in ("h1", "h2"):
            self.register_variable(Real(name, causality=Fmi2Causality.output, initial=Fmi2Initial.exact,
                                        variability=Fmi2Variability.discrete))
        for name in ("A1", "b1", "b2", "g"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.fixed))

    def do_step(self, current_time, step_size):
        h1, h2 = self.h1, self.h2
        self.h1 = self.A1 * h1 + self.b1 * self.pump1 + self.g * h2 + 0.05 * math.sin(h1)
        self.h2 = 0.6 * h2 + self.b2 * self.pump2 + self.g * h1 * h1 / (1.0 + h1 * h1)
        return True
'''
MIXER_START = {"A1": 0.7, "b1": 0.5, "b2": 0.4, "g": 0.15}


class Mixer:
    """The pythonfmu plant's equations, in process (one sample per step)."""

    def __init__(self, A1, b1, b2, g):
        self.A1, self.b1, self.b2, self.g = A1, b1, b2, g
        self.h = [0.0, 0.0]

    @property
    def y(self):
        return np.array(self.h)

    def step(self, u, dt=None):
        h1, h2 = self.h
        self.h = [self.A1 * h1 + self.b1 * float(u[0]) + self.g * h2 + 0.05 * math.sin(h1),
                  0.6 * h2 + self.b2 * float(u[1]) + self.g * h1 * h1 / (1.0 + h1 * h1)]
        return self.y


class Tank2:
    """``tank2.c``'s equations, in process: ``m`` explicit Euler steps of ``dt / m`` per sample."""

    def __init__(self, m, A1, A2, k1, k2, c):
        self.m, self.A1, self.A2, self.k1, self.k2, self.c = m, A1, A2, k1, k2, c
        self.h1 = self.h2 = 0.0

    @property
    def y(self):
        return np.array([self.h1, self.h2])

    def step(self, u, dt):
        hs = dt / self.m
        for _ in range(self.m):
            # A1 dh1/dt = k1 pump1 - h1 + c (h2 - h1);  A2 dh2/dt = k2 pump2 - h2 + c (h1 - h2)
            dh1 = (self.k1 * float(u[0]) - self.h1 + self.c * (self.h2 - self.h1)) / self.A1
            dh2 = (self.k2 * float(u[1]) - self.h2 + self.c * (self.h1 - self.h2)) / self.A2
            self.h1 += hs * dh1
            self.h2 += hs * dh2
        return self.y


class Delayed:
    """The plant gets the previous sample's input: a Jacobi master, in process."""

    def __init__(self, plant):
        self.plant, self.prev = plant, np.zeros(2)

    @property
    def y(self):
        return self.plant.y

    def step(self, u, dt=None):
        y = self.plant.step(self.prev, dt)
        self.prev = np.array(u, dtype=float)
        return y


# ------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module", autouse=True)
def cache(tmp_path_factory):
    """Exports go to a cache of this module's own, never the user's."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_CACHE_HOME", str(tmp_path_factory.mktemp("xdg_cache")))
        yield


@pytest.fixture(scope="module")
def tank2_fmu(tmp_path_factory):
    return build_tank2(tmp_path_factory.mktemp("tank2") / "Tank2.fmu")


@pytest.fixture(scope="module")
def mixer_fmu(tmp_path_factory):
    from pythonfmu.builder import FmuBuilder
    folder = tmp_path_factory.mktemp("mixer")
    script = folder / "user_mixer_plant.py"     # a module name of its own (one interpreter per process)
    script.write_text(MIXER_SCRIPT)
    return FmuBuilder.build_FMU(script, dest=folder)


def _scenario(folder, fmu, plant_lines, master="gauss-seidel", samples=SAMPLES, refs=2, name="user"):
    """Write a scenario next to a copy of ``fmu`` and return its path."""
    if fmu is not None and not (folder / fmu.name).exists():
        shutil.copy(fmu, folder / fmu.name)
    ref = ['[[reference]]\nkind = "square"\nhigh = 1.5\nlow = 0.5\nperiod = 60\n',
           '[[reference]]\nkind = "square"\nhigh = 1.0\nlow = 2.0\nperiod = 90\n'] * 2
    text = (f'name = "{name}"\nTs = 1.0\nsamples = {samples}\nmaster = "{master}"\n\n[plant]\n'
            + "\n".join(plant_lines) + "\n\n" + "\n".join(ref[:refs]))
    path = folder / f"{name}.toml"
    path.write_text(text)
    return path


TANK2_PLANT = ['fmu = "Tank2.fmu"', 'inputs = ["pump1", "pump2"]', 'outputs = ["h1", "h2"]',
               'start = { A1 = 4.0, c = 0.25 }', 'step = 0.1']
MIXER_PLANT = ['fmu = "UserMixerPlant.fmu"', 'inputs = ["pump1", "pump2"]', 'outputs = ["h1", "h2"]',
               'start = { A1 = 0.65, g = 0.2 }']


def _assert_equal_to_inprocess(run, plant):
    sc = run.scenario
    assert not run.diverged, run.message
    ref = run_loop(HyperstableController(controller_config(sc, "default", 0)), plant, sc.reference(0), Ts=sc.Ts)
    assert run.table.names[:7] == ["time", "r[1]", "r[2]", "y[1]", "y[2]", "u[1]", "u[2]"]
    for col in ref.names:
        np.testing.assert_allclose(run.table[col], ref[col], rtol=0, atol=1e-12, err_msg=col)
    return ref


# ------------------------------------------------------------------ co-simulation equals in process
def test_pythonfmu_plant_with_its_own_names_equals_the_in_process_loop(mixer_fmu, tmp_path):
    sc = load(_scenario(tmp_path, mixer_fmu, MIXER_PLANT))
    assert sc.n == 2 and sc.plant_fmu.substeps == 1 and sc.plant_fmu.start == {"A1": 0.65, "g": 0.2}
    run = run_scenario(sc)
    _assert_equal_to_inprocess(run, Mixer(**dict(MIXER_START, A1=0.65, g=0.2)))
    # the start values reached the FMU: the plant's own values give another run
    other = run_loop(HyperstableController(controller_config(sc, "default", 0)), Mixer(**MIXER_START),
                     sc.reference(0), Ts=sc.Ts)
    assert np.max(np.abs(other["y[1]"] - run.table["y[1]"])) > 1e-3


@pytest.mark.parametrize("master", ["gauss-seidel", "jacobi"])
def test_c_plant_stepped_at_a_tenth_of_Ts_equals_the_in_process_loop(tank2_fmu, tmp_path, master):
    sc = load(_scenario(tmp_path, tank2_fmu, TANK2_PLANT, master=master))
    assert sc.plant_fmu.substeps == 10 and sc.plant_inputs == ("pump1", "pump2")
    run = run_scenario(sc)
    params = dict(TANK2_START, A1=4.0, c=0.25)
    plant = Tank2(10, **params)
    ref = _assert_equal_to_inprocess(run, plant if master == "gauss-seidel" else Delayed(plant))
    # the ten sub-steps matter: Euler over whole samples is another plant
    coarse = run_loop(HyperstableController(controller_config(sc, "default", 0)),
                      Tank2(1, **params) if master == "gauss-seidel" else Delayed(Tank2(1, **params)),
                      sc.reference(0), Ts=sc.Ts)
    assert np.max(np.abs(coarse["y[1]"] - ref["y[1]"])) > 1e-4
    # and the controller tracks the plant it has never seen
    e = run.table.channels("r")[SAMPLES // 2:] - run.table.channels("y")[SAMPLES // 2:]
    assert np.sqrt(np.mean(e ** 2)) < 0.3


def test_master_checks_the_status_of_every_sub_step(tank2_fmu, tmp_path):
    """A non-finite input makes tank2.c return fmi2Discard; the master names the call and the time."""
    from scenarios.cosim.master import MasterError
    m = Master([FMUSpec("plant", tank2_fmu, {"A1": 4.0}, substeps=4)], [], 1.0)
    series = np.array([0.5, 0.5, np.nan, 0.5])
    with pytest.raises(MasterError, match=r"fmi2DoStep at t = 2 returned DISCARD: .*inputs must be finite") as info:
        m.run(4, {("plant", "pump1"): series, ("plant", "pump2"): series}, record="plant")
    assert len(info.value.partial) == 2
    with pytest.raises(ValueError, match="substeps = 0"):
        Master([FMUSpec("plant", tank2_fmu, substeps=0)], [], 1.0)


def test_a_user_plant_does_not_run_in_process(tank2_fmu, tmp_path):
    sc = load(_scenario(tmp_path, tank2_fmu, TANK2_PLANT))
    with pytest.raises(ValueError, match="backend = 'inprocess'.*FMU"):
        run_scenario(sc, backend="inprocess")


def test_compare_variants_run_with_a_user_plant(tank2_fmu, tmp_path):
    sc = load(_scenario(tmp_path, tank2_fmu, TANK2_PLANT)).shortened(80)
    with pytest.raises(ValueError, match="plant is an FMU, on which the PI is not tuned here"):
        pi_baseline(sc)                     # no [baseline] table: no gains made up
    sc = replace(sc, baseline={"kp": [0.5, 0.5], "ki": [0.3, 0.3]})
    assert pi_baseline(sc)[0] is sc         # a plant FMU runs its scenario's [baseline]
    for variant in ("pi", "no-network"):
        run = run_scenario(sc, variant)
        assert not run.diverged and len(run.table) == 80 and np.isfinite(run.table["y[2]"]).all()


# ------------------------------------------------------------------ refused at load time, exit 2
def _wrong_kind(fmu, folder, version=None, me_only=False):
    out = folder / f"Tank2_{'me' if me_only else version}.fmu"
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(out, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                if version:
                    text = text.replace('fmiVersion="2.0"', f'fmiVersion="{version}"')
                if me_only:
                    text = re.sub(r"<CoSimulation.*?</CoSimulation>", '<ModelExchange modelIdentifier="Tank2"/>',
                                  text, flags=re.S)
                data = text.encode()
            dst.writestr(item, data)
    return out


def _cli(argv, capsys):
    from hyperstable.cli import main
    rc = main(argv)
    return rc, capsys.readouterr().err


CASES = {
    "missing file": (['fmu = "NoSuch.fmu"', 'inputs = ["pump1", "pump2"]', 'outputs = ["h1", "h2"]'],
                     ["plant.fmu = 'NoSuch.fmu'", "no such file"]),
    "FMI 1.0": (['fmu = "Tank2_1.0.fmu"', 'inputs = ["pump1", "pump2"]', 'outputs = ["h1", "h2"]'],
                ["plant.fmu = 'Tank2_1.0.fmu'", "FMI 1.0 FMU", "FMI 2.0 and FMI 3.0 co-simulation FMUs only"]),
    "model exchange": (['fmu = "Tank2_me.fmu"', 'inputs = ["pump1", "pump2"]', 'outputs = ["h1", "h2"]'],
                       ["plant.fmu = 'Tank2_me.fmu'", "model exchange FMU", "co-simulation"]),
    "no such input": (['fmu = "Tank2.fmu"', 'inputs = ["pump1", "pump3"]', 'outputs = ["h1", "h2"]'],
                      ["plant.inputs = 'pump3'", "no variable 'pump3'", "its inputs: pump1, pump2",
                       "its outputs: h1, h2"]),
    "wrong causality": (['fmu = "Tank2.fmu"', 'inputs = ["pump1", "pump2"]', 'outputs = ["h1", "A2"]'],
                        ["plant.outputs = 'A2'", "is a parameter, not an output", "its outputs: h1, h2"]),
    "unknown start": (['fmu = "Tank2.fmu"', 'inputs = ["pump1", "pump2"]', 'outputs = ["h1", "h2"]',
                       'start = { A3 = 1.0 }'],
                      ["plant.start.A3 = 1.0", "no variable 'A3'", "its parameters: A1, A2, k1, k2, c"]),
    "step does not divide Ts": (['fmu = "Tank2.fmu"', 'inputs = ["pump1", "pump2"]', 'outputs = ["h1", "h2"]',
                                 'step = 0.3'], ["plant.step = 0.3", "does not divide Ts = 1"]),
    "inputs and outputs differ": (['fmu = "Tank2.fmu"', 'inputs = ["pump1"]', 'outputs = ["h1", "h2"]'],
                                  ["plant.inputs = ['pump1']", "1 input(s) but 2 output(s)"]),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_bad_plant_fmu_exits_2_with_one_line(case, tank2_fmu, tmp_path, capsys):
    shutil.copy(tank2_fmu, tmp_path / "Tank2.fmu")
    _wrong_kind(tank2_fmu, tmp_path, version="1.0")
    _wrong_kind(tank2_fmu, tmp_path, me_only=True)
    lines, expected = CASES[case]
    path = _scenario(tmp_path, None, lines)
    with pytest.raises(ScenarioError):
        load(path)
    rc, err = _cli(["simulate", str(path), "--samples", "10", "--out", str(tmp_path / "out")], capsys)
    assert rc == 2
    assert err.endswith("\n") and err.count("\n") == 1, err
    assert err.startswith(f"hyperstable: error: {path}: ")
    for text in expected:
        assert text in err, (text, err)
    assert not (tmp_path / "out").exists()


def test_reference_count_must_match_the_channels(tank2_fmu, tmp_path):
    path = _scenario(tmp_path, tank2_fmu, TANK2_PLANT, refs=1)
    with pytest.raises(ScenarioError, match=r"reference = '1 tables': plant FMU Tank2.fmu has 2 channel"):
        load(path)


def test_step_divides_Ts_within_a_relative_tolerance(tank2_fmu):
    assert substeps(1.0, 0.1) == 10 and substeps(0.3, 0.1) == 3 and substeps(1.0, 1.0) == 1
    assert substeps(1.0, 0.3) is None and substeps(1.0, 2.0) is None and substeps(1.0, 0.1 * (1 + 1e-8)) is None
    got = check_plant_fmu("s.toml", str(tank2_fmu), tank2_fmu.parent, ["pump2"], ["h2"], {"k2": 2}, 0.25, 1.0)
    assert got.substeps == 4 and got.n == 1 and got.model_identifier == "Tank2"
    with pytest.raises(ValueError, match=r"plant.start.k2 = True: 'k2' of Tank2.fmu is of type Real"):
        check_plant_fmu("s.toml", str(tank2_fmu), tank2_fmu.parent, ["pump2"], ["h2"], {"k2": True}, None, 1.0)


# ------------------------------------------------------------------ inspect
def _inspect(argv, capsys):
    parser = argparse.ArgumentParser(prog="hyperstable")
    add_inspect_parser(parser.add_subparsers())
    args = parser.parse_args(["inspect", *argv])
    rc = args.execute(args)
    return rc, capsys.readouterr().out


def test_inspect_lists_the_interface_and_its_skeleton_runs(tank2_fmu, tmp_path, capsys):
    rc, out = _inspect([str(tank2_fmu)], capsys)
    assert rc == 0
    for text in ("FMI 2.0 co-simulation, model identifier Tank2", "inputs (2):", "  pump1 = 0.0  Real",
                 "outputs (2):", "  h1  Real  [m]", "parameters (5):", "  A1 = 5.0  Real  [m2]  fixed",
                 "default experiment: startTime 0.0, stopTime 400.0, stepSize 0.1",
                 'inputs = ["pump1", "pump2"]', 'outputs = ["h1", "h2"]', "step = 0.1"):
        assert text in out, text
    # the printed skeleton, saved next to the FMU, is a scenario
    skeleton = out.split("# ---- scenario skeleton")[1].split("\n", 1)[1]
    shutil.copy(tank2_fmu, tmp_path / "Tank2.fmu")
    (tmp_path / "printed.toml").write_text(skeleton)
    sc = load(tmp_path / "printed.toml")
    assert sc.samples == 400 and sc.plant_fmu.substeps == 10 and sc.n == 2
    # --scenario writes it elsewhere with plant.fmu relative to it, and it runs as it is
    target = tmp_path / "elsewhere" / "tank2.toml"
    rc, out = _inspect([str(tank2_fmu), "--scenario", str(target)], capsys)
    assert rc == 0 and f"wrote {target}" in out
    sc = load(target)
    assert sc.plant_fmu.path == tank2_fmu.resolve() and sc.plant_outputs == ("h1", "h2")
    run = run_scenario(sc)
    assert not run.diverged and len(run.table) == sc.samples == 400
    np.testing.assert_array_equal(run.table["r[1]"][:300], 0.0)   # a unit step at 3/4 of the run: in the window
    np.testing.assert_array_equal(run.table["r[1]"][300:], 1.0)
    assert all(ch["ratio_to_floor"] is not None for ch in run.metrics["channels"])


def test_inspect_refuses_a_wrong_kind_in_one_line(tank2_fmu, tmp_path, capsys):
    bad = _wrong_kind(tank2_fmu, tmp_path, me_only=True)
    with pytest.raises(ValueError) as info:
        _inspect([str(bad)], capsys)
    assert "\n" not in str(info.value) and "model exchange FMU" in str(info.value)


# ------------------------------------------------------------------ SSP
def test_ssp_archive_holds_the_user_fmu_and_runs_in_libcosim_and_fmpy(mixer_fmu, tmp_path):
    from fmpy.ssp.simulation import simulate_ssp
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from scenarios.scenario.ssp import export_ssp
    from scenarios.scenario.system import run_libcosim, system_connections, system_fmus
    log_output_level(CosimLogLevel.ERROR)
    sc = load(_scenario(tmp_path, mixer_fmu, MIXER_PLANT, master="jacobi", samples=200))
    path = export_ssp(sc, tmp_path / "user.ssp")
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
        ssd = z.read("SystemStructure.ssd").decode()
    assert "resources/UserMixerPlant.fmu" in names
    for conn in ('startElement="plant" startConnector="h1" endElement="controller" endConnector="y[1]"',
                 'startElement="controller" startConnector="u[2]" endElement="plant" endConnector="pump2"'):
        assert conn in ssd, conn
    assert re.search(r'name="A1">\s*<ssv:Real value="0.65"', ssd)
    # libcosim's SSP loader (bindings applied) = our Jacobi master on the same system
    fmus = system_fmus(sc)
    specs = [FMUSpec("reference", fmus["reference"]), FMUSpec("controller", fmus["controller"]),
             FMUSpec("plant", fmus["plant"], dict(sc.plant_fmu.start))]
    ours = Master(specs, system_connections(sc.n, sc.plant_inputs, sc.plant_outputs), sc.Ts, "jacobi").run(
        sc.samples, record="controller")
    lc = run_libcosim(sc, ssp=path)
    for col in ("u[1]", "u[2]"):
        np.testing.assert_allclose(lc[col], ours[col], rtol=0, atol=1e-12, err_msg=col)
    np.testing.assert_allclose(lc["plant.h1"][:-1], ours["y[1]"][1:], rtol=0, atol=1e-12)
    # fmpy's simulate_ssp runs the archive as it is (it ignores bindings: the FMU's own start values)
    res = simulate_ssp(str(path), stop_time=sc.samples * sc.Ts, step_size=sc.Ts)
    assert len(res) == sc.samples and np.isfinite(res["plant.h1"]).all() and np.ptp(res["plant.h2"]) > 0.1


# ------------------------------------------------------------------ the README's example
def test_the_example_scenario_simulates_and_draws_its_figures(tank2_fmu, tmp_path, capsys):
    from scenarios.examples.tank2_fmu import SOURCE_DIR
    shutil.copy(SOURCE_DIR.parent / "tank2.toml", tmp_path / "tank2.toml")
    shutil.copy(tank2_fmu, tmp_path / "Tank2.fmu")
    sc = load(tmp_path / "tank2.toml")
    assert sc.plant_fmu.substeps == 10 and sc.plant_fmu.start == {"A1": 4.0, "c": 0.25}
    out = tmp_path / "out"
    from hyperstable.cli import main
    assert main(["simulate", str(tmp_path / "tank2.toml"), "--samples", "400", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "scenario tank2, controller default" in printed
    for f in ("result.csv", "metrics.json", "outputs.png", "estimates.png", "control.png", "modelling_error.png"):
        assert (out / f).stat().st_size > 0, f
    import json
    metrics = json.loads((out / "metrics.json").read_text())
    assert not metrics["diverged"] and max(c["ratio_to_floor"] for c in metrics["channels"]) < 2.0
    # result.csv keeps the y[i]/u[i] columns; metrics.json and the figures give the FMU's own names and units
    assert metrics["signals"]["y"] == [{"column": "y[1]", "name": "h1", "unit": "m"},
                                       {"column": "y[2]", "name": "h2", "unit": "m"}]
    assert [(s["name"], s["unit"]) for s in metrics["signals"]["u"]] == [("pump1", None), ("pump2", None)]   # no unit declared
    assert "y[1]" in ResultTable.from_csv(out / "result.csv").names
    assert plots._signal_label(metrics, "y", 1, "fallback") == "h2 [m]"
