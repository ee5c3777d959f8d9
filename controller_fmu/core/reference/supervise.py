"""The supervisor (``docs/algorithm.md`` D25), after step 8: the delay bank, the evidence that
the plant is outside the model, the conservative law and the transitions between the modes.

Per channel; the bank's arrays are ``theta`` ``(K, n, 3)`` (``[a, b, c]`` of the model of delay
``k = 1 .. K``), ``P`` ``(K, n, 3, 3)`` and ``J`` ``(K, n)``, ``K = max(input_delay, delay_max)``.
"""
from __future__ import annotations

import numpy as np

from ..settings import CONSTANTS
from .estimate import rls_correct

__all__ = ["FULL", "CONSERVATIVE", "OUTSIDE", "BANK_FORGETTING", "BANK_P0", "BANK_P_MAX", "BANK_FILTER",
           "BANK_LEAD", "BANK_LEAD_SAMPLES", "SETTLE", "DWELL", "FLIP_POLE", "FLIP_ON", "FLIP_MIN",
           "FLIP_WINDOW", "AT_LIMIT", "STEP_LIKE", "flip_recent", "DELAY_RATIO",
           "KI_MIN", "KI_MAX", "A_CAP", "BANK_SIZE", "bank_reset", "bank_update", "bank_select", "flipped", "conservative_gain",
           "conservative_law", "failed", "with_failed", "check_state", "change_message", "stands_out", "DELAY_NEAR",
           "DELAY_FAR", "EXCITE"]

# The constants are declared once, in settings.toml ([[constant]]), shared with the C step.
_K = CONSTANTS
#: The modes: full adaptation, the conservative integral law, the conservative law for good.
FULL, CONSERVATIVE, OUTSIDE = _K["SUP_FULL"], _K["SUP_CONSERVATIVE"], _K["SUP_OUTSIDE"]

#: The bank's models: forgetting, initial covariance, trace cap, the pole of the filter of the
#: squared a-priori error, and the lead (a ratio of filtered errors) a better delay must hold for
#: ``BANK_LEAD_SAMPLES`` consecutive samples before the bank selects it.
BANK_FORGETTING, BANK_P0, BANK_P_MAX, BANK_FILTER = (_K["BANK_FORGETTING"], _K["BANK_P0"], _K["BANK_P_MAX"],
                                                     _K["BANK_FILTER"])
BANK_LEAD, BANK_LEAD_SAMPLES = _K["BANK_LEAD"], _K["BANK_LEAD_SAMPLES"]
#: The evidence: the bank's selection unchanged for ``SETTLE`` samples before it is acted on; a
#: delay switch when its model's filtered error is below ``DELAY_RATIO`` times that of the delay
#: in use; the flip share filtered with pole ``FLIP_POLE``, the limit cycle when it reaches
#: ``FLIP_ON`` at least ``FLIP_MIN`` samples after the last change; the conservative law kept at
#: least ``DWELL`` samples.
SETTLE, DELAY_RATIO, FLIP_POLE, FLIP_ON, FLIP_MIN, DWELL = (_K["SETTLE"], _K["DELAY_RATIO"], _K["FLIP_POLE"],
                                                           _K["FLIP_ON"], _K["FLIP_MIN"], _K["DWELL"])
#: A flip: ``u`` reached both limits within the last ``FLIP_WINDOW`` samples (:func:`flipped`).
FLIP_WINDOW = _K["FLIP_WINDOW"]
#: ``u`` within ``AT_LIMIT (u_max - u_min)`` of a limit is at it (a law that steers ``u`` onto a
#: limit lands there to rounding, which the reference, the core and the C step do not share).
AT_LIMIT = _K["AT_LIMIT"]
#: A reversal the set-point made is excused only while D19's smoothness is below ``STEP_LIKE``.
STEP_LIKE = _K["STEP_LIKE"]
#: A delay the bank selects stands out (:func:`stands_out`): its neighbours' ``J`` at least
#: ``1 / DELAY_NEAR`` times its own, every other model's at least ``1 / DELAY_FAR`` times.
DELAY_NEAR, DELAY_FAR = _K["DELAY_NEAR"], _K["DELAY_FAR"]
#: ... and the loop is excited: the filtered ``(du / (u_max - u_min))^2`` (pole ``BANK_FILTER``) at
#: least ``EXCITE`` (on a constant set-point every model fits alike and their ratios are noise).
EXCITE = _K["EXCITE"]
#: The conservative law's gain bounds and the cap of the bank's ``a`` in the gain's rule.
KI_MIN, KI_MAX, A_CAP = _K["KI_MIN"], _K["KI_MAX"], _K["A_CAP"]
#: Models a channel's bank holds (the range of ``delay_max`` and ``input_delay``).
BANK_SIZE = _K["BANK_SIZE"]


