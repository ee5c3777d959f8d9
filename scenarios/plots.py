"""Figures from result files: plotting reads results and never simulates.

``plot_run`` draws, as the paper's figures 4-6 do, the outputs against the
references, the estimates ``a_hat`` and ``b_hat``, the control inputs, and the
network's modelling-error estimate against the one realised, from a
``result.csv``.  The realised modelling error of sample ``k`` is
``y(k) - a_hat(k) y(k-1) - b_hat(k) u(k-1)``, the network's estimate of it was
made at ``k - 1`` (column ``f0_hat`` of row ``k - 1``).
"""
from __future__ import annotations

from pathlib import Path

from .loop import ResultTable

__all__ = ["plot_run", "plot_overlay"]


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _n(table: ResultTable) -> int:
    return table.channels("y").shape[1]


def _axes(rows: int, height: float = 2.6):
    """A figure of ``rows`` stacked axes sharing the time axis."""
    fig, axes = _plt().subplots(rows, 1, figsize=(10, height * rows), sharex=True, squeeze=False)
    return fig, list(axes[:, 0])


def _finish(fig, axes, title: str, path: Path) -> Path:
    """Legends, grid, time label and title; write the PNG and close the figure."""
    for ax in axes:
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path


def _window_shade(ax, table, window):
    if window:
        t = table["time"]
        first = t[min(window[0], len(t) - 1)]
        ax.axvspan(first, t[-1], color="0.93", zorder=0, label="evaluation window")


def plot_run(result_csv, out, title: str = "", window=None) -> list[Path]:
    """Write ``outputs.png``, ``estimates.png``, ``control.png`` and (when the
    result has the diagnostics) ``modelling_error.png`` into ``out``."""
    table = ResultTable.from_csv(result_csv)
    out = Path(out)
    t = table["time"]
    n = _n(table)
    files = []

    fig, axes = _axes(n)
    for i, ax in enumerate(axes):
        _window_shade(ax, table, window)
        ax.step(t, table[f"r[{i + 1}]"], where="post", color="k", lw=1.0, label=f"reference r{i + 1}")
        ax.plot(t, table[f"y[{i + 1}]"], color="C0", lw=1.0, label=f"output y{i + 1}")
        ax.set_ylabel(f"y{i + 1} (plant units)")
    files.append(_finish(fig, axes, f"{title}: outputs against reference (paper fig. 4)", out / "outputs.png"))

    fig, axes = _axes(1, 3.2)
    for i in range(n):
        axes[0].plot(t, table[f"u[{i + 1}]"], lw=0.9, label=f"u{i + 1}")
    axes[0].set_ylabel("control u (plant input units)")
    files.append(_finish(fig, axes, f"{title}: control inputs (paper fig. 6)", out / "control.png"))

    if "a_hat[1]" not in table.names:
        return files

    fig, axes = _axes(2)
    for i in range(n):
        axes[0].plot(t, table[f"a_hat[{i + 1}]"], lw=1.0, label=f"a_hat{i + 1}")
        axes[1].plot(t, table[f"b_hat[{i + 1}]"], lw=1.0, label=f"b_hat{i + 1}")
    axes[0].set_ylabel("a_hat (-)")
    axes[1].set_ylabel("b_hat (output/input units)")
    files.append(_finish(fig, axes, f"{title}: estimated parameters a and b (paper fig. 5)",
                         out / "estimates.png"))

    fig, axes = _axes(n)
    for i, ax in enumerate(axes):
        y, u = table[f"y[{i + 1}]"], table[f"u[{i + 1}]"]
        a, b, f = table[f"a_hat[{i + 1}]"], table[f"b_hat[{i + 1}]"], table[f"f0_hat[{i + 1}]"]
        realised = y[1:] - a[1:] * y[:-1] - b[1:] * u[:-1]
        ax.plot(t[1:], realised, color="0.4", lw=0.8, label="realised y - a_hat y(t-1) - b_hat u(t-1)")
        ax.plot(t[1:], f[:-1], color="C3", lw=0.8, label="network estimate f0_hat (made one sample before)")
        ax.set_ylabel(f"modelling error {i + 1}")
    files.append(_finish(fig, axes, f"{title}: modelling error and its network estimate",
                         out / "modelling_error.png"))
    return files


def plot_overlay(results: dict, out, title: str = "") -> Path:
    """Outputs of several runs (``{label: result.csv}``) over each other, one axis per channel."""
    tables = {k: ResultTable.from_csv(v) for k, v in results.items()}
    first = next(iter(tables.values()))
    fig, axes = _axes(_n(first))
    for i, ax in enumerate(axes):
        ax.step(first["time"], first[f"r[{i + 1}]"], where="post", color="k", lw=1.0, label="reference")
        for j, (label, tab) in enumerate(tables.items()):
            ax.plot(tab["time"], tab[f"y[{i + 1}]"], lw=0.9, color=f"C{j}", label=label)
        ax.set_ylabel(f"y{i + 1} (plant units)")
    return _finish(fig, axes, f"{title}: outputs of each controller", Path(out) / "compare_outputs.png")
