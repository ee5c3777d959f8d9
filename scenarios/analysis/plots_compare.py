"""Figures of ``hyperstable compare``, from its files: ``compare.json`` and each controller's ``result.csv``.

``compare_ratio``
    A bar chart of ``rms(e) / floor`` per controller and channel (worst over the
    seeds), the one-step floor at 1.0 drawn, diverged runs marked.
``compare_outputs``
    Small multiples: one row of panels per controller (one panel per channel),
    reference and output over a chosen span of samples, the axes of a channel
    shared, so the controllers compare at a glance instead of hiding under each
    other.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..cosim.loop import ResultTable
from .plots import FORMATS, WIDTH, _plt, save

__all__ = ["figure_ratio", "figure_small_multiples", "plot_compare", "default_span"]


def figure_ratio(summary: dict, title: str = ""):
    """Grouped bars: channels on the axis, one bar per controller.

    Parameters
    ----------
    summary : dict
        ``{controller: [ratio per channel] or None}`` (None: diverged), as in ``compare.json``.
    """
    plt = _plt()
    variants = list(summary)
    n = max((len(v) for v in summary.values() if v), default=1)
    fig, ax = plt.subplots(figsize=(WIDTH * 0.8, 4.2), layout="constrained")
    width = 0.8 / max(len(variants), 1)
    finite = [x for v in summary.values() if v for x in v if x is not None and np.isfinite(x)]
    top = max(finite + [1.0]) * 1.15
    x = np.arange(n)
    for j, variant in enumerate(variants):
        pos = x - 0.4 + width * (j + 0.5)
        values = summary[variant]
        if values is None:
            ax.bar(pos, [top] * n, width, color="none", edgecolor=f"C{j}", hatch="//", label=f"{variant} (diverged)")
            continue
        heights = [np.nan if v is None else v for v in values]
        bars = ax.bar(pos, heights, width, color=f"C{j}", label=variant)
        ax.bar_label(bars, labels=["n/a" if v is None else f"{v:.2f}" for v in values], fontsize=8, padding=2)
    ax.axhline(1.0, color="k", ls="--", lw=1.0, label="one-step floor (1.0)")
    ax.set_xticks(x, [f"channel {i + 1}" for i in range(n)])
    ax.set_ylim(0, top)
    ax.set_ylabel("rms(e) / rms(r(t) - r(t-1))  [-]")
    ax.grid(axis="y", alpha=0.3)
    ax.set_title("ratio to the one-step floor per controller and channel (lower is better, 1.0 is the limit)",
                 fontsize=10, loc="left")
    fig.legend(loc="outside right upper", fontsize=9, frameon=False)
    fig.suptitle(title or "compare", fontsize=11)
    return fig


def default_span(table: ResultTable, window) -> tuple[int, int]:
    """The first 300 samples of the evaluation window (fewer when it is shorter)."""
    first, end = window
    end = min(end, len(table))
    return first, min(end, first + 300)


def figure_small_multiples(results: dict, span, title: str = ""):
    """One row per controller, one column per channel, reference and output over ``span`` rows.

    Parameters
    ----------
    results : dict
        ``{controller: result.csv path}``.
    span : tuple
        Rows ``[first, end)`` shown.
    """
    plt = _plt()
    tables = {k: ResultTable.from_csv(v) for k, v in results.items()}
    n = next(iter(tables.values())).channels("y").shape[1]
    rows = len(tables)
    fig, axes = plt.subplots(rows, n, figsize=(WIDTH, 1.2 + 1.9 * rows), squeeze=False, sharex=True,
                             sharey="col", layout="constrained")
    first, end = span
    for j, (label, tab) in enumerate(tables.items()):
        stop = min(end, len(tab))
        sl = slice(first, stop)
        t = tab["time"]
        for i in range(n):
            ax = axes[j, i]
            if stop <= first:
                ax.text(0.5, 0.5, "no samples in this span (run diverged earlier)", ha="center",
                        transform=ax.transAxes)
            else:
                ax.step(t[sl], tab[f"r[{i + 1}]"][sl], where="post", color="k", lw=1.0, label="reference r")
                ax.plot(t[sl], tab[f"y[{i + 1}]"][sl], color=f"C{j}", lw=1.2, label="output y")
            ax.set_title(f"{label}, channel {i + 1}", fontsize=10, loc="left")
            ax.grid(alpha=0.3)
            if i == 0:
                ax.set_ylabel("y [plant units]")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles[:1] + [plt.Line2D([], [], color="0.3", lw=1.2)], ["reference r", "output y"],
               loc="outside lower center", ncol=2, fontsize=9, frameon=False)
    fig.suptitle(f"{title or 'compare'}: outputs of each controller, samples {first}..{end - 1}", fontsize=11)
    return fig


def plot_compare(folder, span=None, fmt: str = "png", title: str = "", out=None) -> list[Path]:
    """Draw ``compare_ratio`` and ``compare_outputs`` from a compare folder's files.

    Parameters
    ----------
    folder : path
        Holds ``compare.json`` and ``<controller>/result.csv``.
    span : tuple, optional
        Rows ``[first, end)`` of the small multiples; default :func:`default_span`.
    fmt : str
        ``png``, ``svg`` or ``pdf``.
    out : path, optional
        Folder of the figures (default ``folder``; a staging folder for ``hyperstable plot``).
    """
    if fmt not in FORMATS:
        raise ValueError(f"format = {fmt!r}; allowed: {', '.join(FORMATS)}")
    folder = Path(folder)
    data = json.loads((folder / "compare.json").read_text())
    title = title or f"{data['scenario']}, worst over {data['seeds']} seed(s)"
    results = {v: folder / v / "result.csv" for v in data["ratio_to_floor"] if (folder / v / "result.csv").is_file()}
    out = folder if out is None else Path(out)
    files = [save(figure_ratio(data["ratio_to_floor"], title), out / f"compare_ratio.{fmt}")]
    if results:
        first_table = ResultTable.from_csv(next(iter(results.values())))
        window = data.get("window") or (len(first_table) // 2, len(first_table))
        span = default_span(first_table, window) if span is None else span
        files.append(save(figure_small_multiples(results, span, title), out / f"compare_outputs.{fmt}"))
    return files