def bank_reset(K: int, n: int) -> tuple:
    """The bank at reset: every model ``a = 0, b = 1, c = 0``, ``P = BANK_P0 I``, ``J = 1``."""
    theta = np.zeros((K, n, 3))
    theta[..., 1] = 1.0
    P = np.broadcast_to(BANK_P0 * np.eye(3), (K, n, 3, 3)).copy()
    return theta, P, np.ones((K, n))


def bank_update(theta: np.ndarray, P: np.ndarray, J: np.ndarray, y: np.ndarray, y1: np.ndarray,
                u_hist: np.ndarray) -> tuple:
    """One sample of the bank: for each ``k`` the a-priori error ``err = y - theta_k' x_k`` on
    ``x_k = [y(t-1), u(t-k), 1]`` (``u_hist[j] = u(t-1-j)``), one RLS correction (forgetting
    ``BANK_FORGETTING``), the trace of ``P`` capped at ``BANK_P_MAX`` by scaling, and
    ``J_k = BANK_FILTER J_k + (1 - BANK_FILTER) err^2``.

    Returns
    -------
    theta, P, J : ndarray
        New arrays.
    """
    K = theta.shape[0]
    x = np.stack([np.broadcast_to(y1, u_hist[:K].shape), u_hist[:K], np.ones_like(u_hist[:K])], axis=-1)
    err = y - (x * theta).sum(-1)
    theta, P = rls_correct(theta, P, x, err, BANK_FORGETTING)
    tr = np.trace(P, axis1=-2, axis2=-1)
    P = np.where((tr > BANK_P_MAX)[..., None, None], P * (BANK_P_MAX / tr)[..., None, None], P)
    return theta, P, BANK_FILTER * J + (1.0 - BANK_FILTER) * err * err


def bank_select(J: np.ndarray, sel: np.ndarray, lead: np.ndarray, held: np.ndarray) -> tuple:
    """The bank's selection with hysteresis: the delay of least ``J`` (the smallest of equals)
    replaces the selected one when its ``J`` has been below ``BANK_LEAD`` times the selected one's
    for ``BANK_LEAD_SAMPLES`` consecutive samples; ``held`` counts the samples since the selection
    last changed.

    Returns
    -------
    sel, lead, held : ndarray
    """
    n = J.shape[1]
    best = np.argmin(J, axis=0) + 1
    j_sel = J[sel.astype(int) - 1, np.arange(n)]
    ahead = (best != sel) & (J[best - 1, np.arange(n)] < BANK_LEAD * j_sel)
    lead = np.where(ahead, lead + 1.0, 0.0)
    change = lead >= BANK_LEAD_SAMPLES
    return (np.where(change, best.astype(float), sel), np.where(change, 0.0, lead),
            np.where(change, 0.0, held + 1.0))


def flipped(flo: np.ndarray, fhi: np.ndarray, rlo: np.ndarray, rhi: np.ndarray, r: np.ndarray, e: np.ndarray,
            excuse: float, c: np.ndarray) -> np.ndarray:
    """The evidence of the limit cycle, one sample: ``u`` reached both limits within the last
    ``FLIP_WINDOW`` samples (both countdowns of :func:`flip_recent` above 0), and the set-point
    did not make the reversal.  It made it when it steps (D19's smoothness ``c`` below
    ``STEP_LIKE``) and, with ``s`` the side reached last (+1 ``u_max``), has moved towards ``s``
    since ``u`` was at the other limit (``rlo``, ``rhi``) by more than ``excuse |e|`` (D24's
    test, ``reversal_excuse``; ``inf``: never excused).  On a sine or a ramp nothing is excused:
    within one swing of a smooth set-point a limit cycle reverses many times, each towards where
    the set-point is going.  Legitimate saturation is one-sided, or follows the steps of the
    set-point, and does not keep a filtered share of these samples high."""
    side = np.where(fhi > flo, 1.0, -1.0)
    moved = side * (r - np.where(side > 0.0, rlo, rhi))
    with np.errstate(invalid="ignore"):      # inf * 0 is nan: not excused
        excused = (c < STEP_LIKE) & (moved > excuse * np.abs(e))
    return (flo > 0.0) & (fhi > 0.0) & ~excused


