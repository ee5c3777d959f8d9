"""The in-process closed loop on the paper plant (issue: core acceptance)."""
import numpy as np

import plants
from controller_fmu.core import ControllerConfig, HyperstableController
from scenarios import floor_ratio, paper_reference, run_loop


def _ratio(preset, seed, samples=5000, window=(2500, 5000)):
    res = run_loop(HyperstableController(ControllerConfig.preset(preset, 2, seed=seed)),
                   plants.create("paper"), paper_reference(samples))
    assert not res.diverged, res.message
    assert len(res) == samples
    return floor_ratio(res.channels("r"), res.channels("y"), window)


def test_default_preset_20_seeds_within_1_3_of_the_floor():
    ratios = np.array([_ratio("default", s) for s in range(20)])
    assert np.all(ratios <= 1.3), ratios.max(axis=0)
    assert np.all(ratios >= 1.0 - 1e-9)   # nothing beats the one-step floor


def test_paper_preset_runs_without_diverging():
    for s in range(3):
        ratio = _ratio("paper", s)
        assert np.all(np.isfinite(ratio)) and np.all(ratio < 3.0), ratio


def test_result_table_columns_and_csv_roundtrip(tmp_path):
    res = run_loop(HyperstableController(), plants.create("paper"), paper_reference(30))
    assert res.names[0] == "time"
    for name in ("r[1]", "y[2]", "u[1]", "a_hat[2]", "b_hat[1]", "f0_hat[1]", "kp[2]",
                 "k1[1]", "k4[2]", "e[1]", "spr_ok[2]"):
        assert name in res.names
    path = res.to_csv(tmp_path / "r.csv")
    back = type(res).from_csv(path)
    for k in res.names:
        np.testing.assert_array_equal(back[k], res[k])
