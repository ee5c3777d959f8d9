"""The scenario layer's declarations and what it hands the command line and the figures.

``--set NAME=VALUE`` recorded on the scenario, the evaluation window note of
``--samples``, the output limits and plant events in ``metrics.json``, one
declaration per fact, and imports at the top of the scenario layer's modules.
(The fault cases of scenario and result files are in ``tests/faults/test_scenario_files.py``.)
"""
from __future__ import annotations

import ast
import inspect
import json
import textwrap
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import plants
import scenarios.cosim.master as master
import scenarios.scenario.runner as runner
import scenarios.scenario.spec as spec
import scenarios.scenario.system as system
from controller_fmu.core import DIAGNOSTIC_NAMES, ControllerConfig
from scenarios.cosim.loop import envelope
from scenarios.scenario.settings import apply_settings
from scenarios.scenario.spec import ScenarioError, find, load

ROOT = Path(__file__).resolve().parents[1]
#: The modules of helper H8 (the scenario layer's core), checked for deferred imports.
OWN = ("scenario/spec", "cosim/master", "scenario/runner", "cosim/loop", "scenario/system", "scenario/ssp",
       "cosim/user_plant", "scenario/reference", "cosim/files", "cosim/recorder")


@pytest.fixture(scope="module", autouse=True)
def cache(tmp_path_factory):
    """Exports go to a cache of this module's own, never the user's."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_CACHE_HOME", str(tmp_path_factory.mktemp("xdg_cache")))
        yield


# ------------------------------------------------------------------ --set
def test_settings_are_recorded_on_the_scenario():
    sc, applied = apply_settings(find("paper"), ["eta=0.1", "lam1=[0.4, 0.5]", "b1=0.4"])
    assert sc.overrides == {"eta": 0.1, "lam1": [0.4, 0.5]} and sc.plant_params == {"b1": 0.4}
    assert sc.settings == applied == {"controller.eta": 0.1, "controller.lam1": [0.4, 0.5], "plant.b1": 0.4}


def test_a_plant_fmu_takes_its_start_values_in_the_scenario_file_not_from_set():
    sc = replace(find("paper"), plant_fmu=object(), plant="x.fmu")
    with pytest.raises(ValueError, match=r"is an FMU; set its start values in the scenario file"):
        apply_settings(sc, ["plant.A1=5"])


def test_the_window_note_says_whether_samples_moved_the_window():
    sc = find("paper")
    assert not sc.window_moved and sc.window_note.endswith("[2500, 5000) of 5000 (as in the scenario file)")
    short = sc.shortened(1000)
    assert short.window == (500, 1000) and short.window_moved and short.shortened_from == (5000, (2500, 5000))
    assert "moved by --samples 1000" in short.window_note and "[2500, 5000) of 5000" in short.window_note
    assert short.shortened(5000).window == (2500, 5000)     # scaled from the file, not from the shortened one
    assert not short.shortened(5000).window_moved
    assert not find("narendra").shortened(find("narendra").samples).window_moved


# ------------------------------------------------------------------ metrics.json for the figures
def test_metrics_json_holds_the_output_limits_the_plant_events_and_the_window(tmp_path, monkeypatch):
    monkeypatch.setattr(plants.get("switching"), "EVENTS", [("switch_at", "gain change"), (40, "fixed")],
                        raising=False)
    monkeypatch.setattr(runner, "plot_run", lambda *a, **k: [])
    sc, _ = apply_settings(find("switching").shortened(300), ["switch_at=120", "u_max=[4.0, 6.0]"])
    assert sc.events == [{"sample": 40, "label": "fixed"}, {"sample": 120, "label": "gain change"}]
    assert find("switching").shortened(300).events == [{"sample": 40, "label": "fixed"}]   # 1500 is past the end
    run = runner.run_scenario(sc, "default", backend="inprocess")
    files = runner.write_outputs(run, tmp_path)
    meta = json.loads(files["metrics"].read_text())
    assert meta["u_min"] == [-5.0, -5.0] and meta["u_max"] == [4.0, 6.0]
    assert meta["events"] == [{"sample": 40, "label": "fixed"}, {"sample": 120, "label": "gain change"}]
    assert meta["window"] == [150, 300] and meta["window_moved"] is True and "moved by" in meta["window_note"]
    assert meta["settings"] == {"plant.switch_at": 120, "controller.u_max": [4.0, 6.0]}
    assert meta["channels"][1]["share_at_limits"] is not None
    pi = runner.scenario_metrics(runner.run_scenario(sc, "pi", backend="inprocess"))
    assert pi["u_max"] == [4.0, 6.0]                       # the baseline runs within the same limits
    assert find("paper").events == [] and runner.output_limits(find("paper"), "paper")[1] == \
        list(ControllerConfig.paper(2).u_max)


# ------------------------------------------------------------------ one declaration per fact
def test_the_master_modes_and_diagnostic_names_are_declared_once(tmp_path):
    assert not hasattr(spec, "MASTER_MODES") and spec.MODES is master.MODES
    src = inspect.getsource(system.run_libcosim)
    assert "DIAGNOSTIC_NAMES" in src and not any(f'"{name}"' in src for name in DIAGNOSTIC_NAMES)
    with pytest.raises(ScenarioError, match=r"allowed: gauss-seidel, jacobi"):
        spec.load(_toml(tmp_path, 'master = "seidel"'))


def _toml(folder: Path, line: str) -> Path:
    path = folder / "m.toml"
    path.write_text(textwrap.dedent(f"""\
        name = "m"
        Ts = 1.0
        samples = 10
        {line}
        [plant]
        name = "paper"
        [[reference]]
        kind = "constant"
        value = 1.0
        [[reference]]
        kind = "constant"
        value = 1.0
        """))
    return path


def test_the_scenario_layer_imports_at_the_top():
    bad = []
    for name in OWN:
        path = ROOT / "scenarios" / f"{name}.py"
        for fn in ast.walk(ast.parse(path.read_text())):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for node in ast.walk(fn):
                    if isinstance(node, (ast.Import, ast.ImportFrom)):
                        mod = node.names[0].name if isinstance(node, ast.Import) else (node.module or ".")
                        if mod.split(".")[0] not in ("matplotlib", "libcosimpy"):
                            bad.append(f"{path.name}:{node.lineno} {mod} in {fn.name}()")
    assert not bad, bad


def test_the_envelope_of_a_long_record_keeps_every_extreme_in_few_points():
    x = np.arange(1_000_003, dtype=float)
    y = np.sin(x / 5000.0)
    y[123_457], y[777], y[-1] = 50.0, -9.0, 3.0
    ex, ey = envelope(x, y, 4000)
    assert len(ex) <= 4000 and np.all(np.diff(ex) >= 0)
    assert ey.max() == 50.0 and ey.min() == -9.0 and 123_457.0 in ex and 777.0 in ex and ey[-1] == 3.0
    short = np.arange(10.0)
    assert envelope(short, short)[1] is short


def test_a_ramp_reference_is_a_kind_of_its_own(tmp_path):
    from scenarios.scenario import reference as refs
    body = ('name = "r"\nTs = 1.0\nsamples = 100\n[plant]\nname = "narendra"\n'
            '[[reference]]\nkind = "ramp"\nlevels = [0.0, 1.0]\nrise = 10\nhold = 5\n')
    (tmp_path / "r.toml").write_text(body)
    sc = load(tmp_path / "r.toml")
    np.testing.assert_array_equal(sc.reference(0)[:, 0], refs.ramp(100, [0.0, 1.0], 10, 5))
    (tmp_path / "bad.toml").write_text(body.replace("levels = [0.0, 1.0]", "levels = [1.0]"))
    with pytest.raises(ValueError, match=r"reference\[1\]\.levels = \[1\.0\]: out of range; allowed: a list of at"):
        load(tmp_path / "bad.toml")
