"""Tracking, control-effort and step-response metrics, measured against the one-step floor.

No causal controller can react to a change of ``r`` before the next sample, so
``e(t) = r(t) - r(t-1)`` is the floor of tracking; ``rms(e) / rms(r(t) - r(t-1))``
over a window is 1.0 at that limit (``docs/algorithm.md``, "Signals and timing").

Notation (per channel, rows ``t`` of a result table, evaluation window
``W = [first, end)``, bedding-in ``B = [0, first)``):

``e(t) = r(t) - y(t)``
    The tracking error (eq. 7).
``dr(t) = r(t) - r(t-1)``, ``dr(0) = 0``
    The one-step floor: the error of a loop that tracks perfectly one sample late.
``e1(t) = r(t-1) - y(t) = e(t) - dr(t)``, ``e1(0) = 0``
    The *lagged error*: the part of ``e(t)`` a causal controller could have
    removed (the error the causal adaptive law adapts on).  At ``t = 0`` the loop
    starts at rest, so the first reference value is a step like any other.
At the limits
    ``u(t) <= u_min + tol`` or ``u(t) >= u_max - tol`` with
    ``tol = 1e-9 max(1, |limit|)`` (the controller clips exactly to its limits).
A reference step
    A sample ``k`` with ``|dr(k)| >= MIN_STEP_SHARE (max r - min r)`` (over the
    window; smaller steps have too little signal for a percentage) whose new
    level holds for at least :data:`MIN_HOLD` samples.  Its *segment* runs from ``k`` to the
    next change of ``r`` (or the end of the window).  Continuously moving
    references (sines) have no steps: their step metrics are ``None``.
Overshoot of a step of size ``s`` to the level ``r_k``
    ``100 max(0, max_segment sign(s) (y - r_k)) / |s|``, percent of the step.
Settling time of a step
    The smallest ``j >= 0`` such that ``|y(k + i) - r_k| <= SETTLING_BAND |s|``
    for every ``i >= j`` in the segment, in samples (a loop that tracks one
    sample late settles in 1).  A step that has not settled by the end of its
    segment counts its segment length (a lower bound) and is counted in
    ``steps_unsettled``.
The supervisor (D25)
    With the controller's ``mode[i]`` and ``delay[i]`` recorded, the share of the samples
    in each mode, over the run and over the window, the changes of mode or delay and the
    delays used (:func:`supervisor_metrics`).
"""
from __future__ import annotations

import numpy as np

__all__ = ["floor_ratio", "channel_metrics", "table_metrics", "control_metrics", "step_metrics", "supervisor_metrics",
           "reference_steps", "at_limits", "longest_run", "plant_events", "SETTLING_BAND", "MIN_HOLD", "MIN_STEP_SHARE", "TRACKING_KEYS", "CONTROL_KEYS", "STEP_KEYS"]

#: Settling band, as a fraction of the step size.
SETTLING_BAND = 0.05
#: Samples a new reference level must hold to count as a step.
MIN_HOLD = 3
#: Smallest step counted, as a fraction of the reference's range over the window.
MIN_STEP_SHARE = 0.1

#: Keys of :func:`channel_metrics` computed from ``r`` and ``y`` alone.
TRACKING_KEYS = ("rms_error", "floor_rms", "ratio_to_floor", "iae", "max_abs_error",
                 "max_abs_lagged_error", "max_abs_error_bedding_in")
#: Keys of :func:`control_metrics` (added by :func:`channel_metrics` when ``u`` is given).
CONTROL_KEYS = ("rms_u", "rms_du", "share_at_limits", "longest_at_limits", "share_at_limits_run",
                "longest_at_limits_run")
#: Keys of :func:`step_metrics`.
STEP_KEYS = ("steps", "steps_unsettled", "overshoot_pct_median", "overshoot_pct_worst",
             "settling_samples_median", "settling_samples_worst")


def _window(n: int, window) -> tuple[int, int]:
    first, end = (0, n) if window is None else window
    end = n if end is None else min(end, n)
    if not 0 <= first < end:
        raise ValueError(f"window = {window!r} is empty for {n} samples")
    return first, end


