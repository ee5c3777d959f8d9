"""The supervisor of the fast step (``docs/algorithm.md`` D25), on the core's per-channel lists.

The same operations in the same order as :mod:`.reference.supervise` and
``ReferenceController._supervise``: per channel the conservative law (modes 1 and 2), then,
adapting and after the first sample, the bank of models ``y(t) = a y(t-1) + b u(t-k) + c``
one sample on, its selection, the flip share and the transitions.  The bank's arrays of the
state hold eight models per channel (``sth[3(k-1) + j]``, the six distinct entries of each
covariance in ``sP[6(k-1) ..]``, ``sJ[k-1]``), of which the first ``max(input_delay, delay_max)``
are used.
"""
from __future__ import annotations

from ._kernels import project, smoothness
from .reference.supervise import (A_CAP, AT_LIMIT, BANK_FILTER, BANK_FORGETTING, BANK_LEAD, BANK_LEAD_SAMPLES,
                                  BANK_P0, BANK_P_MAX, BANK_SIZE, CONSERVATIVE, DELAY_RATIO, DWELL, EXCITE, FLIP_MIN,
                                  FLIP_ON, FLIP_POLE, FLIP_WINDOW, FULL, KI_MAX, KI_MIN, OUTSIDE, SETTLE, STEP_LIKE,
                                  failed, stands_out, with_failed)

__all__ = ["bank_reset", "bank_update", "bank_select", "conservative_gain", "Supervisor"]

def bank_reset(v: dict, n: int) -> None:
    """The bank at reset: every model ``a = 0, b = 1, c = 0``, ``P = BANK_P0 I``, ``J = 1``."""
    for k in range(BANK_SIZE):
        v["sth"][3 * k + 1] = [1.0] * n
        for j in (0, 3, 5):                           # P11, P22, P33
            v["sP"][6 * k + j] = [BANK_P0] * n
    v["sJ"] = [[1.0] * n for _ in range(BANK_SIZE)]


def bank_update(th: list, P: list, J: list, i: int, y: float, y1: float, uh: list, K: int) -> None:
    """One sample of channel ``i``'s bank (its models ``k = 1 .. K``): the a-priori error on
    ``x = [y(t-1), u(t-k), 1]``, one RLS correction with ``P`` kept symmetric as the
    reference's (the mean of ``P - g Px'`` and its transpose), the trace cap, the filtered error."""
    lam, f = BANK_FORGETTING, BANK_FILTER
    for k in range(K):
        x0, x1 = y1, uh[k][i]
        t0, t1, t2 = th[3 * k][i], th[3 * k + 1][i], th[3 * k + 2][i]
        o = 6 * k
        p11, p12, p13, p22, p23, p33 = (P[o][i], P[o + 1][i], P[o + 2][i], P[o + 3][i], P[o + 4][i],
                                        P[o + 5][i])
        err = y - (t0 * x0 + t1 * x1 + t2)
        # Px = P x (x2 = 1), g = Px / (lam + x' P x)
        q0, q1, q2 = p11 * x0 + p12 * x1 + p13, p12 * x0 + p22 * x1 + p23, p13 * x0 + p23 * x1 + p33
        den = lam + (x0 * q0 + x1 * q1 + q2)
        g0, g1, g2 = q0 / den, q1 / den, q2 / den
        th[3 * k][i], th[3 * k + 1][i], th[3 * k + 2][i] = t0 + g0 * err, t1 + g1 * err, t2 + g2 * err
        n11, n22, n33 = (p11 - g0 * q0) / lam, (p22 - g1 * q1) / lam, (p33 - g2 * q2) / lam
        n12 = 0.5 * ((p12 - g0 * q1) / lam + (p12 - g1 * q0) / lam)
        n13 = 0.5 * ((p13 - g0 * q2) / lam + (p13 - g2 * q0) / lam)
        n23 = 0.5 * ((p23 - g1 * q2) / lam + (p23 - g2 * q1) / lam)
        tr = n11 + n22 + n33
        if tr > BANK_P_MAX:
            s = BANK_P_MAX / tr
            n11, n12, n13, n22, n23, n33 = n11 * s, n12 * s, n13 * s, n22 * s, n23 * s, n33 * s
        P[o][i], P[o + 1][i], P[o + 2][i], P[o + 3][i], P[o + 4][i], P[o + 5][i] = n11, n12, n13, n22, n23, n33
        J[k][i] = f * J[k][i] + (1.0 - f) * err * err


