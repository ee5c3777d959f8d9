"""Small files that ask for unbounded work (issue 24, point 7): refused before anything runs, or run in
bounded memory.

A 300-sample scenario whose ``random_steps`` holds a level for 2 x 10^8 samples, or whose ramp rises over
5 x 10^7, once peaked at 1.6 and 2.4 GB (the generators built the pattern out to its period); a plant FMU
with ``step = 1e-9`` asked for 10^9 plant steps a sample.  The references are now computed in
O(samples) memory whatever the key (measured in a child process: the peak resident memory of the
scenario's run, against that of the same scenario with a hold of 10 samples), and ``plant.step`` is
bounded per sample and per run.
"""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from scenarios.examples.tank2_fmu import build_tank2
from scenarios.scenario.spec import MAX_PLANT_STEPS, MAX_SAMPLES, MAX_SUBSTEPS, ScenarioError, load

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module", autouse=True)
def cache(tmp_path_factory):
    """Exports go to a cache of this module's own, never the user's."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_CACHE_HOME", str(tmp_path_factory.mktemp("xdg_cache")))
        yield


def _scenario(folder: Path, reference: str, samples: int = 300, name: str = "bounds") -> Path:
    path = folder / f"{name}.toml"
    path.write_text(textwrap.dedent(f"""\
        name = "{name}"
        Ts = 1.0
        samples = {samples}

        [plant]
        name = "paper"

        [[reference]]
        {reference}

        [[reference]]
        kind = "constant"
        value = 0.5
        """))
    return path


HOLD = 'kind = "random_steps"\nlow = 0.5\nhigh = 1.0\nhold = {hold}\nseed = 3'
RAMP = 'kind = "ramp"\nlevels = [0.5, 1.0, 0.7]\nrise = {rise}\nhold = 0'

_PEAK = """
import resource, sys
from scenarios.scenario.runner import run_scenario
from scenarios.scenario.spec import load
run = run_scenario(load(sys.argv[1]), "default", backend="inprocess")
assert len(run.table) == 300, run.message
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
"""


def _peak_mb(path: Path) -> float:
    """Peak resident memory (MB) of a child process that loads ``path`` and runs it in process."""
    proc = subprocess.run([sys.executable, "-c", _PEAK, str(path)], capture_output=True, text=True, cwd=ROOT,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return float(proc.stdout.split()[-1])


@pytest.mark.parametrize("reference", [HOLD.format(hold=200_000_000), RAMP.format(rise=50_000_000)],
                         ids=["random_steps hold 2e8", "ramp rise 5e7"])
def test_a_hold_or_a_rise_far_beyond_the_run_costs_no_memory(tmp_path, reference):
    """The run's peak is that of the same scenario with a period of 10 samples, within 20 MB
    (the reported cases allocated 1.6 and 2.4 GB)."""
    small = _peak_mb(_scenario(tmp_path, HOLD.format(hold=10) if "hold" in reference.split("\n")[3]
                               else RAMP.format(rise=10), name="small"))
    large = _peak_mb(_scenario(tmp_path, reference, name="large"))
    assert large - small < 20.0, (small, large)


def test_long_holds_and_rises_give_the_values_of_the_short_pattern(tmp_path):
    """Past the run's end a long hold is one level and a long ramp one straight line: computed, not built."""
    sc = load(_scenario(tmp_path, HOLD.format(hold=200_000_000)))
    r = sc.reference()[:, 0]
    assert r.shape == (300,) and len(set(r.tolist())) == 1 and 0.5 <= r[0] <= 1.0
    sc = load(_scenario(tmp_path, RAMP.format(rise=50_000_000)))
    r = sc.reference()[:, 0]
    np.testing.assert_allclose(r, 0.5 + 0.5 * np.arange(1, 301) / 50_000_000, rtol=0, atol=1e-15)


@pytest.mark.parametrize("reference, fragment", [
    (HOLD.format(hold="2e8"), "reference[1].hold = 200000000.0: must be a whole number"),
    (HOLD.format(hold=10 ** 16), "reference[1].hold = 10000000000000000: out of range; allowed: [1, 10^15]"),
    (RAMP.format(rise=2 ** 70), "reference[1].rise = 1180591620717411303424: out of range"),
    ('kind = "square"\nhigh = 1.0\nlow = 0.0\nperiod = 0', "reference[1].period = 0: out of range"),
    ('kind = "step"\nbefore = 1.0\nafter = 0.0\nat = -1', "reference[1].at = -1: out of range"),
])
def test_reference_keys_beyond_their_bounds_are_refused_in_one_line(tmp_path, reference, fragment):
    path = _scenario(tmp_path, reference)
    with pytest.raises(ScenarioError) as exc:
        load(path)
    msg = str(exc.value)
    assert "\n" not in msg and str(path) in msg and fragment in msg, msg


# ------------------------------------------------------------------ plant steps
@pytest.fixture(scope="module")
def tank2(tmp_path_factory):
    return build_tank2(tmp_path_factory.mktemp("tank2") / "Tank2.fmu")


def _fmu_scenario(folder: Path, fmu: Path, step: str, samples: int = 300, Ts: float = 1.0) -> Path:
    (folder / fmu.name).write_bytes(fmu.read_bytes())
    path = folder / "tank.toml"
    path.write_text(textwrap.dedent(f"""\
        name = "tank"
        Ts = {Ts}
        samples = {samples}

        [plant]
        fmu = "{fmu.name}"
        inputs = ["pump1", "pump2"]
        outputs = ["h1", "h2"]
        step = {step}

        [[reference]]
        kind = "constant"
        value = 1.0

        [[reference]]
        kind = "constant"
        value = 1.0
        """))
    return path


@pytest.mark.parametrize("step, samples, fragment", [
    ("1e-9", 300, "plant.step = 1e-09: Ts / step = 1e+09 plant steps per sample; allowed: at most 10000"),
    ("5e-324", 300, "plant.step = 5e-324: Ts / step = inf plant steps per sample"),
    ("0.00005", 300, "Ts / step = 20000 plant steps per sample"),
    ("0.001", MAX_SAMPLES, "samples * Ts / step = 10000000 * 1000 = 10000000000 plant steps; allowed: at most 1e+09"),
], ids=["1e-9", "denormal", "just above", "the run's total"])
def test_a_plant_step_asking_for_too_many_plant_steps_is_refused_at_load(tmp_path, tank2, step, samples, fragment):
    path = _fmu_scenario(tmp_path, tank2, step, samples)
    with pytest.raises(ScenarioError) as exc:
        load(path)
    msg = str(exc.value)
    assert "\n" not in msg and str(path) in msg and fragment in msg, msg


def test_plant_steps_at_the_bounds_load_and_samples_is_checked_against_the_run_total(tmp_path, tank2):
    sc = load(_fmu_scenario(tmp_path, tank2, "0.0001"))
    assert sc.plant_fmu.substeps == MAX_SUBSTEPS
    allowed = MAX_PLANT_STEPS // MAX_SUBSTEPS
    assert sc.shortened(allowed).samples == allowed
    with pytest.raises(ScenarioError, match=r"--samples: samples \* Ts / step = 100001 \* 10000"):
        sc.shortened(allowed + 1)
