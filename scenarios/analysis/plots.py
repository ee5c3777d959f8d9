"""Figures from result files: plotting reads results and never simulates.

:func:`plot_run` reads a run folder's ``result.csv`` and, when it is there, the
``metrics.json`` beside it (scenario name and description, evaluation window,
output limits, plant events) and writes, in PNG, SVG or PDF:

``outputs``
    Per channel the reference and the output, the evaluation window shaded,
    plant events marked, and beside it a zoom on one transient (a plant event,
    else the first reference step in the window, else the start from rest).
``error``
    Per channel the tracking error ``e = r - y`` (eq. 7) with its moving rms
    and the moving rms of the one-step floor ``r(t) - r(t-1)``.
``control``
    Per channel the control ``u`` with its limits drawn and the samples at the
    limits shaded.
``estimates``
    ``a_hat``, ``b_hat`` (eq. 41), ``kp`` (eq. 17) and the SPR margin
    ``1 + b_hat kp - |a_hat|``, the samples where ``spr_ok`` fails shaded.
``gains``
    The adaptive gains ``k1``..``k4`` (eqs. 18-21).
``modelling_error``
    The realised modelling error of sample ``k``,
    ``y(k) - a_hat(k) y(k-1) - b_hat(k) u(k-1)``, against the network's estimate
    of it made at ``k - 1`` (column ``f0_hat`` of row ``k - 1``, eq. 26), with
    the same zoom as ``outputs``.

The figures of a controller without diagnostics (the PI baseline) are the first
three.  Each ``figure_*`` function returns the matplotlib Figure (for tests);
:mod:`scenarios.analysis.plots_compare` draws the figures of ``hyperstable compare``.
"""
from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np

from ..cosim.files import atomic_path
from ..cosim.loop import ResultTable, envelope
from .metrics import at_limits, reference_steps

__all__ = ["FORMATS", "plot_run", "read_meta", "figure_outputs", "figure_error", "figure_control",
           "figure_estimates", "figure_gains", "figure_modelling_error", "zoom_span", "save"]

FORMATS = ("png", "svg", "pdf")
WIDTH = 11.0          # inches: 1100 pixels at the PNG's 100 dpi
DPI = 100


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def read_meta(result_csv) -> dict:
    """The ``metrics.json`` beside ``result_csv`` ({} when there is none)."""
    path = Path(result_csv).with_name("metrics.json")
    return json.loads(path.read_text()) if path.is_file() else {}


def _n(table: ResultTable) -> int:
    return table.channels("y").shape[1]


def _dt(table: ResultTable) -> float:
    t = table["time"]
    return float(t[1] - t[0]) if len(t) > 1 else 1.0


def _suptitle(fig, meta: dict, what: str, title: str = "") -> None:
    head = title or " - ".join(x for x in (meta.get("scenario"), meta.get("controller") and
                                           f"{meta['controller']} controller") if x)
    text = f"{head}: {what}" if head else what
    desc = meta.get("description", "")
    if desc:
        text += "\n" + "\n".join(textwrap.wrap(desc, 130)[:2])
    fig.suptitle(text, fontsize=11)


def _figure(rows: int, cols: int = 1, height: float = 2.4, width_ratios=None, sharex="col"):
    fig, axes = _plt().subplots(rows, cols, figsize=(WIDTH, 1.0 + height * rows), squeeze=False,
                                sharex=sharex, layout="constrained", width_ratios=width_ratios)
    return fig, axes


def _line(ax, t, v, where: str | None = None, **kw):
    """``ax.plot`` (``ax.step`` with ``where``) of a record thinned to what a figure can show: a long
    record keeps each block's minimum and maximum (:func:`scenarios.cosim.loop.envelope`), so that a
    million samples cost a few thousand points and no spike disappears."""
    t, v = envelope(t, v)
    return ax.step(t, v, where=where, **kw) if where else ax.plot(t, v, **kw)


