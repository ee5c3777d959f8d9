"""The long-run study (``scenarios/studies/longrun.py``, issue 21 item 4): its reference, its
reading of the integral from the loop's block, its figures and its trend."""
from __future__ import annotations

import numpy as np
import pytest

from controller_fmu.core import ControllerConfig, HyperstableController
from scenarios.scenario.spec import find
from scenarios.studies import longrun, zoo
from scenarios.studies.pi_tuning import make_plant


def test_the_reference_is_extended_and_a_csv_reference_repeated():
    sc = find("paper")
    R = longrun.long_reference(sc, 12_000)
    assert R.shape == (12_000, 2)
    assert np.array_equal(R[:sc.samples], sc.reference(0))
    assert np.array_equal(R[:, 0], sc.reference(0, 12_000)[:, 0])     # the square continues
    ramp = find(str(zoo.ZOO_DIR / "drifting_gain_ramp.toml"))
    R = longrun.long_reference(ramp, 2 * ramp.samples + 7)
    base = ramp.reference(0)[:, 0]
    assert np.array_equal(R[:ramp.samples, 0], base) and np.array_equal(R[ramp.samples:2 * ramp.samples, 0], base)


def test_the_integral_read_from_the_loop_is_the_python_controllers():
    sc, samples = find("paper"), longrun.TRACE * longrun.CHUNK
    res = longrun.run_long(sc, samples)
    assert not res["diverged"] and res["samples_run"] == samples
    ctrl, plant = HyperstableController(ControllerConfig.preset("default", 2, seed=0)), make_plant(sc, 0)
    R, z = longrun.long_reference(sc, samples), []
    for k in range(samples):
        u = ctrl.step(R[k], plant.y)
        plant.step(u, sc.Ts)
        if (k + 1) % longrun.CHUNK == 0:
            z.append(np.array(ctrl.get_state()["z"], dtype=float))
    assert res["gains"]["z"]["max"] == pytest.approx(np.abs(z).max(axis=0), abs=1e-6)
    assert res["gains"]["z"]["trace"] == pytest.approx(np.array(z).T, abs=1e-6)     # one z per 1 % here
    for key in longrun.TRACKED:
        assert set(res["gains"][key]) >= {"max", "drift", "wander", "swing", "trace"}


def test_a_run_shorter_than_the_trace_is_refused():
    with pytest.raises(ValueError, match="samples"):
        longrun.run_long(find("paper"), longrun.TRACE * longrun.CHUNK - 1)


def test_trend_is_the_move_of_a_straight_line_over_the_last_half():
    n = longrun.TRACE
    line = np.linspace(0.0, 1.0, n)[None, :]             # rises by 1 over the run
    assert longrun.trend(line)[0] == pytest.approx((n // 2) / (n - 1), rel=1e-12)
    flat = np.r_[np.zeros(n // 2), np.tile([1.0, -1.0], n // 4)][None, :]
    assert longrun.trend(flat)[0] < 0.1 * 2.0          # a tenth of what it swings
