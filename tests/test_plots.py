"""Figures drawn from result files alone (scenarios/analysis/plots.py, scenarios/analysis/plots_compare.py,
issue 13)."""
import json

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

from matplotlib.collections import PolyCollection  # noqa: E402

from scenarios.analysis import plots, plots_compare  # noqa: E402
from scenarios.cosim.loop import ResultTable  # noqa: E402

N = 400
WINDOW = [200, 400]
META = {"scenario": "demo", "controller": "default", "description": "A made-up two-channel run for the tests.",
        "window": WINDOW, "u_min": [-1.0, -1.0], "u_max": [1.0, 1.0],
        "events": [{"sample": 150, "label": "gains change"}]}
RUN_FIGURES = ("outputs", "error", "control", "estimates", "gains", "modelling_error")


def _table(diagnostics=True) -> ResultTable:
    k = np.arange(N)
    cols = {"time": k * 2.0}
    r = [np.where((k // 40) % 2 == 0, 1.0, 0.5), np.where((k // 60) % 2 == 0, 0.8, 0.4)]
    for name, f in (("r", lambda i: r[i]), ("y", lambda i: np.r_[0.0, r[i][:-1]] * 0.98),
                    ("u", lambda i: np.clip(np.sin(k / 7.0 + i) * 1.5, -1, 1))):
        for i in range(2):
            cols[f"{name}[{i + 1}]"] = f(i)
    if diagnostics:
        for i in range(2):
            c = f"[{i + 1}]"
            cols["a_hat" + c] = 0.5 + 0.0 * k
            cols["b_hat" + c] = 0.8 + 0.0 * k
            cols["f0_hat" + c] = 0.01 * np.sin(k / 9.0)
            cols["kp" + c] = 0.6 + 0.0 * k
            for g in ("k1", "k2", "k3", "k4"):
                cols[g + c] = 0.1 * (i + 1) + 0.0 * k
            cols["spr_ok" + c] = np.where((k > 30) & (k < 40), 0.0, 1.0)
    return ResultTable(cols)


def _folder(tmp_path, meta=META, diagnostics=True):
    tmp_path.mkdir(parents=True, exist_ok=True)
    _table(diagnostics).to_csv(tmp_path / "result.csv")
    if meta is not None:
        (tmp_path / "metrics.json").write_text(json.dumps(meta))
    return tmp_path / "result.csv"


def _titles(fig):
    return [ax.get_title(loc="left") for ax in fig.axes]


@pytest.fixture
def no_simulation(monkeypatch):
    """Plotting must never simulate: running a loop or a scenario fails the test."""
    import scenarios.cosim.loop
    import scenarios.scenario.runner

    def refuse(*args, **kwargs):
        raise AssertionError("plotting simulated")
    monkeypatch.setattr(scenarios.scenario.runner, "run_scenario", refuse)
    monkeypatch.setattr(scenarios.cosim.loop, "run_loop", refuse)


@pytest.mark.parametrize("fmt", ["png", "svg", "pdf"])
def test_every_figure_is_written_from_the_result_files_alone(tmp_path, fmt, no_simulation):
    csv = _folder(tmp_path)
    files = plots.plot_run(csv, tmp_path, fmt=fmt)
    assert [f.name for f in files] == [f"{name}.{fmt}" for name in RUN_FIGURES]
    assert all(f.is_file() and f.stat().st_size > 1000 for f in files)


def test_titles_come_from_the_scenario(tmp_path):
    table = _table()
    for make in (plots.figure_outputs, plots.figure_error, plots.figure_control, plots.figure_estimates,
                 plots.figure_gains, plots.figure_modelling_error):
        fig = make(table, META)
        head = fig._suptitle.get_text()
        assert head.startswith("demo - default controller: ") and META["description"] in head
        assert "paper fig" not in head
        matplotlib.pyplot.close(fig)


def test_outputs_have_a_panel_and_a_zoom_per_channel_and_mark_the_event():
    fig = plots.figure_outputs(_table(), META)
    titles = _titles(fig)
    assert titles == ["channel 1: reference and output", "zoom: plant event, 300 s",
                      "channel 2: reference and output", "zoom: plant event, 300 s"]
    main, zoom = fig.axes[0], fig.axes[1]
    # the window is shaded from its first sample; the event is a vertical line at 150 samples * 2 s
    spans = [p for p in main.patches if p.get_label() == "evaluation window"]
    assert spans and spans[0].get_x() == pytest.approx(WINDOW[0] * 2.0)
    assert any(list(line.get_xdata()) == [300.0, 300.0] for line in main.lines)
    assert zoom.get_xlim() == pytest.approx((260.0, 418.0))          # rows 150 - 20 .. 150 + 59
    legend = fig.legends[0]
    assert not main.get_legend() and "plant event: gains change (t = 300 s)" in [t.get_text() for t in legend.texts]
    matplotlib.pyplot.close(fig)


def test_the_zoom_falls_back_to_a_step_in_the_window_then_to_the_start():
    table = _table()
    meta = dict(META, events=[])
    first, end, what = plots.zoom_span(table, meta, 0)
    assert what == "zoom: step at 400 s" and first < 200 <= end      # the first step at or after row 200
    first, end, what = plots.zoom_span(table, dict(meta, window=[0, N]), 0)
    assert what == "zoom: step at 80 s"
    flat = ResultTable({"time": np.arange(50.0), "r[1]": np.ones(50), "y[1]": np.ones(50)})
    assert plots.zoom_span(flat, {}, 0) == (0, 50, "zoom: start from rest")


def test_control_draws_the_limits_and_shades_the_saturated_stretches():
    fig = plots.figure_control(_table(), META)
    ax = fig.axes[0]
    levels = sorted(line.get_ydata()[0] for line in ax.lines if list(line.get_xdata()) == [0, 1])   # axhline
    assert levels == [-1.0, 1.0]
    bars = [c for c in ax.collections if isinstance(c, PolyCollection)
            and c.get_label() == "at a limit"]
    assert bars
    assert "limits [-1, 1], at a limit" in ax.get_title(loc="left")
    matplotlib.pyplot.close(fig)


def test_control_without_recorded_limits_says_so(tmp_path):
    fig = plots.figure_control(_table(), {})
    assert fig.axes[0].get_title(loc="left") == "channel 1: control (output limits not recorded)"
    assert not [line for line in fig.axes[0].lines if list(line.get_xdata()) == [0, 1]]
    matplotlib.pyplot.close(fig)


def test_estimates_and_gains_name_their_panels_and_mark_spr_failures():
    fig = plots.figure_estimates(_table(), META)
    titles = _titles(fig)
    assert titles[:3] == ["estimate a_hat of a (eq. 41)", "estimate b_hat of b (eq. 41)",
                          "proportional gain kp (eq. 17)"]
    assert titles[3] == "SPR margin 1 + b_hat kp - |a_hat| (spr_ok false: 9 samples)"
    assert "spr_ok false (any channel)" in [t.get_text() for t in fig.legends[0].texts]
    matplotlib.pyplot.close(fig)
    fig = plots.figure_gains(_table(), META)
    assert [t.split(",")[0] for t in _titles(fig)] == ["adaptive gain k1", "adaptive gain k2",
                                                       "adaptive gain k3", "adaptive gain k4"]
    k2 = fig.axes[1].lines[1].get_ydata()
    assert np.all(k2 == 0.2)                         # channel 2's k2 column, drawn as recorded
    matplotlib.pyplot.close(fig)


def test_modelling_error_is_the_realised_one_against_the_estimate_of_the_sample_before():
    table = _table()
    fig = plots.figure_modelling_error(table, META)
    realised, estimate = fig.axes[0].lines[0].get_ydata(), fig.axes[0].lines[1].get_ydata()
    y, u = table["y[1]"], table["u[1]"]
    np.testing.assert_allclose(realised[1:], y[1:] - 0.5 * y[:-1] - 0.8 * u[:-1], rtol=0, atol=1e-15)
    np.testing.assert_allclose(estimate[1:], table["f0_hat[1]"][:-1], rtol=0, atol=0)
    matplotlib.pyplot.close(fig)


def test_a_result_without_diagnostics_gets_the_first_three_figures(tmp_path):
    csv = _folder(tmp_path, meta=None, diagnostics=False)
    assert [f.stem for f in plots.plot_run(csv, tmp_path)] == ["outputs", "error", "control"]


def test_read_meta_and_bad_format(tmp_path):
    csv = _folder(tmp_path)
    assert plots.read_meta(csv)["scenario"] == "demo"
    with pytest.raises(ValueError, match="format = 'jpg'; allowed: png, svg, pdf"):
        plots.plot_run(csv, tmp_path, fmt="jpg")


def _compare_folder(tmp_path):
    for v in ("default", "paper", "pi"):
        _folder(tmp_path / v)
    data = {"scenario": "demo", "seeds": 1, "window": WINDOW,
            "ratio_to_floor": {"default": [1.05, 1.1], "paper": None, "pi": [1.6, None]}}
    (tmp_path / "compare.json").write_text(json.dumps(data))
    return tmp_path


def test_compare_bar_chart_has_a_bar_per_controller_and_channel(tmp_path):
    data = json.loads((_compare_folder(tmp_path) / "compare.json").read_text())
    fig = plots_compare.figure_ratio(data["ratio_to_floor"], "demo")
    ax = fig.axes[0]
    heights = [p.get_height() for p in ax.patches]
    assert len(heights) == 6
    assert heights[:2] == pytest.approx([1.05, 1.1]) and np.isnan(heights[5])
    labels = [t.get_text() for t in fig.legends[0].texts]
    assert sorted(labels) == ["default", "one-step floor (1.0)", "paper (diverged)", "pi"]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["channel 1", "channel 2"]
    matplotlib.pyplot.close(fig)


def test_compare_small_multiples_one_row_per_controller(tmp_path, no_simulation):
    folder = _compare_folder(tmp_path)
    files = plots_compare.plot_compare(folder, span=(250, 300), fmt="svg")
    assert [f.name for f in files] == ["compare_ratio.svg", "compare_outputs.svg"] and all(f.is_file() for f in files)
    results = {v: folder / v / "result.csv" for v in ("default", "paper", "pi")}
    fig = plots_compare.figure_small_multiples(results, (250, 300), "demo")
    assert _titles(fig) == [f"{v}, channel {i}" for v in ("default", "paper", "pi") for i in (1, 2)]
    assert fig.axes[0].lines[1].get_xdata()[0] == 500.0 and len(fig.axes[0].lines[1].get_xdata()) == 50
    assert "samples 250..299" in fig._suptitle.get_text()
    matplotlib.pyplot.close(fig)
    assert plots_compare.default_span(_table(), WINDOW) == (200, 400)
