"""Reference signals, as arrays of shape ``(samples, n)``.

Each generator is a pure function of its settings (random ones of their seed),
and its memory is O(``samples``) whatever the settings: a period, hold or rise
longer than the run costs nothing more (the value of sample ``k`` is computed
from ``k``, never from a pattern built out to the period's length).
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

__all__ = ["square", "paper_reference", "constant", "step", "sine", "random_steps", "from_csv", "MAX_CSV_BYTES"]

#: Largest CSV reference file read, in bytes (64 MiB: about 3 million rows of three numbers).
MAX_CSV_BYTES = 64 * 2 ** 20


def square(samples: int, high: float, low: float, period: int, start_high: bool = True) -> np.ndarray:
    """Alternates ``high`` / ``low`` every ``period`` samples."""
    k = np.arange(samples)
    first_half = (k // period) % 2 == 0
    return np.where(first_half == start_high, high, low).astype(float)


def paper_reference(samples: int) -> np.ndarray:
    """The ``paper`` scenario's reference (``docs/algorithm.md``, "The paper's experiment").

    ``r1`` alternates 1.0 / 0.5 every 100 samples, ``r2`` 0.8 / 0.4 every 150.
    """
    return np.stack([square(samples, 1.0, 0.5, 100), square(samples, 0.8, 0.4, 150)], axis=1)


def constant(samples: int, value: float) -> np.ndarray:
    """``value`` throughout."""
    return np.full(samples, float(value))


def step(samples: int, before: float, after: float, at: int) -> np.ndarray:
    """``before`` until sample ``at``, then ``after``."""
    return np.where(np.arange(samples) < at, before, after).astype(float)


def sine(samples: int, offset: float, amplitude: float, period: float, phase: float = 0.0) -> np.ndarray:
    """``offset + amplitude sin(2 pi k / period + phase)``."""
    k = np.arange(samples)
    return offset + amplitude * np.sin(2 * np.pi * k / period + phase)


def random_steps(samples: int, low: float, high: float, hold: int, seed: int) -> np.ndarray:
    """Uniform random levels in ``[low, high]``, each held ``hold`` samples (seeded)."""
    rng = np.random.default_rng(seed)
    levels = rng.uniform(low, high, size=-(-samples // hold))
    # level j covers samples [j hold, (j + 1) hold): index by k // hold, never repeat a level hold times
    return levels[np.arange(samples) // hold]


def ramp(samples: int, levels, rise: int, hold: int) -> np.ndarray:
    """Piecewise-linear ramps through ``levels``: from ``levels[0]`` each next level is
    reached linearly over ``rise`` samples and held for ``hold`` samples, cyclically
    (after the last level the ramp returns to the first)."""
    levels = [float(v) for v in levels]
    if len(levels) < 2 or rise < 1 or hold < 0:
        raise ValueError(f"ramp: levels = {levels!r} (at least 2), rise = {rise!r} (>= 1), "
                         f"hold = {hold!r} (>= 0)")
    # segment s (rise + hold samples) goes from levels[s mod m] to levels[s + 1 mod m]: sample k lies in
    # segment k // (rise + hold) at position p = k mod (rise + hold), on the rise (p + 1) / rise of the way
    # while p < rise, then at the next level
    lv = np.array(levels)
    k = np.arange(samples)
    seg, pos = np.divmod(k, rise + hold)
    cur, nxt = lv[seg % len(lv)], lv[(seg + 1) % len(lv)]
    return np.where(pos < rise, cur + (nxt - cur) * ((pos + 1) / rise), nxt)


def from_csv(path, column: str, samples: int) -> np.ndarray:
    """Column ``column`` of a CSV file with a header row; the last value is held past its end.

    The file is read only up to ``samples`` data rows, and only if it is a
    regular file of at most :data:`MAX_CSV_BYTES` bytes.  Blank lines are
    skipped.  Rows are numbered as lines of the file (the header is row 1).

    Raises
    ------
    ValueError
        One line naming the file and, where it applies, the row and column: an
        empty file, a header without data rows, a row with another number of
        cells than the header, a cell that is not a finite number, a file that
        is not UTF-8 text or too large.  No message repeats the file's content.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        if not path.is_file():
            raise ValueError(f"{path}: not a regular file; allowed: a CSV file")
        if size > MAX_CSV_BYTES:
            raise ValueError(f"{path}: {size} bytes; allowed: at most {MAX_CSV_BYTES} bytes (MAX_CSV_BYTES)")
        with path.open(newline="", encoding="utf-8") as fh:
            values = _read_column(path, csv.reader(fh), column, samples)
    except OSError as exc:
        raise ValueError(f"{path}: cannot be read ({exc.strerror or type(exc).__name__})") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not UTF-8 text; allowed: a CSV file") from None
    if len(values) < samples:
        values = np.concatenate([values, np.full(samples - len(values), values[-1])])
    return values[:samples]


def _read_column(path: Path, reader, column: str, samples: int) -> np.ndarray:
    where = f"{path}: column {column!r}"
    try:
        header = next((row for row in reader if row), None)
        if header is None:
            raise ValueError(f"{path}: empty file; allowed: a header row naming the columns, then one row "
                             f"of numbers per sample")
        names = [h.strip() for h in header]
        if column not in names:
            raise ValueError(f"{path}: the header (row {reader.line_num}) has {len(names)} column(s), none "
                             f"named {column!r} (names compare exactly)")
        j, width = names.index(column), len(names)
        values = np.empty(max(0, samples), dtype=float)
        count = 0
        for row in reader:
            if count >= samples:
                break
            if not row or (len(row) == 1 and not row[0].strip()):
                continue
            line = reader.line_num
            if len(row) != width:
                raise ValueError(f"{path}: row {line} has {len(row)} cell(s), the header {width}; allowed: "
                                 f"one cell per column")
            try:
                v = float(row[j])
            except ValueError:
                raise ValueError(f"{where} (column {j + 1}), row {line}: not a number") from None
            if not math.isfinite(v):
                raise ValueError(f"{where} (column {j + 1}), row {line}: not a finite number")
            values[count] = v
            count += 1
    except csv.Error:
        raise ValueError(f"{path}: row {reader.line_num}: not a CSV row (a NUL byte or an unclosed quote)") from None
    if count == 0:
        raise ValueError(f"{path}: no data rows after the header; allowed: one row of numbers per sample")
    return values[:count]
