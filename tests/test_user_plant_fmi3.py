"""FMI 3.0 plant FMUs of a user's own (issue 22, point 3): the master, inspect, validate, sweeps, SSP.

The plant is ``scenarios/examples/tank2_fmi3`` (a hand-written C FMI 3.0
co-simulation FMU, compiled here against fmpy's FMI 3.0 headers): Tank2's
equations with the pumps, levels, cross-sections and gains as Float64 arrays
of two elements.  Same equations, same operations: every run equals the same
scenario on the FMI 2.0 Tank2 to 1e-12 (Gauss-Seidel and Jacobi, ten plant
steps per sample), and both equal the equations stepped in process.
"""
import json
import re
import shutil
import warnings
import zipfile
from dataclasses import replace

import numpy as np
import pytest
from fmpy import read_model_description
from test_user_plant import TANK2_PLANT, Delayed, Tank2, _assert_equal_to_inprocess, _cli, _inspect, _scenario

from scenarios.cosim.master import Connection, FMUSpec, Master, MasterError
from scenarios.cosim.slaves import Slave3, open_slave
from scenarios.cosim.variables import element_names, resolve
from scenarios.examples.tank2_fmu import SOURCE_DIR_FMI3, START, build_tank2, build_tank2_fmi3
from scenarios.scenario.runner import run_scenario
from scenarios.scenario.spec import ScenarioError, load

SAMPLES = 300
TWIN = ['fmu = "Tank2FMI3.fmu"', 'inputs = ["pump"]', 'outputs = ["h[1]", "h[2]"]',
        'start = { "A[1]" = 4.0, c = 0.25 }', 'step = 0.1']


@pytest.fixture(scope="module", autouse=True)
def cache(tmp_path_factory):
    """Exports go to a cache of this module's own, never the user's."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_CACHE_HOME", str(tmp_path_factory.mktemp("xdg_cache")))
        mp.setenv("MPLBACKEND", "Agg")
        yield


@pytest.fixture(scope="module")
def twin_fmu(tmp_path_factory):
    return build_tank2_fmi3(tmp_path_factory.mktemp("tank2_fmi3") / "Tank2FMI3.fmu")


@pytest.fixture(scope="module")
def tank2_fmu(tmp_path_factory):
    return build_tank2(tmp_path_factory.mktemp("tank2") / "Tank2.fmu")


def _twin_scenario(folder, fmu, lines=TWIN, **kw):
    return _scenario(folder, fmu, lines, **kw)


# ------------------------------------------------------------------ the same plant in FMI 2.0 and FMI 3.0
@pytest.mark.parametrize("master", ["gauss-seidel", "jacobi"])
def test_the_fmi3_twin_equals_the_fmi2_tank2_and_the_equations(twin_fmu, tank2_fmu, tmp_path, master):
    sc3 = load(_twin_scenario(tmp_path, twin_fmu, master=master, name="twin"))
    assert sc3.plant_fmu.inputs == ("pump[1]", "pump[2]") and sc3.plant_fmu.outputs == ("h[1]", "h[2]")
    assert sc3.plant_fmu.substeps == 10 and sc3.n == 2
    sc2 = load(_scenario(tmp_path, tank2_fmu, TANK2_PLANT, master=master, name="tank2"))
    run3, run2 = run_scenario(sc3), run_scenario(sc2)
    assert not run3.diverged, run3.message
    assert run3.table.names == run2.table.names
    for col in run2.table.names:
        np.testing.assert_allclose(run3.table[col], run2.table[col], rtol=0, atol=1e-12, err_msg=col)
    plant = Tank2(10, **dict(START, A1=4.0, c=0.25))
    _assert_equal_to_inprocess(run3, plant if master == "gauss-seidel" else Delayed(plant))


def test_elements_in_any_order_and_start_values_of_a_whole_array(twin_fmu, tank2_fmu, tmp_path):
    """Channel 1 on the second tank: ``pump[2]``/``h[2]`` against Tank2's ``pump2``/``h2``; ``A`` set whole."""
    lines = ['fmu = "Tank2FMI3.fmu"', 'inputs = ["pump[2]", "pump[1]"]', 'outputs = ["h[2]", "h[1]"]',
             'start = { A = [4.0, 6.5], k = [[1.0], [0.8]] }', 'step = 0.25']
    sc3 = load(_twin_scenario(tmp_path, twin_fmu, lines, name="swapped"))
    assert sc3.plant_fmu.start == {"A": [4.0, 6.5], "k": [[1.0], [0.8]]}
    plant2 = ['fmu = "Tank2.fmu"', 'inputs = ["pump2", "pump1"]', 'outputs = ["h2", "h1"]',
              'start = { A1 = 4.0, A2 = 6.5, k2 = 0.8 }', 'step = 0.25']
    run3 = run_scenario(sc3)
    run2 = run_scenario(load(_scenario(tmp_path, tank2_fmu, plant2, name="swapped2")))
    for col in run2.table.names:
        np.testing.assert_allclose(run3.table[col], run2.table[col], rtol=0, atol=1e-12, err_msg=col)
    # the start values reached the FMU: its own values make another run
    other = run_scenario(load(_twin_scenario(tmp_path, twin_fmu, lines[:3] + ['step = 0.25'], name="own")))
    assert np.max(np.abs(other.table["y[2]"] - run3.table["y[2]"])) > 1e-3


