"""The results of a sweep: one Parquet row file per run, ``runs.parquet``, the summary.

Layout of a results folder ``DIR``:

``DIR/rows/<run_id>.parquet``
    One file per finished run, written atomically (a temporary file renamed
    over it, :mod:`scenarios.cosim.files`).  These files are the record: a sweep started again on
    ``DIR`` runs exactly the ids of its runs that have no row file, so deleting
    row files (the ``run_id`` column names them) redoes those runs.
``DIR/runs.parquet``
    Every row of the sweep's runs, rebuilt from the row files (atomically) as
    runs finish; editing it changes nothing, it is rewritten.
``DIR/summary.csv``
    Worst and median ``worst_ratio_to_floor`` per scenario and controller.

Plotting (:func:`plot_sweep`) reads ``runs.parquet`` and never simulates.
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from ..cosim.files import atomic_path, atomic_write

__all__ = ["RowStore", "row_from_metrics", "failed_row", "summarize", "write_summary",
           "format_summary", "plot_sweep", "STATUSES", "GRID_METADATA_KEY"]

STATUSES = ("ok", "diverged", "failed")
#: Schema metadata key of ``runs.parquet`` listing the swept columns (JSON).
GRID_METADATA_KEY = b"hyperstable.grid_columns"
_FIRST = ("run_id", "scenario", "controller", "seed", "samples", "backend")
_AFTER_GRID = ("status", "message", "wall_s", "worker", "worst_ratio_to_floor")


def _cell(value):
    """A grid value as a Parquet cell: scalars as they are, arrays as JSON text."""
    return json.dumps(value) if isinstance(value, (list, tuple, dict)) else value


def row_from_metrics(key_columns: dict, metrics: dict, wall_s: float, worker: str = "") -> dict:
    """The row of a finished run from its ``metrics.json`` content.

    ``status`` is ``diverged`` when the run diverged, else ``ok``; every
    per-channel metric ``m`` of channel ``i`` becomes the column ``m_i``
    (``ratio_to_floor_1``, ...), and ``worst_ratio_to_floor`` is their largest
    ratio (None when a channel has no ratio: a reference that does not move).
    """
    row = {k: _cell(v) for k, v in key_columns.items()}
    diverged = bool(metrics["diverged"])
    row.update(status="diverged" if diverged else "ok", message=metrics.get("message", ""),
               wall_s=float(wall_s), worker=worker, worst_ratio_to_floor=None)
    ratios = []
    for i, ch in enumerate(metrics.get("channels", []), start=1):
        for name, value in ch.items():   # numbers as they are (ints stay ints), anything else as JSON
            plain = value is None or (isinstance(value, (int, float)) and not isinstance(value, bool))
            row[f"{name}_{i}"] = value if plain else json.dumps(value)
        ratios.append(ch.get("ratio_to_floor"))
    if ratios and not diverged and all(r is not None for r in ratios):
        row["worst_ratio_to_floor"] = float(max(ratios))
    return row


def failed_row(key_columns: dict, message: str, wall_s: float = 0.0, worker: str = "") -> dict:
    """The row of a run that raised, timed out or lost its workers."""
    row = {k: _cell(v) for k, v in key_columns.items()}
    row.update(status="failed", message=message, wall_s=float(wall_s), worker=worker,
               worst_ratio_to_floor=None)
    return row


def _columns(rows: list[dict], grid_columns: list[str]) -> list[str]:
    first = list(_FIRST) + list(grid_columns) + list(_AFTER_GRID)
    extra = dict.fromkeys(k for r in rows for k in r if k not in first)   # metrics as metrics.json orders them
    return first + list(extra)


class RowStore:
    """The row files and ``runs.parquet`` of one results folder."""

    def __init__(self, out):
        self.out = Path(out)
        self.rows_dir = self.out / "rows"
        self.rows_dir.mkdir(parents=True, exist_ok=True)
        self.runs_path = self.out / "runs.parquet"

    def row_path(self, run_id: str) -> Path:
        return self.rows_dir / f"{run_id}.parquet"

    def write(self, row: dict) -> Path:
        """Write one run's row file atomically."""
        import pyarrow as pa
        import pyarrow.parquet as pq
        target = self.row_path(row["run_id"])
        with atomic_path(target) as tmp:
            pq.write_table(pa.Table.from_pylist([row]), tmp)
        return target

    def load(self, run_ids) -> dict:
        """``{run_id: row}`` of the given ids that have a readable row file."""
        import pyarrow.parquet as pq
        out = {}
        for rid in run_ids:
            path = self.row_path(rid)
            if path.exists():
                try:
                    out[rid] = pq.read_table(path).to_pylist()[0]
                except (OSError, IndexError, ValueError):
                    continue   # unreadable (e.g. a full disk): the run counts as missing
        return out

    def rebuild(self, rows: list[dict], grid_columns: list[str]) -> Path:
        """Write ``runs.parquet`` from ``rows`` (atomically); the swept columns go into its metadata."""
        import pyarrow as pa
        import pyarrow.parquet as pq
        cols = _columns(rows, grid_columns)
        data = {c: [r.get(c) for r in rows] for c in cols}
        schema = None
        if not rows:
            schema = pa.schema([(c, pa.string()) for c in cols])
        table = pa.Table.from_pydict(data, schema=schema)
        table = table.replace_schema_metadata({GRID_METADATA_KEY: json.dumps(list(grid_columns)).encode()})
        with atomic_path(self.runs_path) as tmp:
            pq.write_table(table, tmp)
        return self.runs_path


