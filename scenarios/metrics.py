"""Tracking metrics, measured against the one-step floor.

No causal controller can react to a change of ``r`` before the next sample, so
``e(t) = r(t) - r(t-1)`` is the floor of tracking; ``rms(e) / rms(r(t) - r(t-1))``
over a window is 1.0 at that limit (``docs/algorithm.md``, "Signals and timing").
"""
from __future__ import annotations

import numpy as np

__all__ = ["floor_ratio", "channel_metrics"]


def _window(n: int, window) -> tuple[int, int]:
    first, end = (0, n) if window is None else window
    end = n if end is None else min(end, n)
    if not 0 <= first < end:
        raise ValueError(f"window = {window!r} is empty for {n} samples")
    return first, end


def floor_ratio(r: np.ndarray, y: np.ndarray, window=None) -> np.ndarray:
    """``rms(r - y) / rms(r(t) - r(t-1))`` per channel over ``window = (first, end)``.

    Parameters
    ----------
    r, y : ndarray, shape (samples, n) or (samples,)
    window : tuple, optional
        Row range ``[first, end)``; the whole record when omitted.

    Returns
    -------
    ndarray, shape (n,)
        The ratio; ``inf`` where the reference does not move in the window.
    """
    m = channel_metrics(r, y, window)
    return np.array([c["ratio_to_floor"] for c in m], dtype=float)


def channel_metrics(r: np.ndarray, y: np.ndarray, window=None,
                    bedding_in: int | None = None) -> list[dict]:
    """Per-channel metrics over a window.

    Returns a list of dicts with ``rms_error``, ``floor_rms``, ``ratio_to_floor``
    (``inf`` for a reference that does not move), ``iae`` (sum of ``|e|`` over the
    window) and ``max_abs_error_bedding_in`` (``max |e|`` before the window, or
    over the first ``bedding_in`` rows).
    """
    r = np.asarray(r, dtype=float)
    y = np.asarray(y, dtype=float)
    if r.ndim == 1:
        r, y = r[:, None], y[:, None]
    first, end = _window(len(r), window)
    e = r - y
    dr = np.diff(r, axis=0, prepend=r[:1])
    out = []
    stop_b = first if bedding_in is None else min(bedding_in, len(r))
    for i in range(r.shape[1]):
        ew = e[first:end, i]
        rms = float(np.sqrt(np.mean(ew ** 2)))
        floor = float(np.sqrt(np.mean(dr[first:end, i] ** 2)))
        ratio = rms / floor if floor > 0 else float("inf")
        bed = e[:stop_b, i]
        out.append({
            "rms_error": rms,
            "floor_rms": floor,
            "ratio_to_floor": ratio,
            "iae": float(np.sum(np.abs(ew))),
            "max_abs_error_bedding_in": float(np.max(np.abs(bed))) if len(bed) else 0.0,
        })
    return out