def _columns(a) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    return a[:, None] if a.ndim == 1 else a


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


def at_limits(u: np.ndarray, u_min: float, u_max: float) -> np.ndarray:
    """Boolean mask of the samples of ``u`` at (or beyond) ``u_min`` or ``u_max``.

    The tolerance is ``1e-9 max(1, |limit|)`` on each side.
    """
    u = np.asarray(u, dtype=float)
    lo = u <= u_min + 1e-9 * max(1.0, abs(u_min))
    hi = u >= u_max - 1e-9 * max(1.0, abs(u_max))
    return lo | hi


def longest_run(mask: np.ndarray) -> int:
    """Length of the longest stretch of consecutive ``True`` in ``mask``."""
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        return 0
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return int(np.max(stops - starts))


def control_metrics(u: np.ndarray, window, u_min=None, u_max=None) -> dict:
    """Control-effort metrics of one channel.

    Parameters
    ----------
    u : ndarray, shape (samples,)
        The control signal.
    window : tuple
        Row range ``[first, end)`` of the evaluation window.
    u_min, u_max : float, optional
        The controller's output limits; without them the limit metrics are ``None``.

    Returns
    -------
    dict
        ``rms_u``: ``sqrt(mean(u^2))`` over the window; ``rms_du``: the same of
        ``u(t) - u(t-1)`` (control activity); ``share_at_limits`` and
        ``longest_at_limits``: fraction of the window's samples at the limits
        and its longest stretch there (samples); ``share_at_limits_run`` and
        ``longest_at_limits_run``: the same over the whole run.
    """
    u = np.asarray(u, dtype=float)
    first, end = _window(len(u), window)
    uw = u[first:end]
    du = np.diff(u, prepend=u[:1])[first:end]
    out = {"rms_u": float(np.sqrt(np.mean(uw ** 2))), "rms_du": float(np.sqrt(np.mean(du ** 2)))}
    if u_min is None or u_max is None:
        out.update(share_at_limits=None, longest_at_limits=None, share_at_limits_run=None,
                   longest_at_limits_run=None)
        return out
    mask = at_limits(u, float(u_min), float(u_max))
    out.update(share_at_limits=float(np.mean(mask[first:end])), longest_at_limits=longest_run(mask[first:end]),
               share_at_limits_run=float(np.mean(mask)), longest_at_limits_run=longest_run(mask))
    return out


def reference_steps(r: np.ndarray, first: int = 0, end: int | None = None) -> list[tuple[int, int]]:
    """The reference steps in ``[first, end)`` as ``(k, stop)``: the step sample and its segment's end.

    See the module docstring for what counts as a step.
    """
    r = np.asarray(r, dtype=float)
    end = len(r) if end is None else end
    dr = np.diff(r, prepend=r[:1])
    changes = np.flatnonzero(np.abs(dr[first:end]) > 1e-12 * np.maximum(1.0, np.abs(r[first:end]))) + first
    span = float(np.ptp(r[first:end])) if end > first else 0.0
    bounds = list(changes) + [end]
    return [(int(k), int(stop)) for k, stop in zip(bounds[:-1], bounds[1:])
            if stop - k >= MIN_HOLD and abs(dr[k]) >= MIN_STEP_SHARE * span]


