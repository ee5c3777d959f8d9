"""One PI baseline everywhere: simulate --controller pi, compare, compare --all and sweeps take
their gains from scenarios.studies.pi_tuning.pi_baseline -- tuned on the scenario by default, the file's
[baseline] table only when asked for (--pi scenario), never a default the user did not write."""
from dataclasses import replace

import pytest

from scenarios.studies import pi_tuning, sweep

from scenarios.scenario import runner
from scenarios.scenario.spec import ScenarioError, find, load
from scenarios.studies.sweep_spec import make_sweep

SAMPLES = 200


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("HYPERSTABLE_CACHE_DIR", str(tmp_path / "cache"))


def test_the_tuned_baseline_is_the_search_and_is_kept(cache, monkeypatch):
    sc = find("narendra").shortened(SAMPLES)
    tuned, record = pi_tuning.pi_baseline(sc)
    t = pi_tuning.tune_pi(sc)
    assert record["source"] == "tuned" and record["tuned"] and record["runs"] == t.runs
    assert tuned.baseline == {"kp": [t.kp], "ki": [t.ki]} and record["cost"] == t.cost
    assert sc.baseline == {"kp": [0.3], "ki": [0.3]}          # the file's table, left as it is
    # a second compare does not search again: the tuning comes from the cache
    monkeypatch.setattr(pi_tuning, "tune_pi", lambda *a: pytest.fail("tuned again"))
    assert pi_tuning.pi_baseline(sc)[0].baseline == tuned.baseline
    # another scenario (another reference) is another tuning
    with pytest.raises(pytest.fail.Exception, match="tuned again"):
        pi_tuning.pi_baseline(find("narendra").shortened(SAMPLES + 1))


def test_the_scenario_baseline_is_an_explicit_alternative(cache):
    sc = find("paper").shortened(SAMPLES)
    same, record = pi_tuning.pi_baseline(sc, "scenario")
    assert same is sc and record == {"source": "scenario", "tuned": False,
                                     "gains": {"kp": [0.6, 0.5], "ki": [0.45, 0.55]}}
    with pytest.raises(ValueError, match=r"pi = 'best' is unknown; allowed: tuned, scenario"):
        pi_tuning.pi_baseline(sc, "best")


def test_no_hidden_default_gains(tmp_path, cache):
    """A scenario without [baseline] has no gains: --pi scenario says so in one line, and the runner
    refuses a PI without gains instead of inventing some."""
    sc = find("paper")
    text = sc.path.read_text()
    start = text.index("[baseline]")
    end = text.index("\n[", start + 1)
    bare = tmp_path / "bare.toml"
    bare.write_text(text[:start] + text[end + 1:])
    plain = load(bare)
    assert plain.baseline == {}
    with pytest.raises(ValueError) as exc:
        pi_tuning.pi_baseline(plain, "scenario")
    assert "\n" not in str(exc.value) and "no [baseline] table" in str(exc.value) and "bare.toml" in str(exc.value)
    with pytest.raises(ValueError, match="carries no PI gains"):
        runner.run_scenario(plain.shortened(SAMPLES), "pi", backend="inprocess")
    half = tmp_path / "half.toml"
    half.write_text(text.replace("ki = [0.45, 0.55]\n", "", 1))
    with pytest.raises(ScenarioError, match=r"baseline\.ki.*must be 2 finite numbers"):
        load(half)


def test_compare_all_and_sweeps_run_the_pi_of_compare(cache):
    names = ["narendra", "paper"]
    spec = make_sweep({"name": "t", "scenarios": names, "controllers": ["default", "pi"], "samples": SAMPLES},
                      "test")
    resolved = sweep.with_pi_baseline(spec)
    for sc, name in zip(resolved.scenarios, names):
        assert sc.baseline == pi_tuning.pi_baseline(find(name).shortened(SAMPLES))[0].baseline
    assert all(r.scenario.baseline == sc.baseline for r in resolved.runs() for sc in resolved.scenarios
               if r.scenario.name == sc.name)
    assert [sc.baseline for sc in sweep.with_pi_baseline(spec, "scenario").scenarios] == \
        [find(n).baseline for n in names]
    no_pi = replace(spec, controllers=("default",))
    assert sweep.with_pi_baseline(no_pi) is no_pi          # nothing tuned when no PI runs
