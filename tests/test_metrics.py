"""Metrics per channel on hand-computed signals (scenarios/analysis/metrics.py, issue 13)."""
from dataclasses import dataclass

import numpy as np
import pytest

from scenarios.cosim.loop import ResultTable
from scenarios.analysis.metrics import (MIN_STEP_SHARE, SETTLING_BAND, at_limits, channel_metrics, control_metrics,
                               longest_run, plant_events, reference_steps, step_metrics, table_metrics)


def _square(samples, high=1.0, low=0.5, hold=20):
    k = np.arange(samples)
    return np.where((k // hold) % 2 == 0, high, low)


def test_tracking_figures_by_hand():
    r = np.array([1.0, 1.0, 2.0, 2.0])
    y = np.array([0.0, 0.5, 1.0, 2.0])
    m = channel_metrics(r, y, (0, 4))[0]
    e = np.array([1.0, 0.5, 1.0, 0.0])
    assert m["rms_error"] == pytest.approx(np.sqrt(np.mean(e ** 2)), rel=1e-15)
    assert m["floor_rms"] == pytest.approx(np.sqrt(1.0 / 4), rel=1e-15)        # dr = 0, 0, 1, 0
    assert m["ratio_to_floor"] == pytest.approx(m["rms_error"] / 0.5, rel=1e-15)
    assert m["iae"] == 2.5 and m["max_abs_error"] == 1.0
    # e1(t) = r(t-1) - y(t): 0, 0.5, 0, 0
    assert m["max_abs_lagged_error"] == 0.5


def test_a_loop_one_sample_late_is_at_the_floor_and_has_no_lagged_error():
    r = _square(400)
    y = np.concatenate([[0.0], r[:-1]])           # y(t) = r(t-1): the best causal loop
    m = channel_metrics(r, y, (200, 400))[0]
    assert m["ratio_to_floor"] == pytest.approx(1.0, rel=1e-12)
    assert m["max_abs_lagged_error"] == 0.0 and m["max_abs_error_bedding_in"] == 0.0
    assert m["settling_samples_median"] == 1.0 and m["settling_samples_worst"] == 1.0
    assert m["overshoot_pct_worst"] == 0.0 and m["steps"] == 10 and m["steps_unsettled"] == 0


def test_bedding_in_error_is_not_the_start_up_step():
    r = _square(400)                               # r(0) = 1.0, steps of 0.5
    y = np.concatenate([[0.0, 0.0], r[:-2]])       # two samples late: y(1) = 0 too
    m = channel_metrics(r, y, (200, 400))[0]
    # the start from rest (|e1(1)| = r(0) = 1) is excluded; then each step leaves |e1| = 0.5 for one sample
    assert m["max_abs_error_bedding_in"] == pytest.approx(0.5)
    y2 = y.copy()
    y2[50] += 0.7                                  # a disturbance while bedding in (e1(50) was 0)
    assert channel_metrics(r, y2, (200, 400))[0]["max_abs_error_bedding_in"] == pytest.approx(0.7)
    assert channel_metrics(r, y2, (200, 400), bedding_in=40)[0]["max_abs_error_bedding_in"] == pytest.approx(0.5)


def test_overshoot_and_settling_of_a_hand_made_step():
    r = np.r_[np.zeros(10), np.ones(30)]
    y = np.r_[np.zeros(11), [1.2, 1.04], np.ones(27)]      # step at 10: y(10) = 0, then 1.2, 1.04, 1, ...
    s = step_metrics(r, y, (0, 40))
    assert s["steps"] == 1 and s["steps_unsettled"] == 0
    assert s["overshoot_pct_worst"] == pytest.approx(20.0)
    # |y - 1| > 5 % of the step at j = 0 (1.0) and j = 1 (0.2); 0.04 at j = 2 is inside
    assert s["settling_samples_worst"] == 2.0 and SETTLING_BAND == 0.05
    # a downward step: overshoot is below the new level
    s = step_metrics(-r, -y, (0, 40))
    assert s["overshoot_pct_worst"] == pytest.approx(20.0)


def test_an_unsettled_step_counts_its_segment_and_is_reported():
    r = np.r_[np.zeros(10), np.ones(20)]
    y = np.r_[np.zeros(11), np.full(19, 0.8)]
    s = step_metrics(r, y, (0, 30))
    assert s["steps_unsettled"] == 1 and s["settling_samples_worst"] == 20.0


def test_median_and_worst_over_steps():
    r = np.r_[np.zeros(10), np.ones(20), np.zeros(20)]
    y = np.r_[np.zeros(11), [1.1], np.ones(19), [-0.3], np.zeros(18)]    # 10 % up, 30 % down
    s = step_metrics(r, y, (0, 50))
    assert s["steps"] == 2
    assert s["overshoot_pct_median"] == pytest.approx(20.0) and s["overshoot_pct_worst"] == pytest.approx(30.0)


def test_small_steps_short_holds_and_sines_are_no_steps():
    r = np.r_[np.zeros(10), np.ones(20), np.full(20, 1.0 + 0.5 * MIN_STEP_SHARE), np.zeros(2), np.ones(10)]
    steps = reference_steps(r)
    assert [k for k, _ in steps] == [10, 52]       # 30: too small a step; 50: held 2 < MIN_HOLD samples
    sine = 0.5 + 0.2 * np.sin(np.arange(300) / 20.0)
    s = channel_metrics(sine, sine, (0, 300))[0]
    assert s["steps"] == 0 and s["overshoot_pct_median"] is None and s["settling_samples_worst"] is None


def test_control_effort_and_limits():
    u = np.array([0.0, 1.0, 5.0, 5.0, 5.0, 2.0, -5.0, -5.0, 0.0, 0.0])
    assert longest_run(at_limits(u, -5.0, 5.0)) == 3 and longest_run(np.zeros(3, bool)) == 0
    m = control_metrics(u, (5, 10), -5.0, 5.0)
    assert m["share_at_limits"] == pytest.approx(2 / 5) and m["longest_at_limits"] == 2
    assert m["share_at_limits_run"] == pytest.approx(5 / 10) and m["longest_at_limits_run"] == 3
    assert m["rms_u"] == pytest.approx(np.sqrt((4 + 25 + 25) / 5))
    du = np.diff(u, prepend=u[:1])[5:]
    assert m["rms_du"] == pytest.approx(np.sqrt(np.mean(du ** 2)))
    none = control_metrics(u, (5, 10))
    assert none["share_at_limits"] is None and none["rms_u"] == m["rms_u"]


def test_table_metrics_reads_the_columns_and_is_json_ready():
    n = 60
    r = np.ones(n)                                  # does not move: no floor, ratio None
    cols = {"time": np.arange(n), "r[1]": r, "y[1]": 0.9 * r, "u[1]": np.r_[np.full(10, 2.0), np.zeros(n - 10)]}
    m = table_metrics(ResultTable(cols), (30, n), ([0.0], [2.0]))[0]
    assert m["ratio_to_floor"] is None and m["share_at_limits"] == 1.0 and m["longest_at_limits_run"] == n
    assert all(v is None or isinstance(v, (int, float)) for v in m.values())    # flat: sweeps take each as a column


def test_plant_events_follow_the_parameters():
    @dataclass(frozen=True)
    class Params:
        switch_at: float = 1500.0

    class WithEvents:
        EVENTS = (("switch_at", "gains change"), (10, "fixed"))

    WithEvents.Params = Params

    Without = type("Without", (), {"Params": Params})

    assert plant_events(WithEvents) == [{"sample": 10, "label": "fixed"}, {"sample": 1500, "label": "gains change"}]
    assert plant_events(WithEvents, {"switch_at": 200})[1] == {"sample": 200, "label": "gains change"}
    assert plant_events(Without) == []