def step_metrics(r: np.ndarray, y: np.ndarray, window) -> dict:
    """Overshoot and settling time of every reference step in ``window`` (one channel).

    Returns
    -------
    dict
        ``steps`` (count), ``steps_unsettled``, ``overshoot_pct_median`` and
        ``overshoot_pct_worst`` (percent of the step size),
        ``settling_samples_median`` and ``settling_samples_worst`` (samples to
        stay within :data:`SETTLING_BAND` of the step size); ``None`` for the
        four figures when the window has no step.
    """
    r = np.asarray(r, dtype=float)
    y = np.asarray(y, dtype=float)
    first, end = _window(len(r), window)
    overs, settle, unsettled = [], [], 0
    for k, stop in reference_steps(r, first, end):
        s = r[k] - r[k - 1]   # k >= 1: dr(0) = 0 is never a step
        level = r[k]
        seg = y[k:stop] - level
        # overshoot: the largest excursion beyond the new level, in the step's direction
        overs.append(100.0 * max(0.0, float(np.max(np.sign(s) * seg))) / abs(s))
        outside = np.flatnonzero(np.abs(seg) > SETTLING_BAND * abs(s))
        if len(outside) and outside[-1] == len(seg) - 1:
            unsettled += 1
            settle.append(len(seg))
        else:
            settle.append(int(outside[-1]) + 1 if len(outside) else 0)
    if not overs:
        return {"steps": 0, "steps_unsettled": 0, "overshoot_pct_median": None, "overshoot_pct_worst": None,
                "settling_samples_median": None, "settling_samples_worst": None}
    return {"steps": len(overs), "steps_unsettled": unsettled,
            "overshoot_pct_median": float(np.median(overs)), "overshoot_pct_worst": float(np.max(overs)),
            "settling_samples_median": float(np.median(settle)), "settling_samples_worst": float(np.max(settle))}


def _bedding_in_error(e: np.ndarray, e1: np.ndarray, stop: int) -> float:
    """``max |e1|`` over ``[k1, stop)``; ``k1`` ends the rise from rest (see :func:`channel_metrics`)."""
    if stop <= 1:
        return 0.0
    e0 = e[0]
    if e0 == 0.0:
        k1 = 1
    else:
        # the output reaches the reference: e changes sign or enters the settling band of e(0)
        reached = np.flatnonzero((np.sign(e[1:stop]) != np.sign(e0)) | (np.abs(e[1:stop]) <= SETTLING_BAND * abs(e0)))
        k1 = int(reached[0]) + 1 if len(reached) else 1
    return float(np.max(np.abs(e1[k1:stop])))


def channel_metrics(r: np.ndarray, y: np.ndarray, window=None, bedding_in: int | None = None,
                    u: np.ndarray | None = None, limits=None) -> list[dict]:
    """Per-channel metrics over a window; see the module docstring for the notation.

    Parameters
    ----------
    r, y : ndarray, shape (samples, n) or (samples,)
        References and outputs.
    window : tuple, optional
        Row range ``[first, end)`` of the evaluation window; the whole record when omitted.
    bedding_in : int, optional
        End of the bedding-in rows; the window's first row when omitted.
    u : ndarray, shape (samples, n) or (samples,), optional
        The control; adds the keys of :func:`control_metrics`.
    limits : tuple of two sequences, optional
        ``(u_min, u_max)`` per channel, for the limit metrics.

    Returns
    -------
    list of dict
        One flat dict of numbers (or ``None``) per channel:

        ``rms_error``
            ``sqrt(mean(e^2))`` over the window.
        ``floor_rms``
            ``sqrt(mean(dr^2))`` over the window.
        ``ratio_to_floor``
            ``rms_error / floor_rms``; ``inf`` for a reference that does not move.
        ``iae``
            ``sum |e|`` over the window (output units x samples).
        ``max_abs_error``
            ``max |e|`` over the window (includes the unavoidable one-step errors).
        ``max_abs_lagged_error``
            ``max |e1|`` over the window: the worst error the controller could have acted on.
        ``max_abs_error_bedding_in``
            ``max |e1|`` over the bedding-in rows ``[k1, bedding_in)``: the worst
            error while the controller learns, counted once the output has first
            reached the reference after the start from rest (``k1``: the first row
            where ``e`` changes sign or enters the settling band of ``e(0)``);
            before that the error is the start-up step ``r(0) - y(0)`` whatever
            the controller does.  From row 1 when it never reaches it; 0 without
            bedding-in rows.

        and the keys of :func:`step_metrics` (window) and, with ``u``, of
        :func:`control_metrics`.
    """
    r, y = _columns(r), _columns(y)
    first, end = _window(len(r), window)
    e = r - y
    dr = np.diff(r, axis=0, prepend=r[:1])
    # e1(t) = r(t-1) - y(t) = e(t) - dr(t): the loop starts at rest, e1(0) = 0
    e1 = np.zeros_like(e)
    e1[1:] = r[:-1] - y[1:]
    stop_b = first if bedding_in is None else min(bedding_in, len(r))
    if u is not None:
        u = _columns(u)
    out = []
    for i in range(r.shape[1]):
        ew = e[first:end, i]
        rms = float(np.sqrt(np.mean(ew ** 2)))
        floor = float(np.sqrt(np.mean(dr[first:end, i] ** 2)))
        m = {
            "rms_error": rms,
            "floor_rms": floor,
            "ratio_to_floor": rms / floor if floor > 0 else float("inf"),
            "iae": float(np.sum(np.abs(ew))),
            "max_abs_error": float(np.max(np.abs(ew))),
            "max_abs_lagged_error": float(np.max(np.abs(e1[first:end, i]))),
            "max_abs_error_bedding_in": _bedding_in_error(e[:, i], e1[:, i], stop_b),
        }
        m.update(step_metrics(r[:, i], y[:, i], (first, end)))
        if u is not None:
            lo, hi = (None, None) if limits is None else (limits[0][i], limits[1][i])
            m.update(control_metrics(u[:, i], (first, end), lo, hi))
        out.append(m)
    return out