def _window_shade(ax, t, window) -> None:
    if window:
        first, end = window
        last = t[min(end, len(t)) - 1]
        ax.axvspan(t[min(first, len(t) - 1)], last, color="0.92", zorder=0, label="evaluation window")


def _events(ax, meta: dict, dt: float, label: bool = True) -> None:
    for j, ev in enumerate(meta.get("events", [])):
        ax.axvline(ev["sample"] * dt, color="C4", ls="--", lw=1.0,
                   label=f"plant event: {ev['label']} (t = {ev['sample'] * dt:g} s)" if label else None)


def _signal_label(meta: dict, kind: str, i: int, fallback: str) -> str:
    """The axis label of channel ``i``'s ``y`` or ``u``: the plant FMU's own name and unit
    (``h1 [m]``, from metrics.json's ``signals``), else ``fallback``."""
    try:
        sig = meta["signals"][kind][i]
    except (KeyError, IndexError, TypeError):
        return fallback
    if sig.get("name") == sig.get("column"):
        return fallback
    return f"{sig['name']} [{sig['unit'] or 'plant units'}]"


def _finish_panel(ax, t, meta: dict, dt: float, title: str, ylabel: str) -> None:
    """Plant events, the title and y label of one panel over the whole record."""
    _events(ax, meta, dt)
    ax.set_title(title, fontsize=10, loc="left")
    ax.set_ylabel(ylabel)
    ax.set_xlim(t[0], t[-1])


def _finish(fig, axes, meta: dict, what: str, title: str = ""):
    """Grid on every axes, time labels on the bottom row, one legend below the panels, the title
    (:func:`_suptitle`); returns ``fig``."""
    axes = np.atleast_2d(axes)
    handles, labels = [], []
    for ax in axes.flat:
        ax.grid(alpha=0.3)
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 4), fontsize=9,
                   frameon=False)
    _suptitle(fig, meta, what, title)
    return fig