def flip_recent(u: np.ndarray, flo: np.ndarray, fhi: np.ndarray, rlo: np.ndarray, rhi: np.ndarray, r: np.ndarray,
                u_min: np.ndarray, u_max: np.ndarray) -> tuple:
    """The countdowns of the limits last reached, one sample on: ``FLIP_WINDOW`` where ``u`` is
    at that limit (within ``AT_LIMIT`` of the range), else one less (down to 0); and the
    set-point ``r`` kept where ``u`` is at a limit (``rlo``, ``rhi``).

    Returns
    -------
    flo, fhi, rlo, rhi : ndarray
    """
    def on(c, at):
        return np.where(at, float(FLIP_WINDOW), np.maximum(c - 1.0, 0.0))
    band = AT_LIMIT * (u_max - u_min)
    at_lo, at_hi = u <= u_min + band, u >= u_max - band
    return on(flo, at_lo), on(fhi, at_hi), np.where(at_lo, r, rlo), np.where(at_hi, r, rhi)


def conservative_gain(a: np.ndarray, b: np.ndarray, k: np.ndarray, sign_b: np.ndarray) -> np.ndarray:
    """The integral gain from the bank's selected model ``y(t) = a y(t-1) + b u(t-k) + c``:
    ``ki = 1 / (g (T + 2 k))``, ``g = sign_b b / (1 - a)`` the static gain, ``T = 1 / (1 - a)``
    the time constant (``a`` capped at ``A_CAP``), within ``[KI_MIN, KI_MAX]``; ``KI_MIN`` where
    ``g <= 0`` (SIMC's rule read for an integral law, closed-loop time constant = the delay)."""
    a = np.minimum(a, A_CAP)
    g = sign_b * b / (1.0 - a)
    with np.errstate(divide="ignore", invalid="ignore"):
        ki = np.clip(1.0 / (g * (1.0 / (1.0 - a) + 2.0 * k)), KI_MIN, KI_MAX)
    return np.where(g > 0.0, ki, KI_MIN)


def conservative_law(u1: np.ndarray, ki: np.ndarray, sign_b: np.ndarray, e: np.ndarray, u_min: np.ndarray,
                     u_max: np.ndarray) -> np.ndarray:
    """The conservative mode's law ``u(t) = sat(u(t-1) + ki sign_b e(t))``: a velocity-form
    integral whose state is the applied, limited ``u`` (no windup)."""
    return np.clip(u1 + ki * sign_b * e, u_min, u_max)


def stands_out(J, k: int, K: int) -> bool:
    """Whether delay ``k`` stands out in one channel's filtered errors ``J`` (``J[j - 1]`` of the
    model of delay ``j = 1 .. K``): ``J_k <= DELAY_NEAR J_j`` for ``|j - k| = 1`` and
    ``J_k <= DELAY_FAR J_j`` for ``|j - k| >= 2``.  A dead time gives one clear minimum; a loop
    that rings at period 2 fits every other delay alike, a drifting or jumping gain spoils the
    model in use and leaves the others level, a slow or resonant plant makes the longest delays
    fit ever better: none of these stands out, so none is a delay to switch to."""
    jk = J[k - 1]
    for j in range(1, K + 1):
        if j != k and not jk <= (DELAY_NEAR if abs(j - k) == 1 else DELAY_FAR) * J[j - 1]:
            return False
    return True


def failed(mask: float, k: int) -> bool:
    """Whether delay ``k`` is marked failed in ``mask`` (bit ``k - 1``)."""
    return bool(int(mask) >> (k - 1) & 1)


