"""Reference signals, as arrays of shape ``(samples, n)``.

Each generator is a pure function of its settings (random ones of their seed).
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

__all__ = ["square", "paper_reference", "constant", "step", "sine", "random_steps", "from_csv"]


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
    return np.repeat(levels, hold)[:samples]


def from_csv(path, column: str, samples: int) -> np.ndarray:
    """Column ``column`` of a CSV file with a header row; the last value is held past its end."""
    with Path(path).open(newline="") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    if column not in header:
        raise ValueError(f"{path}: no column {column!r}; it has {', '.join(header)}")
    j = header.index(column)
    values = np.array([float(r[j]) for r in rows[1:]], dtype=float)
    if len(values) == 0 or not np.isfinite(values).all():
        raise ValueError(f"{path}: column {column!r} must hold finite numbers")
    if len(values) < samples:
        values = np.concatenate([values, np.full(samples - len(values), values[-1])])
    return values[:samples]
