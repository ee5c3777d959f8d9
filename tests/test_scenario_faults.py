"""The scenario layer's declarations and what it hands the command line and the figures.

``--set NAME=VALUE`` as ``Scenario.with_settings``, the evaluation window note of
``--samples``, the output limits and plant events in ``metrics.json``, one
declaration per fact, and imports at the top of the scenario layer's modules.
(The fault cases of scenario and result files are in ``tests/faults/test_scenario_files.py``.)
"""
from __future__ import annotations

import ast
import inspect
import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

import plants
import scenarios.master as master
import scenarios.runner as runner
import scenarios.spec as spec
import scenarios.system as system
from controller_fmu.core import DIAGNOSTIC_NAMES, ControllerConfig
from scenarios.examples.tank2_fmu import build_tank2
from scenarios.loop import envelope
from scenarios.spec import ScenarioError, find, load

ROOT = Path(__file__).resolve().parents[1]
#: The modules of helper H8 (the scenario layer's core), checked for deferred imports.
OWN = ("spec", "master", "runner", "loop", "system", "ssp", "user_plant", "reference", "files", "recorder")


@pytest.fixture(scope="module", autouse=True)
def cache(tmp_path_factory):
    """Exports go to a cache of this module's own, never the user's."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_CACHE_HOME", str(tmp_path_factory.mktemp("xdg_cache")))
        yield


# ------------------------------------------------------------------ --set
def test_with_settings_splits_controller_settings_and_plant_parameters():
    sc = find("paper")
    got = sc.with_settings({"eta": 0.1, "lam1": [0.4, 0.5], "b1": 0.4})
    assert got.overrides == {"eta": 0.1, "lam1": [0.4, 0.5]} and got.plant_params == {"b1": 0.4}
    assert got.settings == {"eta": 0.1, "lam1": [0.4, 0.5], "b1": 0.4}
    assert sc.overrides == {} and sc.plant_params == {}                    # the scenario itself is untouched
    cfg = runner.controller_config(got, "default", 0)
    assert cfg.eta == 0.1 and cfg.lam1 == (0.4, 0.5)
    assert got.with_settings({"plant.b1": 0.45, "controller.eta": 0.2}).plant_params == {"b1": 0.45}


@pytest.mark.parametrize("values, fragments", [
    ({"etaa": 0.1}, ["etaa = 0.1: unknown setting", "controller settings y_lags", "eta,",
                     "parameters of plant 'paper' c11", "b1", "d_eps"]),
    ({"plant.eta": 0.1}, ["plant.eta = 0.1: unknown setting"]),
    ({"controller.b1": 0.1}, ["controller.b1 = 0.1: unknown setting"]),
    ({"n": 3}, ["n = 3: unknown setting"]),
    ({"eta": -1.0}, ["scenario paper: eta = -1.0 is out of range; allowed: [0, 10]"]),
    ({"lam1": [0.4]}, ["lam1 = (0.4,): needs one value per channel"]),
    ({"b1": "big"}, ["scenario paper: plant paper:", "b1 = 'big': must be a finite number"]),
])
def test_with_settings_refuses_in_one_line_naming_the_setting_and_the_allowed(values, fragments):
    with pytest.raises(ScenarioError) as exc:
        find("paper").with_settings(values)
    msg = str(exc.value)
    assert "\n" not in msg
    for fragment in fragments:
        assert fragment in msg, (fragment, msg)


def test_with_settings_of_a_plant_fmu_sets_its_start_values_checked_against_the_fmu(tmp_path):
    build_tank2(tmp_path / "Tank2.fmu")
    text = (ROOT / "scenarios" / "examples" / "tank2.toml").read_text()
    (tmp_path / "tank2.toml").write_text(text)
    sc = load(tmp_path / "tank2.toml")
    got = sc.with_settings({"A1": 5.0, "eta": 0.2})
    assert got.plant_fmu.start == {"A1": 5.0, "c": 0.25} and got.overrides == {"eta": 0.2}
    assert sc.plant_fmu.start == {"A1": 4.0, "c": 0.25}
    with pytest.raises(ScenarioError) as exc:
        sc.with_settings({"h1": 1.0})                     # an output of the FMU
    assert "h1 = 1.0: unknown setting" in str(exc.value) and "parameters of plant FMU Tank2.fmu" in str(exc.value)
    assert "A1" in str(exc.value)
    with pytest.raises(ScenarioError, match=r"plant.start.A1 = 'x': 'A1' of Tank2.fmu is of type Real"):
        sc.with_settings({"A1": "x"})


# ------------------------------------------------------------------ the evaluation window of --samples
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
    sc = find("switching").shortened(300).with_settings({"switch_at": 120, "u_max": [4.0, 6.0]})
    assert sc.events == [{"sample": 40, "label": "fixed"}, {"sample": 120, "label": "gain change"}]
    assert find("switching").shortened(300).events == [{"sample": 40, "label": "fixed"}]   # 1500 is past the end
    run = runner.run_scenario(sc, "default", backend="inprocess")
    files = runner.write_outputs(run, tmp_path)
    meta = json.loads(files["metrics"].read_text())
    assert meta["u_min"] == [-5.0, -5.0] and meta["u_max"] == [4.0, 6.0]
    assert meta["events"] == [{"sample": 40, "label": "fixed"}, {"sample": 120, "label": "gain change"}]
    assert meta["window"] == [150, 300] and meta["window_moved"] is True and "moved by" in meta["window_note"]
    assert meta["settings"] == {"switch_at": 120, "u_max": [4.0, 6.0]}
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
    from scenarios import reference as refs
    from scenarios.spec import load
    body = ('name = "r"\nTs = 1.0\nsamples = 100\n[plant]\nname = "narendra"\n'
            '[[reference]]\nkind = "ramp"\nlevels = [0.0, 1.0]\nrise = 10\nhold = 5\n')
    (tmp_path / "r.toml").write_text(body)
    sc = load(tmp_path / "r.toml")
    np.testing.assert_array_equal(sc.reference(0)[:, 0], refs.ramp(100, [0.0, 1.0], 10, 5))
    (tmp_path / "bad.toml").write_text(body.replace("levels = [0.0, 1.0]", "levels = [1.0]"))
    with pytest.raises(ValueError, match=r"reference\[1\]\.levels = \[1\.0\]: out of range; allowed: a list of at"):
        load(tmp_path / "bad.toml")