# ------------------------------------------------------------------ mixed with FMI 2.0, recorded
def test_an_fmi3_fmu_drives_an_fmi2_fmu_and_is_recorded_by_elements(twin_fmu, tank2_fmu):
    """The twin's levels pump Tank2 (FMI 3.0 outputs -> FMI 2.0 inputs); ``pump[1]`` is never connected and
    keeps its start value while ``pump[2]`` is set every step; the record names the arrays' elements."""
    steps = 40
    drive = 0.5 + 0.4 * np.sin(np.arange(steps) / 5.0)
    specs = [FMUSpec("first", twin_fmu, {"pump": [0.7, 0.0]}, substeps=2), FMUSpec("second", tank2_fmu)]
    wires = [Connection("first", "h[2]", "second", "pump1"), Connection("first", "h[1]", "second", "pump2")]
    for mode in ("gauss-seidel", "jacobi"):
        master = Master(specs, wires, 1.0, mode)
        first = master.run(steps, {("first", "pump[2]"): drive}, record="first")
        second = master.run(steps, {("first", "pump[2]"): drive}, record="second")
        assert first.names == ["time", "pump[1]", "pump[2]", "h[1]", "h[2]"]
        np.testing.assert_array_equal(first["pump[1]"], 0.7)
        np.testing.assert_array_equal(first["pump[2]"], drive)
        a, b = Tank2(2, **START), Tank2(1, **START)      # the same system stepped here
        u_prev = np.zeros(2)
        for k in range(steps):
            ya = a.step([0.7, drive[k]], 1.0)
            u = np.array([ya[1], ya[0]]) if mode == "gauss-seidel" else u_prev
            u_prev = np.array([ya[1], ya[0]])
            np.testing.assert_allclose([first["h[1]"][k], first["h[2]"][k]], ya, rtol=0, atol=1e-12)
            np.testing.assert_allclose([second["pump1"][k], second["pump2"][k]], u, rtol=0, atol=1e-12)
            np.testing.assert_allclose([second["h1"][k], second["h2"][k]], b.step(u, 1.0), rtol=0, atol=1e-12)


def test_slave3_sets_one_element_and_reads_elements_of_several_arrays(twin_fmu, tmp_path):
    s = open_slave(twin_fmu, "t", tmp_path / "x")
    assert isinstance(s, Slave3) and s.function("DoStep") == "fmi3DoStep"
    try:
        s.instantiate()
        s.enter_initialization(0.0)
        s.set_start({"A[2]": 3.0, "k": [2.0, 0.5]})
        s.exit_initialization()
        refs = [s.ref(n) for n in ("k[2]", "A[1]", "A[2]", "c", "k[1]")]
        assert s.get_real(refs) == [0.5, 5.0, 3.0, 0.3, 2.0]    # A[1] kept its start value
        s.set_real([s.ref("pump[2]")], [1.0])
        s.do_step(0.0, 0.5)
        # h[2] = 0.5 * k[2] pump[2] / A[2]; h[1] untouched by pump[1] = 0
        assert s.get_real([s.ref("h[2]"), s.ref("h[1]")]) == [0.5 * ((0.5 * 1.0 - 0.0 + 0.3 * 0.0) / 3.0), 0.0]
        with pytest.raises(ValueError, match=r"'h' is an array of 2 elements; name one of them"):
            s.ref("h")
        with pytest.raises(ValueError, match=r"no variable 'h\[3\]'"):
            s.ref("h[3]")
        s.terminate()
    finally:
        s.free()