def supervisor_metrics(mode: np.ndarray, delay: np.ndarray, window) -> dict:
    """The supervisor's record (D25) of one channel: the share of the samples in each mode (0 full
    adaptation, 1 the conservative law, 2 conservative for good) over the whole run and over the
    evaluation ``window``, the number of changes of mode or delay, and the delays used (in order)."""
    mode, delay = np.asarray(mode, dtype=float), np.asarray(delay, dtype=float)
    first, end = _window(len(mode), window)
    changes = int(np.count_nonzero((np.diff(mode) != 0) | (np.diff(delay) != 0))) if len(mode) > 1 else 0
    used = [int(d) for k, d in enumerate(delay) if k == 0 or d != delay[k - 1]]
    return {"mode_share": [float(np.mean(mode == m)) for m in (0, 1, 2)],
            "mode_share_window": [float(np.mean(mode[first:end] == m)) for m in (0, 1, 2)],
            "supervisor_changes": changes, "delays_used": used}


def table_metrics(table, window, limits=None, bedding_in: int | None = None) -> list[dict]:
    """:func:`channel_metrics` of a result table (``r[i]``, ``y[i]``, ``u[i]``), JSON-ready;
    with the controller's ``mode[i]`` and ``delay[i]`` recorded, :func:`supervisor_metrics` too.

    Non-finite numbers (the ratio of a reference that does not move) become ``None``.
    """
    u = table.channels("u") if "u[1]" in table.names else None
    ms = channel_metrics(table.channels("r"), table.channels("y"), window, bedding_in, u, limits)
    if "mode[1]" in table.names and "delay[1]" in table.names:
        for i, m in enumerate(ms):
            m.update(supervisor_metrics(table[f"mode[{i + 1}]"], table[f"delay[{i + 1}]"], window))
    return [{k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in m.items()} for m in ms]


def plant_events(plant_cls, params: dict | None = None) -> list[dict]:
    """The known events of a plant, from its class attribute ``EVENTS``.

    ``EVENTS`` is a sequence of ``(when, label)``: ``when`` is a sample number or
    the name of a field of the plant's parameters dataclass that holds one (so an
    override moves the event).  A plant without ``EVENTS`` has none.

    Returns
    -------
    list of dict
        ``{"sample": int, "label": str}``, sorted by sample.
    """
    events = getattr(plant_cls, "EVENTS", ()) or ()
    out = []
    for when, label in events:
        if isinstance(when, str):
            value = (params or {}).get(when)
            if value is None:
                value = getattr(plant_cls.Params(), when)
            when = value
        out.append({"sample": int(round(float(when))), "label": str(label)})
    return sorted(out, key=lambda ev: ev["sample"])