def bank_select(J: list, i: int, K: int, sel: float, lead: float, held: float) -> tuple:
    """The bank's selection with hysteresis (as the reference's ``bank_select``); returns
    ``sel, lead, held``."""
    best, jb = 1, J[0][i]
    for k in range(1, K):
        if J[k][i] < jb:
            best, jb = k + 1, J[k][i]
    if best != sel and jb < BANK_LEAD * J[int(sel) - 1][i]:
        lead += 1.0
        if lead >= BANK_LEAD_SAMPLES:
            return float(best), 0.0, 0.0
        return sel, lead, held + 1.0
    return sel, 0.0, held + 1.0


def conservative_gain(a: float, b: float, k: float, sign_b: float) -> float:
    """``ki = 1 / (g (T + 2 k))`` from the bank's selected model, as the reference's."""
    a = min(a, A_CAP)
    g = sign_b * b / (1.0 - a)
    if not g > 0.0:
        return KI_MIN
    return min(max(1.0 / (g * (1.0 / (1.0 - a) + 2.0 * k)), KI_MIN), KI_MAX)


class Supervisor:
    """D25 for the fast step: reads and writes the controller's state lists ``v``.

    Parameters
    ----------
    ctrl : HyperstableController
        The controller whose sample it ends (its settings, limits and delay in use).
    """

    def __init__(self, ctrl):
        c = ctrl.config
        self._K = max(c.input_delay, c.delay_max)
        self._sign_b = [float(s) for s in c.sign_b]
        self._ab = (c.a_max, ctrl._b_lo, ctrl._b_hi, c.p0)
        self._excuse = float(c.reversal_excuse)
        self._ref_predict = bool(c.ref_predict)

    def step(self, ctrl, r_in: list, y: list) -> None:
        """The end of a sample (after step 8, before the histories move): ``v["u"]`` becomes the
        ``u`` applied; with ``ctrl.adapt`` and ``t > 0`` the bank and the transitions."""
        v, K = ctrl._v, self._K
        uh, u_l, lo, hi, mode = v["uh"], v["u"], ctrl._u_lo, ctrl._u_hi, v["mode"]
        th, sel_l = v["sth"], v["sel"]
        active = ctrl.adapt and ctrl.t > 0
        for i in range(ctrl._n):
            sb = self._sign_b[i]
            if mode[i] > FULL:
                k = int(sel_l[i])
                ki = conservative_gain(th[3 * k - 3][i], th[3 * k - 2][i], float(k), sb)
                u_l[i] = min(max(uh[0][i] + ki * sb * (r_in[i] - y[i]), lo[i]), hi[i])
            self._recent(v, i, u_l[i], r_in[i], lo[i], hi[i])     # on every sample, as the C step
            if not active:
                continue
            u, u1 = u_l[i], uh[0][i]
            du = (u - u1) / (hi[i] - lo[i])
            v["ex"][i] = BANK_FILTER * v["ex"][i] + (1.0 - BANK_FILTER) * du * du
            if v["ex"][i] >= EXCITE:          # the bank learns while the loop is excited
                bank_update(th, v["sP"], v["sJ"], i, y[i], v["y1"][i], uh, K)
            sel_l[i], v["lead"][i], v["held"][i] = bank_select(v["sJ"], i, K, sel_l[i], v["lead"][i], v["held"][i])
            hit = v["flo"][i] > 0.0 and v["fhi"][i] > 0.0 and not self._excused(v, i, r_in[i], r_in[i] - y[i])
            v["since"][i] += 1.0
            if mode[i] == FULL:
                v["flip"][i] = FLIP_POLE * v["flip"][i] + (1.0 - FLIP_POLE) * (1.0 if hit else 0.0)
            self._transition(ctrl, i)

    @staticmethod
    def _recent(v: dict, i: int, u: float, r: float, lo: float, hi: float) -> None:
        """Channel ``i``'s countdowns of the limits last reached by ``u`` and the set-points kept
        there (the reference's ``flip_recent``)."""
        band = AT_LIMIT * (hi - lo)
        if u <= lo + band:
            v["flo"][i], v["rlo"][i] = float(FLIP_WINDOW), r
        else:
            v["flo"][i] = max(v["flo"][i] - 1.0, 0.0)
        if u >= hi - band:
            v["fhi"][i], v["rhi"][i] = float(FLIP_WINDOW), r
        else:
            v["fhi"][i] = max(v["fhi"][i] - 1.0, 0.0)

    def _excused(self, v: dict, i: int, r: float, e: float) -> bool:
        """Whether the set-point made channel ``i``'s reversal (the reference's ``flipped``)."""
        c = smoothness(v["rnum"][i], v["rden"][i]) if self._ref_predict else 1.0
        if not c < STEP_LIKE:
            return False
        if v["fhi"][i] > v["flo"][i]:
            moved = r - v["rlo"][i]
        else:
            moved = -(r - v["rhi"][i])
        return moved > self._excuse * abs(e)

    def _transition(self, ctrl, i: int) -> None:
        """The transitions of channel ``i`` (the reference's ``_transition``)."""
        v = ctrl._v
        d, k, J = ctrl._d, int(v["sel"][i]), v["sJ"]
        if v["mode"][i] == FULL:
            if (k != d and k < self._K - 1 and not failed(v["failed"][i], k) and v["held"][i] >= SETTLE
                    and J[k - 1][i] < DELAY_RATIO * J[d - 1][i] and v["ex"][i] >= EXCITE
                    and stands_out([row[i] for row in J], k, self._K)):
                self._switch(ctrl, i, k)
            elif v["since"][i] >= FLIP_MIN and v["flip"][i] >= FLIP_ON:
                v["failed"][i] = with_failed(v["failed"][i], d)
                v["mode"][i], v["since"][i], v["flip"][i] = float(CONSERVATIVE), 0.0, 0.0
                v["u"][i] = 0.5 * (ctrl._u_lo[i] + ctrl._u_hi[i])
        elif v["mode"][i] == CONSERVATIVE and v["since"][i] >= DWELL and v["held"][i] >= SETTLE:
            clean = k < self._K - 1 or stands_out([row[i] for row in J], k, self._K)
            if failed(v["failed"][i], k) or (not clean and v["ex"][i] < EXCITE):
                v["mode"][i], v["since"][i] = float(OUTSIDE), 0.0
            elif clean:
                self._switch(ctrl, i, k)
                v["mode"][i] = float(FULL)
                for key in ("k1", "k2", "k3", "k4", "z"):
                    v[key][i] = 0.0
                for key in ("g", "rq", "bm", "bz"):
                    v[key][i] = 1.0

    def _switch(self, ctrl, i: int, k: int) -> None:
        """Delay ``k`` in use for every channel; channel ``i``'s ``a_hat, b_hat`` from the bank's
        model of ``k`` (projected), ``P = p0 I``."""
        v = ctrl._v
        a_max, b_lo, b_hi, p0 = self._ab
        d = ctrl._d                      # left: failed for every channel (the reference's _switch)
        v["failed"] = [with_failed(f, d) for f in v["failed"]]
        ctrl._d = k
        v["dl"] = [float(k)] * ctrl._n
        v["a"][i], v["b"][i] = project(v["sth"][3 * k - 3][i], v["sth"][3 * k - 2][i], a_max, b_lo[i], b_hi[i])
        v["p11"][i], v["p12"][i], v["p22"][i] = p0, 0.0, p0
        v["since"][i], v["flip"][i] = 0.0, 0.0