# ------------------------------------------------------------------ status checks
def _nan_at(k, steps):
    series = np.full(steps, 0.5)
    series[k] = np.nan
    return series


def test_a_discard_in_fmi3_dostep_stops_the_run_naming_call_time_and_message(twin_fmu, tmp_path):
    m = Master([FMUSpec("plant", twin_fmu, {"A[1]": 4.0}, substeps=4)], [], 1.0)
    with pytest.raises(MasterError, match=r"^FMU 'plant': fmi3DoStep at t = 2 returned DISCARD: fmi3DoStep at "
                                          r"t = 2: pump = \[nan, 0.5\]: inputs must be finite$") as info:
        m.run(4, {("plant", "pump[1]"): _nan_at(2, 4), ("plant", "pump[2]"): np.full(4, 0.5)}, record="plant")
    assert len(info.value.partial) == 2
    # the instances were freed: the same master runs again
    assert len(m.run(2, {("plant", "pump[1]"): np.ones(2)}, record="plant")) == 2


def test_an_error_in_fmi3_dostep_stops_a_scenario_with_one_line(twin_fmu, tmp_path, capsys):
    lines = TWIN[:3] + ['start = { h_max = 0.8 }', 'step = 0.1']   # the reference asks for 1.5: it overflows
    path = _twin_scenario(tmp_path, twin_fmu, lines, name="overflow")
    run = run_scenario(load(path))
    assert run.diverged and "\n" not in run.message
    assert re.fullmatch(r"FMU 'plant': fmi3DoStep at t = [0-9.]+ returned ERROR: fmi3DoStep at t = [0-9.]+: "
                        r"h\[[12]\] = [0-9.]+ > h_max = 0.8: the tank overflows", run.message), run.message
    assert 0 < len(run.table) < SAMPLES
    # the same overflow as the model's own end (fmi3DoStep returns OK with terminateSimulation): a Boolean start
    ended = _twin_scenario(tmp_path, twin_fmu, TWIN[:3] + ['start = { h_max = 0.8, terminate_on_overflow = true }',
                                                            'step = 0.1'], name="ended")
    end = run_scenario(load(ended))
    assert end.diverged and len(end.table) == len(run.table), end.message
    assert re.fullmatch(r"FMU 'plant': fmi3DoStep at t = [0-9.]+ asked to end the simulation \(terminateSimulation, "
                        r"last successful time [0-9.]+\): fmi3DoStep at t = [0-9.]+: h\[[12]\] = [0-9.]+ > h_max = "
                        r"0.8: the tank overflows; terminateSimulation", end.message), end.message
    # and in initialisation: a cross-section the FMU refuses
    bad = _twin_scenario(tmp_path, twin_fmu, TWIN[:3] + ['start = { "A[2]" = -1.0 }'], name="bad_area")
    run = run_scenario(load(bad))
    assert run.diverged and run.message == ("FMU 'plant': fmi3ExitInitializationMode at t = 0 returned ERROR: "
                                            "A = [5, -1], h_max = 100: cross-sections and h_max must be > 0")