# --------------------------------------------------------------------- summary
def summarize(rows: list[dict]) -> list[dict]:
    """Per scenario and controller: counts, worst and median ``worst_ratio_to_floor``.

    ``worst_ratio_to_floor`` is ``inf`` when any run diverged, ``nan`` when no
    ok run has a ratio (references that do not move); failed runs are counted
    and left out of the ratios.
    """
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["scenario"], r["controller"]), []).append(r)
    out = []
    for (scenario, controller), rs in groups.items():
        counts = {s: sum(r["status"] == s for r in rs) for s in STATUSES}
        ratios = [r["worst_ratio_to_floor"] for r in rs
                  if r["status"] == "ok" and r["worst_ratio_to_floor"] is not None]
        worst = math.inf if counts["diverged"] else (max(ratios) if ratios else math.nan)
        median = float(np.median(ratios)) if ratios else math.nan
        out.append({"scenario": scenario, "controller": controller, "runs": len(rs), **counts,
                    "worst_ratio_to_floor": worst, "median_ratio_to_floor": median})
    return out


def write_summary(summary: list[dict], out) -> Path:
    """``summary.csv`` (``inf``: a run diverged; ``nan``: no ratio)."""
    path = Path(out) / "summary.csv"
    fields = ["scenario", "controller", "runs", *STATUSES, "worst_ratio_to_floor", "median_ratio_to_floor"]
    with atomic_write(path, newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        for s in summary:
            w.writerow({k: (repr(s[k]) if isinstance(s[k], float) else s[k]) for k in fields})
    return path


def _ratio_text(v: float) -> str:
    return "diverged" if math.isinf(v) else ("n/a" if math.isnan(v) else f"{v:.3f}")


def format_summary(summary: list[dict]) -> str:
    """The summary as a fixed-width table."""
    lines = [f"{'scenario':>16}  {'controller':>10}  {'runs':>5}  {'ok':>5}  {'div':>4}  {'fail':>4}  "
             f"{'worst':>9}  {'median':>9}"]
    for s in summary:
        lines.append(f"{s['scenario']:>16}  {s['controller']:>10}  {s['runs']:>5}  {s['ok']:>5}  "
                     f"{s['diverged']:>4}  {s['failed']:>4}  {_ratio_text(s['worst_ratio_to_floor']):>9}  "
                     f"{_ratio_text(s['median_ratio_to_floor']):>9}")
    return "\n".join(lines)


# --------------------------------------------------------------------- figures
def _save(fig, path: Path) -> None:
    import matplotlib.pyplot as plt
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=100, format=path.suffix[1:])
    finally:
        plt.close(fig)


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def plot_sweep(runs_path, out) -> list[Path]:
    """Figures of a sweep from its ``runs.parquet``.

    ``ratio_box.png``: a box plot of ``worst_ratio_to_floor`` per scenario and
    controller (ok runs; the number of diverged and failed runs under each
    box).  ``ratio_vs_<setting>.png`` for every swept setting with more than
    one value: the ratio of every run against the setting, the median per
    controller joined by a line.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pyarrow.parquet as pq

    table = pq.read_table(runs_path)
    meta = table.schema.metadata or {}
    grid_columns = json.loads(meta.get(GRID_METADATA_KEY, b"[]"))
    rows = table.to_pylist()
    out = Path(out)
    if not rows:
        return []
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    files = []

    def grid_axes(title):
        fig, axes = plt.subplots(1, len(scenarios), figsize=(4.2 * len(scenarios), 3.8), squeeze=False)
        fig.suptitle(title)
        return fig, axes[0]

    fig, axes = grid_axes("worst rms(e)/floor per run (ok runs)")
    for ax, sc in zip(axes, scenarios):
        data, labels = [], []
        for c in controllers:
            rs = [r for r in rows if r["scenario"] == sc and r["controller"] == c]
            vals = [r["worst_ratio_to_floor"] for r in rs if r["status"] == "ok" and r["worst_ratio_to_floor"] is not None]
            bad = {s: sum(r["status"] == s for r in rs) for s in ("diverged", "failed")}
            note = ", ".join(f"{n} {s}" for s, n in bad.items() if n)
            data.append(vals if vals else [np.nan])
            labels.append(c + (f"\n({note})" if note else ""))
        ax.boxplot(data, showfliers=True)
        ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=8)
        ax.set_title(sc)
        ax.axhline(1.0, color="grey", lw=0.8, ls=":")
        ax.set_ylabel("worst ratio to floor")
    fig.tight_layout()
    files.append(out / "ratio_box.png")
    _save(fig, files[-1])

    for col in grid_columns:
        values = list(dict.fromkeys(r.get(col) for r in rows))
        if len(values) < 2:
            continue
        numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
        order = sorted(values) if numeric else values
        pos = {v: (v if numeric else i) for i, v in enumerate(order)}
        fig, axes = grid_axes(f"worst rms(e)/floor against {col}")
        for ax, sc in zip(axes, scenarios):
            for c in controllers:
                rs = [r for r in rows if r["scenario"] == sc and r["controller"] == c
                      and r["status"] == "ok" and r["worst_ratio_to_floor"] is not None]
                if not rs:
                    continue
                pts = ax.plot([pos[r[col]] for r in rs], [r["worst_ratio_to_floor"] for r in rs], ".", alpha=0.5)
                med = [(pos[v], float(np.median([r["worst_ratio_to_floor"] for r in rs if r[col] == v])))
                       for v in order if any(r[col] == v for r in rs)]
                ax.plot(*zip(*med), "-", color=pts[0].get_color(), label=c)
            if not numeric:
                ax.set_xticks(range(len(order)), [str(v) for v in order], fontsize=8)
            ax.set_title(sc)
            ax.set_xlabel(col)
            ax.set_ylabel("worst ratio to floor")
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=8)
        fig.tight_layout()
        files.append(out / f"ratio_vs_{_safe(col)}.png")
        _save(fig, files[-1])
    return files