def zoom_span(table: ResultTable, meta: dict, channel: int = 0) -> tuple[int, int, str]:
    """Rows ``[first, end)`` of the zoomed transient of ``channel`` and a short title for it.

    A plant event when the plant has one, else the first reference step in the
    evaluation window, else the start from rest; about 80 samples.
    """
    n, dt = len(table), _dt(table)
    window = meta.get("window") or (0, n)
    events = [ev for ev in meta.get("events", []) if 0 <= ev["sample"] < n]
    if events:
        k = events[0]["sample"]
        return max(0, k - 20), min(n, k + 60), f"zoom: plant event, {k * dt:g} s"
    steps = reference_steps(table[f"r[{channel + 1}]"], window[0], min(window[1], n))
    if steps:
        k, stop = steps[0]
        seg = stop - k
        return max(0, k - max(3, seg // 5)), min(n, k + min(seg, 80)), f"zoom: step at {k * dt:g} s"
    return 0, min(n, 80), "zoom: start from rest"


def _mark_zoom(ax, t, first: int, end: int) -> None:
    ax.axvspan(t[first], t[end - 1], facecolor="none", edgecolor="C1", lw=1.5, zorder=3, label="zoomed span")


def _zoomed_channel(fig_axes_row, table, meta, i, curves, title: str, ylabel: str) -> None:
    """Draw ``curves`` of channel ``i`` on its main axes (window shaded) and on its zoom axes.

    ``curves`` is a sequence of ``(values, line keywords)``, drawn in order with
    :func:`_line` over the whole record and over the zoomed rows; plant events
    are marked on both, the zoomed span on the main axes.
    """
    ax, zx = fig_axes_row
    t, dt = table["time"], _dt(table)
    first, end, what = zoom_span(table, meta, i)
    _window_shade(ax, t, meta.get("window"))
    for a, sl in ((ax, slice(None)), (zx, slice(first, end))):
        for values, kw in curves:
            _line(a, t[sl], values[sl], **kw)
        _events(a, meta, dt)
        a.set_xlim(t[sl][0], t[sl][-1])
    _mark_zoom(ax, t, first, end)
    ax.set_title(title, fontsize=10, loc="left")
    zx.set_title(what, fontsize=10, loc="left")
    ax.set_ylabel(ylabel)


def figure_outputs(table: ResultTable, meta: dict, title: str = ""):
    """Reference and output per channel, window shaded, events, a zoom column."""
    n = _n(table)
    fig, axes = _figure(n, 2, width_ratios=(2.7, 1.3), sharex=False)
    for i in range(n):
        curves = ((table[f"r[{i + 1}]"], dict(where="post", color="k", lw=1.0, label="reference r")),
                  (table[f"y[{i + 1}]"], dict(color="C0", lw=1.1, label="output y")))
        note = _shade_supervisor(axes[i][0], table, i)
        _zoomed_channel(axes[i], table, meta, i, curves,
                        f"channel {i + 1}: reference and output{note}",
                        _signal_label(meta, "y", i, f"y{i + 1} [plant units]"))
    return _finish(fig, axes, meta, "outputs against the references", title)


def _moving_rms(x: np.ndarray, width: int) -> np.ndarray:
    """``sqrt(mean(x^2))`` over the last ``width`` samples (fewer at the start)."""
    c = np.concatenate([[0.0], np.cumsum(x ** 2)])
    k = np.arange(len(x))
    lo = np.maximum(0, k - width + 1)
    return np.sqrt(np.maximum(c[k + 1] - c[lo], 0.0) / (k + 1 - lo))


def figure_error(table: ResultTable, meta: dict, title: str = ""):
    """The tracking error per channel with its moving rms against the floor's."""
    t, n, dt = table["time"], _n(table), _dt(table)
    width = max(10, len(t) // 50)
    fig, axes = _figure(n)
    for i in range(n):
        ax = axes[i, 0]
        r, y = table[f"r[{i + 1}]"], table[f"y[{i + 1}]"]
        e = r - y
        dr = np.diff(r, prepend=r[:1])
        _window_shade(ax, t, meta.get("window"))
        _line(ax, t, e, color="0.6", lw=0.6, label="e = r - y")
        _line(ax, t, _moving_rms(e, width), color="C3", lw=1.6, label=f"rms(e), moving over {width} samples")
        _line(ax, t, _moving_rms(dr, width), color="k", lw=1.2, ls="--",
                label=f"one-step floor rms(r(t) - r(t-1)), moving over {width} samples")
        _finish_panel(ax, t, meta, dt, f"channel {i + 1}: tracking error", f"e{i + 1} [plant units]")
    return _finish(fig, axes, meta, "tracking error and the one-step floor", title)


def _shade_mask(ax, t, mask, label: str, color: str) -> None:
    """Shade the stretches where ``mask`` holds, each at least 0.3 % of the axis wide (one sample
    of a long run would be thinner than a pixel), as one collection."""
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        return
    dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
    minw = max(dt, 0.003 * float(t[-1] - t[0] + dt))
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    spans = []
    for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
        x0, w = float(t[a]), max(minw, (b - a) * dt)
        if spans and x0 <= spans[-1][0] + spans[-1][1]:
            spans[-1] = (spans[-1][0], max(spans[-1][1], x0 + w - spans[-1][0]))
        else:
            spans.append((x0, w))
    ax.broken_barh(spans, (0, 1), transform=ax.get_xaxis_transform(), facecolor=color, alpha=0.35,
                   lw=0, label=label, zorder=1)


def _shade_supervisor(ax, table: ResultTable, i: int) -> str:
    """Shade channel ``i``'s samples in the supervisor's conservative modes (D25; the ``mode[i]``
    column the controller FMU records); returns a note for the panel's title ("" when it never
    left mode 0 or the column is absent)."""
    col = f"mode[{i + 1}]"
    if col not in table.names:
        return ""
    t, mode = table["time"], np.asarray(table[col])
    _shade_mask(ax, t, mode == 1, "supervisor: conservative law (mode 1)", "C1")
    _shade_mask(ax, t, mode == 2, "supervisor: conservative for good (mode 2)", "C4")
    share = float(np.mean(mode > 0))
    return f", supervisor conservative {100 * share:.1f} % of the samples" if share > 0 else ""


def _limits(meta: dict, i: int):
    lo, hi = meta.get("u_min"), meta.get("u_max")
    if lo is None or hi is None or i >= len(lo) or i >= len(hi):
        return None
    return float(lo[i]), float(hi[i])


def figure_control(table: ResultTable, meta: dict, title: str = ""):
    """The control per channel, its limits and the samples at the limits."""
    t, n, dt = table["time"], _n(table), _dt(table)
    fig, axes = _figure(n)
    for i in range(n):
        ax = axes[i, 0]
        u = table[f"u[{i + 1}]"]
        _window_shade(ax, t, meta.get("window"))
        _line(ax, t, u, color="C2", lw=0.9, label="control u")
        lim = _limits(meta, i)
        text = f"channel {i + 1}: control"
        if lim is None:
            text += " (output limits not recorded)"
        else:
            mask = at_limits(u, *lim)
            _shade_mask(ax, t, mask, "at a limit", "C3")
            ax.axhline(lim[0], color="C3", ls="--", lw=1.0, label="output limits u_min, u_max")
            ax.axhline(lim[1], color="C3", ls="--", lw=1.0)
            span = lim[1] - lim[0]
            ax.set_ylim(min(lim[0], float(np.min(u))) - 0.05 * span, max(lim[1], float(np.max(u))) + 0.05 * span)
            text += f", limits [{lim[0]:g}, {lim[1]:g}], at a limit {100 * np.mean(mask):.1f} % of the samples"
        text += _shade_supervisor(ax, table, i)
        _finish_panel(ax, t, meta, dt, text, _signal_label(meta, "u", i, f"u{i + 1} [plant input units]"))
    return _finish(fig, axes, meta, "control and its limits", title)


def figure_estimates(table: ResultTable, meta: dict, title: str = ""):
    """``a_hat``, ``b_hat``, ``kp`` and the SPR margin, ``spr_ok`` failures shaded."""
    t, n, dt = table["time"], _n(table), _dt(table)
    fig, axes = _figure(2, 2, height=2.8)
    panels = [("a_hat", "estimate a_hat of a (eq. 41)", "a_hat [-]"),
              ("b_hat", "estimate b_hat of b (eq. 41)", "b_hat [output/input units]"),
              ("kp", "proportional gain kp (eq. 17)", "kp [input/output units]"),
              ("margin", "SPR margin 1 + b_hat kp - |a_hat|", "margin [-]")]
    fail = np.zeros(len(t), dtype=bool)
    for i in range(n):
        if f"spr_ok[{i + 1}]" in table.names:
            fail |= table[f"spr_ok[{i + 1}]"] < 0.5
    for ax, (name, text, ylabel) in zip(axes.flat, panels):
        for i in range(n):
            c = f"[{i + 1}]"
            if name == "margin":
                v = 1.0 + table["b_hat" + c] * table["kp" + c] - np.abs(table["a_hat" + c])
            else:
                v = table[name + c]
            _line(ax, t, v, color=f"C{i}", lw=1.0, label=f"channel {i + 1}")
        if name == "margin":
            ax.axhline(0.0, color="k", lw=0.8)
        if name in ("kp", "margin"):
            _shade_mask(ax, t, fail, "spr_ok false (any channel)", "C3")
        if name == "margin":
            text += f" (spr_ok false: {int(fail.sum())} samples)"
        _finish_panel(ax, t, meta, dt, text, ylabel)
    return _finish(fig, axes, meta, "estimates and the SPR condition", title)


def figure_gains(table: ResultTable, meta: dict, title: str = ""):
    """The adaptive gains ``k1``..``k4`` per channel."""
    t, n, dt = table["time"], _n(table), _dt(table)
    fig, axes = _figure(2, 2, height=2.8)
    texts = {"k1": "k1, on r(t) (eq. 18)", "k2": "k2, on r(t-1) (eq. 19)", "k3": "k3, on du(t-1) (eq. 20)",
             "k4": "k4, on f0_hat (eq. 21)"}
    for ax, (name, text) in zip(axes.flat, texts.items()):
        for i in range(n):
            _line(ax, t, table[f"{name}[{i + 1}]"], color=f"C{i}", lw=1.0, label=f"channel {i + 1}")
        _finish_panel(ax, t, meta, dt, f"adaptive gain {text}", f"{name} [-]")
    return _finish(fig, axes, meta, "adaptive gains", title)


def figure_modelling_error(table: ResultTable, meta: dict, title: str = ""):
    """Realised modelling error against the network's estimate, with a zoom column."""
    t, n = table["time"], _n(table)
    fig, axes = _figure(n, 2, width_ratios=(2.7, 1.3), sharex=False)
    for i in range(n):
        c = f"[{i + 1}]"
        y, u = table["y" + c], table["u" + c]
        a, b, f = table["a_hat" + c], table["b_hat" + c], table["f0_hat" + c]
        # row k >= 1: realised f0(k) = y(k) - a_hat(k) y(k-1) - b_hat(k) u(k-1); estimate f0_hat(k-1)
        realised = np.full(len(t), np.nan)
        realised[1:] = y[1:] - a[1:] * y[:-1] - b[1:] * u[:-1]
        estimate = np.full(len(t), np.nan)
        estimate[1:] = f[:-1]
        curves = ((realised, dict(color="0.45", lw=0.8, label="realised y - a_hat y(t-1) - b_hat u(t-1)")),
                  (estimate, dict(color="C3", lw=1.0, label="network estimate f0_hat (made one sample before)")))
        _zoomed_channel(axes[i], table, meta, i, curves,
                        f"channel {i + 1}: modelling error (eq. 26)", f"f0 {i + 1} [plant units]")
    return _finish(fig, axes, meta, "modelling error and its network estimate", title)


def save(fig, path: Path) -> Path:
    """Write ``fig`` to ``path`` atomically (format from the suffix, given explicitly) and close it."""
    path = Path(path)
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=DPI, format=path.suffix[1:])
    finally:
        _plt().close(fig)
    return path


def plot_run(result_csv, out, title: str = "", window=None, fmt: str = "png", meta: dict | None = None) -> list[Path]:
    """Draw the figures of one run from its ``result.csv``.

    Parameters
    ----------
    result_csv : path
        The run's result table.
    out : path
        Folder of the figures.
    title : str, optional
        Head of every title; default ``<scenario> - <controller> controller`` from the metadata.
    window : tuple, optional
        Evaluation window ``[first, end)`` rows; default the metadata's.
    fmt : str
        ``png``, ``svg`` or ``pdf``.
    meta : dict, optional
        Run metadata; default the ``metrics.json`` beside ``result_csv``.

    Returns
    -------
    list of Path
        The files written, in the order of the module docstring.
    """
    if fmt not in FORMATS:
        raise ValueError(f"format = {fmt!r}; allowed: {', '.join(FORMATS)}")
    table = ResultTable.from_csv(result_csv)
    meta = dict(read_meta(result_csv) if meta is None else meta)
    if window is not None:
        meta["window"] = list(window)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    makers = [("outputs", figure_outputs), ("error", figure_error), ("control", figure_control)]
    if all(f"{c}[1]" in table.names for c in ("a_hat", "b_hat", "kp", "k1", "f0_hat")):
        makers += [("estimates", figure_estimates), ("gains", figure_gains),
                   ("modelling_error", figure_modelling_error)]
    return [save(make(table, meta, title), out / f"{name}.{fmt}") for name, make in makers]