def with_failed(mask: float, k: int) -> float:
    """``mask`` with delay ``k`` marked failed."""
    return float(int(mask) | 1 << (k - 1))


def check_state(arrays: dict, depth: int, on: bool = True) -> None:
    """The supervisor's arrays of a state to restore (``depth`` is ``max(input_delay,
    delay_max)``): per channel ``mode`` 0, 1 or 2, ``dl`` the same delay in ``1 .. depth`` in every
    channel, ``sel`` in ``1 .. depth``, ``failed`` a mask of those delays, the counts ``since, lead,
    held`` >= 0, the countdowns ``flo, fhi`` whole in ``0 .. FLIP_WINDOW``, ``rlo, rhi`` finite;
    with the supervisor off (``on`` false) only ``mode`` 0 -- what the C block's
    validation refuses too.

    Raises
    ------
    ValueError
        One line naming the channel, the array and what is allowed.
    """
    def whole(v, lo, hi):
        return lo <= v <= hi and float(v) == int(v)

    dl = arrays["dl"]
    for i in range(len(dl)):
        bad = None
        if not on:
            if arrays["mode"][i] != FULL:
                raise ValueError(f"the state's supervisor (D25) is not one: channel {i + 1}, mode (0 with "
                                 f"delay_max = 0)")
            continue
        if not whole(arrays["mode"][i], FULL, OUTSIDE):
            bad = "mode (0, 1 or 2)"
        elif not (whole(dl[i], 1, depth) and dl[i] == dl[0]):
            bad = f"dl (one delay in 1 .. {depth} for every channel)"
        elif not whole(arrays["sel"][i], 1, depth):
            bad = f"sel (1 .. {depth})"
        elif not whole(arrays["failed"][i], 0, 2 ** depth - 1):
            bad = f"failed (a mask of the delays 1 .. {depth})"
        elif not all(arrays[k][i] >= 0 for k in ("since", "lead", "held")):
            bad = "since, lead, held (counts >= 0)"
        elif not all(whole(arrays[k][i], 0, FLIP_WINDOW) for k in ("flo", "fhi")):
            bad = "flo, fhi (whole countdowns in 0 .. FLIP_WINDOW)"
        elif not all(np.isfinite(arrays[k][i]) for k in ("rlo", "rhi")):
            bad = "rlo, rhi (finite set-points)"
        if bad:
            raise ValueError(f"the state's supervisor (D25) is not one: channel {i + 1}, {bad}")


def change_message(channel: int, sample: int, mode0: int, delay0: int, mode1: int, delay1: int,
                   settled: int, settled_failed: bool) -> str:
    """The one-line message of a change of ``channel`` (0-based) at ``sample`` from ``mode0``,
    ``delay0`` to ``mode1``, ``delay1`` (the delay in use), ``settled`` the delay the channel's
    bank selects, ``settled_failed`` whether it failed before: the evidence and the action.  Both
    FMUs log it (category ``logStatusWarning``), the native one through
    ``hs_controller_supervisor_message``, which writes the same text."""
    if mode0 == FULL and mode1 == CONSERVATIVE:
        what = (f"evidence: u flips between u_min and u_max (a limit cycle) with delay {delay0}; action: the "
                f"conservative integral law (mode 1), u to the middle of its range")
    elif mode0 == CONSERVATIVE and mode1 == FULL:
        what = (f"evidence: the delay bank settled on delay {delay1}, not yet tried; action: full adaptation again "
                f"(mode 0) with delay {delay1}")
    elif mode1 == OUTSIDE and settled_failed:
        what = (f"evidence: the delay bank settled on delay {settled}, which failed before; action: the conservative "
                f"law for good (mode 2): the plant is outside the controller's assumptions")
    elif mode1 == OUTSIDE:
        what = (f"evidence: the delay bank settled on delay {settled}, one of its two longest, and the loop is too "
                f"still for it to learn more; action: the conservative law for good (mode 2): the plant is outside "
                f"the controller's assumptions")
    else:
        what = (f"evidence: the delay bank's model of delay {delay1} predicts y far better than that of delay "
                f"{delay0}; action: delay {delay1} in use (a_hat, b_hat from its model)")
    return f"supervisor (D25), channel {channel + 1}, sample {sample}: {what}"