def test_a_refused_fmi3_instantiation_names_the_function_and_the_fmus_reason(twin_fmu, tmp_path):
    other = tmp_path / "Tank2FMI3.fmu"
    with zipfile.ZipFile(twin_fmu) as src, zipfile.ZipFile(other, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data = data.replace(b"{2f61c0d4-", b"{00000000-")
            dst.writestr(item, data)
    with pytest.raises(MasterError) as info:
        Master([FMUSpec("plant", other)], [], 1.0).run(1)
    assert str(info.value) == ("FMU 'plant': fmi3InstantiateCoSimulation at t = 0 failed (Failed to instantiate "
                               "FMU): instantiationToken does not match")


# ------------------------------------------------------------------ refused at load time, exit 2
def _with_structural_parameter(fmu, folder):
    """The twin with its arrays sized by a structural parameter ``n`` (only the XML is read at load time)."""
    out = folder / "Tank2FMI3.fmu"
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(out, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                text = data.decode().replace('<Dimension start="2"/>', '<Dimension valueReference="8"/>')
                text = text.replace("  </ModelVariables>", '    <UInt64 name="n" valueReference="8" causality='
                                    '"structuralParameter" variability="fixed" start="2"/>\n  </ModelVariables>')
                data = text.encode()
            dst.writestr(item, data)
    return out


def _base(*extra):
    return ['fmu = "Tank2FMI3.fmu"', 'inputs = ["pump"]', 'outputs = ["h"]', *extra]


CASES = {
    "element out of range": (['fmu = "Tank2FMI3.fmu"', 'inputs = ["pump[1]", "pump[3]"]', 'outputs = ["h"]'],
                             ["plant.inputs = 'pump[3]'", "no variable 'pump[3]'", "its inputs: pump[1..2]",
                              "its outputs: h[1..2]"]),
    "wrong index count": (['fmu = "Tank2FMI3.fmu"', 'inputs = ["pump[1,1]", "pump[2]"]', 'outputs = ["h"]'],
                          ["plant.inputs = 'pump[1,1]'", "no variable 'pump[1,1]'"]),
    "an element twice": (['fmu = "Tank2FMI3.fmu"', 'inputs = ["pump", "pump[2]"]', 'outputs = ["h"]'],
                         ["plant.inputs = 'pump[2]'", "named twice"]),
    "parameter as output": (['fmu = "Tank2FMI3.fmu"', 'inputs = ["pump"]', 'outputs = ["h[1]", "A[2]"]'],
                            ["plant.outputs = 'A[2]'", "is a parameter, not an output"]),
    "the independent variable": (['fmu = "Tank2FMI3.fmu"', 'inputs = ["pump[1]"]', 'outputs = ["time"]'],
                                 ["plant.outputs = 'time'", "is an independent, not an output"]),
    "array size": (_base('start = { A = [4.0] }'),
                   ["plant.start.A = [4.0]", "an array of 2 element(s) (A[1..2]); give an array of 2 values"]),
    "scalar for an array": (_base('start = { k = 1.0 }'), ["plant.start.k = 1.0", "an array of 2 element(s)"]),
    "array for an element": (_base('start = { "A[1]" = [4.0] }'),
                             ["plant.start.A[1] = [4.0]", "of type Float64; give one value, not an array"]),
    "not a number": (_base('start = { A = [4.0, "x"] }'),
                     ["plant.start.A = [4.0, 'x']", "of type Float64; give a finite number for each element"]),
    "an output's start": (_base('start = { "h[1]" = 1.0 }'), ["plant.start.h[1] = 1.0", "is an output"]),
    "structural parameter": (_base('start = { n = 3 }'),
                             ["plant.start.n = 3", "is a structural parameter (it sizes arrays)"]),
    "channel counts": (['fmu = "Tank2FMI3.fmu"', 'inputs = ["pump"]', 'outputs = ["h[1]"]'],
                       ["plant.inputs = ['pump']", "2 input(s) but 1 output(s)"]),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_bad_fmi3_plant_table_exits_2_with_one_line(case, twin_fmu, tmp_path, capsys):
    _with_structural_parameter(twin_fmu, tmp_path)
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


def test_names_of_array_elements_are_row_major_and_one_based(tmp_path):
    """A 2 x 3 matrix and a vector sized by a structural parameter, read by fmpy from a model description."""
    (tmp_path / "modelDescription.xml").write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="3.0" modelName="m" '
        'instantiationToken="{x}"><CoSimulation modelIdentifier="m"/><ModelVariables>'
        '<Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>'
        '<UInt64 name="n" valueReference="1" causality="structuralParameter" variability="fixed" start="4"/>'
        '<Float64 name="M" valueReference="2" causality="parameter" variability="fixed" start="1 2 3 4 5 6">'
        '<Dimension start="2"/><Dimension start="3"/></Float64>'
        '<Float64 name="v" valueReference="3" causality="input" start="0 0 0 0"><Dimension valueReference="1"/>'
        '</Float64><Float64 name="x[1]" valueReference="4" causality="input" start="0"/>'
        '</ModelVariables><ModelStructure/></fmiModelDescription>')
    md = read_model_description(str(tmp_path / "modelDescription.xml"))
    table = {v.name: v for v in md.modelVariables}
    assert element_names(table["M"]) == ["M[1,1]", "M[1,2]", "M[1,3]", "M[2,1]", "M[2,2]", "M[2,3]"]
    assert [resolve(table, n)[1] for n in ("M[1,1]", "M[1,3]", "M[2,1]", "M[2,3]")] == [0, 2, 3, 5]
    assert element_names(table["v"]) == ["v[1]", "v[2]", "v[3]", "v[4]"] and resolve(table, "v[4]")[1] == 3
    for bad in ("M[3,1]", "M[0,1]", "M[1]", "v[5]", "v[1,1]", "n[1]", "w[1]"):
        assert resolve(table, bad) is None, bad
    assert resolve(table, "x[1]") == (table["x[1]"], None)     # a scalar named with brackets is itself


# ------------------------------------------------------------------ inspect, validate
def test_inspect_prints_the_fmi3_interface_and_its_skeleton_runs(twin_fmu, tmp_path, capsys):
    rc, out = _inspect([str(twin_fmu)], capsys)
    assert rc == 0
    for text in ("Tank2FMI3.fmu: FMI 3.0 co-simulation, model identifier Tank2FMI3", "inputs (1):",
                 "  pump[1..2] = [0.0, 0.0]  Float64  continuous", "outputs (1):", "  h[1..2]  Float64  [m]",
                 "parameters (5):", "  terminate_on_overflow = false  Boolean  fixed", "  A[1..2] = [5.0, 6.0]  Float64  [m2]  fixed", "  c = 0.3  Float64  fixed",
                 "default experiment: startTime 0.0, stopTime 400.0, stepSize 0.1",
                 'inputs = ["pump[1]", "pump[2]"]', 'outputs = ["h[1]", "h[2]"]', "step = 0.1",
                 "# start = { A = [5.0, 6.0], k = [1.0, 1.0], c = 0.3, h_max = 100.0, terminate_on_overflow = false }"):
        assert text in out, text
    target = tmp_path / "elsewhere" / "twin.toml"
    rc, out = _inspect([str(twin_fmu), "--scenario", str(target)], capsys)
    assert rc == 0
    sc = load(target)
    assert sc.plant_fmu.path == twin_fmu.resolve() and sc.plant_fmu.substeps == 10 and sc.n == 2
    run = run_scenario(sc)
    assert not run.diverged and len(run.table) == sc.samples == 400
    np.testing.assert_array_equal(run.table["r[2]"][300:], 1.0)
    # the commented start values are valid as they are
    text = target.read_text()
    target.write_text(re.sub(r"^# (start = .*?) #.*$", r"\1", text, flags=re.M))
    assert load(target).plant_fmu.start == {"A": [5.0, 6.0], "k": [1.0, 1.0], "c": 0.3, "h_max": 100.0,
                                            "terminate_on_overflow": False}


def test_validate_finds_no_problem_in_the_fmi3_twin(twin_fmu, capsys):
    from fmpy.validation import validate_fmu as fmpy_validate

    from controller_fmu.validate import validate_fmu
    assert fmpy_validate(str(twin_fmu)) == []
    assert validate_fmu(twin_fmu) == []
    with zipfile.ZipFile(twin_fmu) as z:
        assert {"binaries/x86_64-linux/Tank2FMI3.so", "sources/buildDescription.xml"} <= set(z.namelist())


# ------------------------------------------------------------------ SSP
def test_ssp_archive_holds_the_fmi3_plant_with_element_connectors(twin_fmu, tmp_path):
    from scenarios.scenario.ssp import export_ssp
    sc = load(_twin_scenario(tmp_path, twin_fmu, TWIN[:3] + ['start = { "A[1]" = 4.0, k = [1.0, 0.9] }'],
                             master="jacobi", name="ssp3"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        path = export_ssp(sc, tmp_path / "twin.ssp")
    assert any("SSP 1.0 has scalar connectors only" in str(w.message) and "pump[1]" in str(w.message)
               for w in caught)
    with zipfile.ZipFile(path) as z:
        assert z.read("resources/Tank2FMI3.fmu") == twin_fmu.read_bytes()
        ssd = z.read("SystemStructure.ssd").decode()
    for text in ('<ssd:Connector name="pump[1]" kind="input">', '<ssd:Connector name="h[2]" kind="output">',
                 'startElement="plant" startConnector="h[2]" endElement="controller" endConnector="y[2]"',
                 'startElement="controller" startConnector="u[1]" endElement="plant" endConnector="pump[1]"'):
        assert text in ssd, text
    plant = ssd.split('<ssd:Component name="plant"')[1].split("</ssd:Component>")[0]
    bindings = dict(re.findall(r'<ssv:Parameter name="([^"]+)">\s*<ssv:Real value="([^"]+)"', plant))
    assert bindings == {"A[1]": "4.0", "k[1]": "1.0", "k[2]": "0.9"}
    # every plant connector and binding of the archive is an element of the FMU's variables
    md = read_model_description(str(twin_fmu))
    table = {v.name: v for v in md.modelVariables}
    names = re.findall(r'<ssd:Connector name="([^"]+)"', plant) + re.findall(r'<ssv:Parameter name="([^"]+)"', plant)
    assert len(names) == 4 + 3 and all(resolve(table, n) is not None for n in names), names
    # libcosim, which loads FMI 1.0/2.0 only (an FMI 3.0 FMU crashes it), is not handed the archive
    from scenarios.scenario.system import run_libcosim
    with pytest.raises(ValueError, match=r"^Tank2FMI3.fmu is an FMI 3.0 FMU; libcosim runs FMI 1.0 and 2.0 FMUs only"):
        run_libcosim(sc, ssp=path)


# ------------------------------------------------------------------ sweep on a real Dask cluster
def test_a_sweep_of_the_fmi3_plant_on_a_local_dask_cluster_equals_simulate(twin_fmu, tmp_path, tmp_path_factory):
    pytest.importorskip("distributed")
    pytest.importorskip("pyarrow")
    import os

    from test_sweep import _cluster

    from scenarios.studies import sweep as sweep_mod
    from scenarios.studies.sweep_spec import make_sweep
    path = _twin_scenario(tmp_path, twin_fmu, samples=120, name="twin_sweep")
    sc = load(path)
    expected = {}
    for controller in ("default", "no-network"):     # in-process first: the workers find the FMUs exported
        for forgetting in (0.98, 0.995):
            run = run_scenario(replace(sc, overrides={"forgetting": forgetting}), controller, 0)
            assert not run.diverged, run.message
            expected[(controller, forgetting)] = run.metrics["channels"]
    spec = make_sweep({"scenarios": [str(path)], "controllers": ["default", "no-network"], "seeds": [0],
                       "grid": {"forgetting": [0.98, 0.995]}}, tmp_path / "s.toml")
    cluster = _cluster(tmp_path_factory, os.environ["XDG_CACHE_HOME"])
    try:
        outcome, _summary, _files = sweep_mod.sweep(spec, tmp_path / "out", scheduler=cluster.address,
                                                    progress=False)
    finally:
        cluster.stop()
    rows = outcome.rows
    assert len(rows) == 4 and {r["status"] for r in rows} == {"ok"}
    assert all(r["worker"].startswith("tcp://127.0.0.1:") for r in rows)
    for r in rows:
        channels = expected[(r["controller"], r["forgetting"])]
        for i, ch in enumerate(channels, start=1):
            for name, value in ch.items():
                want = value if value is None or isinstance(value, (int, float)) else json.dumps(value)
                assert r[f"{name}_{i}"] == want, (r["controller"], r["forgetting"], name, i)
    assert len({r["ratio_to_floor_1"] for r in rows}) == 4     # four different runs


# ------------------------------------------------------------------ the shipped example
def test_the_fmi3_example_scenario_simulates(twin_fmu, tmp_path, capsys):
    shutil.copy(SOURCE_DIR_FMI3.parent / "tank2_fmi3.toml", tmp_path / "tank2_fmi3.toml")
    shutil.copy(twin_fmu, tmp_path / "Tank2FMI3.fmu")
    sc = load(tmp_path / "tank2_fmi3.toml")
    assert sc.plant_fmu.inputs == ("pump[1]", "pump[2]") and sc.plant_fmu.start == {"A[1]": 4.0, "c": 0.25}
    out = tmp_path / "out"
    rc, _err = _cli(["simulate", str(tmp_path / "tank2_fmi3.toml"), "--samples", "400", "--out", str(out)], capsys)
    assert rc == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert not metrics["diverged"] and max(c["ratio_to_floor"] for c in metrics["channels"]) < 2.0
    assert (out / "outputs.png").stat().st_size > 0
    # the array elements' names and their array's unit, as metrics.json gives them for the figures
    assert [(g["name"], g["unit"]) for g in metrics["signals"]["y"]] == [("h[1]", "m"), ("h[2]", "m")]
    assert [g["name"] for g in metrics["signals"]["u"]] == ["pump[1]", "pump[2]"]
