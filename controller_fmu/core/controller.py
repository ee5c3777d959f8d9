"""The hyperstable neural-network adaptive decoupling controller (optimised step).

One call of :meth:`HyperstableController.step` is one sample of ``docs/algorithm.md``,
in its order: RLS estimate of ``a, b`` (1), projection (2), network training (3),
network prediction (4), tracking error (5), SPR proportional gain (6), adaptive
gains (7) and the limited control law (8).  Each step is a kernel
of :mod:`._kernels` (or of :mod:`.halfnet` for the network) named after the function
of the reference implementation (:mod:`.reference`, the sample written to be read)
whose numbers it computes; the tests check each kernel against its function and the
whole step against the reference's composition.  What makes it fast, measured with
``hyperstable bench``:

* **Per-channel arithmetic in Python floats.**  Each channel's RLS is a 2x2
  update of a dozen multiplications; a numpy call costs about 0.5 us whatever
  its size, more than the arithmetic, so the per-channel quantities (estimates,
  the three distinct entries ``p11, p12, p22`` of ``P``, gains, histories) are
  lists of floats updated in one loop over the channels.  Its cost grows with
  ``n`` at about 3 us per channel, which the benchmark's scaling table reports.
* **The network in numpy**, as *half* weights with the thresholds as an extra
  column (``W1h = [W1, b1 / c] / 2``, inputs ``[I, c]`` with ``c = sqrt(rho / eta)``),
  so that ``sigma(W1 I + b1) = (1 + tanh(W1h [I, c])) / 2`` is one product and
  one tanh, and the weight and threshold updates with their two learning
  rates are one outer product each.
* **The network input** ``I(t) = [y(t), y(t-1), .., u(t-1), ..]`` is a view of a
  history buffer shifted in place.
* **All bounds on a gain** (``k_max``, the ``k3`` range, the sign projection of
  ``k1``/``k4``) are one pair of limits per gain and channel.

The decisions the step implements (start-up, anti-windup, the adapt switch, causal
adaptation, bad input, the guards, the reference prediction, the integral and the
adaptive rates: D1-D24; the supervisor, D25, in :mod:`._supervisor`) are listed once, in
``docs/algorithm.md``.
"""
from __future__ import annotations

import math

import numpy as np

from ._kernels import (
    Backoff,
    GainChannel,
    GainLaw,
    RingGuard,
    RLSSettings,
    SPRSettings,
    adapt_gains,
    backoff_update,
    control_law,
    guarded_gain,
    integral_rate_update,
    integral_update,
    limit_step,
    predict_reference,
    project,
    rate_update,
    ring_update,
    rls_update,
    smoothness,
    spr_gain,
)
from ._supervisor import Supervisor, bank_reset
from .reference.supervise import change_message, check_state, failed
from .config import ControllerConfig
from .halfnet import HalfWeightNetwork
from .network import init_params, output_range
from .settings import SIGNALS, STATE, STATE_VERSION
from .state import checked_state, checked_values, in_range, stamped_state

__all__ = ["HyperstableController", "STATE_VERSION", "DIAGNOSTICS", "DIAGNOSTIC_NAMES"]

#: The diagnostics of a sample (what :meth:`HyperstableController.value` and
#: :meth:`~HyperstableController.diagnostics` give): name, FMI type, description -- the
#: signals of ``settings.toml`` but ``u``.  The FMU outputs and the recorded result columns are these.
DIAGNOSTICS = tuple((g.name, g.type, g.description) for g in SIGNALS[1:])
DIAGNOSTIC_NAMES = tuple(name for name, _, _ in DIAGNOSTICS)

#: The state arrays of ``settings.toml`` (their meaning is its ``description``): per-channel values
#: (lists of n floats), histories (lists of rows of n floats) and the network's arrays (numpy).
_LIST_KEYS = tuple(a.key for a in STATE if a.per_channel)
_ROW_KEYS = {a.key: a for a in STATE if len(a.shape) == 2 and a.shape[1] == "n"}
#: the reset values of the per-channel arrays that do not start at 0 (a number or a setting's name)
_INITS = {a.key: a.init for a in STATE if a.per_channel and a.init not in (None, 0, 0.0)}


class HyperstableController(HalfWeightNetwork):
    """The controller of the paper, as ``docs/algorithm.md`` describes it.

    Parameters
    ----------
    config : ControllerConfig, optional
        Settings; ``ControllerConfig.default(2)`` when omitted.

    Attributes
    ----------
    adapt : bool
        Adaptation switch (RLS, network, gains).  True after construction.
    t : int
        Number of samples executed.

    Examples
    --------
    >>> c = HyperstableController(ControllerConfig.default(2))
    >>> u = c.step([1.0, 0.5], [0.0, 0.0])

    References
    ----------
    .. [1] ``docs/algorithm.md`` of this project.
    """

    def __init__(self, config: ControllerConfig | None = None):
        self.config = c = config if config is not None else ControllerConfig.default(2)
        n, m = c.n, c.hidden
        self._n, self._m, self._L, self._yl, self._d = n, m, c.inputs, c.y_lags, c.input_delay
        # the depth of the histories a delay reads: the largest delay the supervisor (D25) may use;
        # self._d is the delay in use (input_delay until the supervisor switches it)
        self._D = max(c.input_delay, c.delay_max)
        self._dims = {a.key: a.dims(n, m, c.inputs, self._D) for a in STATE}   # the state's shapes
        pos = [v > 0 for v in c.sign_b]
        # step 1: RLS settings; step 2: the projection box |a_hat| <= a_max,
        # b_min <= sign_b b_hat <= b_max as bounds of b_hat
        self._rls = RLSSettings(c.forgetting, c.p_max, c.p0, c.hs_pole)
        self._b_lo = [c.b_min if p else -c.b_max for p in pos]
        self._b_hi = [c.b_max if p else -c.b_min for p in pos]
        # step 6: the SPR gain; bounds of sign(b) kp as bounds of kp
        self._spr = SPRSettings.of(c.delta, c.pole_max)
        self._kp_lo = [c.kp_min if p else -c.kp_max for p in pos]
        self._kp_hi = [c.kp_max if p else -c.kp_min for p in pos]
        # step 7: every bound on a gain (k_max, k3 range, signs of k1 and k4) as one pair of limits
        self._law = GainLaw(c.leakage, c.dead_zone, c.normalize,
                            c.k_scale if math.isfinite(c.k_scale) else None)
        km = c.k_max
        k3 = (max(-km, c.k3_min), min(km, c.k3_max))
        self._chan = []
        for i, p in enumerate(pos):
            lo, hi = [-km, -km, k3[0], -km], [km, km, k3[1], km]
            if c.sign_projection:
                lo[0], hi[0] = (0.0, km) if p else (-km, 0.0)
                lo[3], hi[3] = (-km, 0.0) if p else (0.0, km)
            lam = (c.lam1[i], c.lam2[i], c.lam3[i], c.lam4[i])
            self._chan.append(GainChannel(float(c.sign_b[i]), lam, tuple(lo), tuple(hi)))
        self._u_lo, self._u_hi = list(c.u_min), list(c.u_max)
        # step 8: the limit-cycle guard (D17), off for backoff = 1
        self._bo = (Backoff(c.backoff, float(c.backoff_window), c.backoff_recovery, c.reversal_excuse)
                    if c.backoff < 1.0 else None)
        # step 6: the ringing guard (D22), off for ring_backoff = 1
        self._rg = RingGuard(c.ring_backoff, c.ring_recovery) if c.ring_backoff < 1.0 else None
        # steps 7-8: the switches of the per-channel loop, read once (the adaptive rates of D23, off
        # for rate_boost = 1 (integral_boost = 1), and whether D19's smoothness is needed for them)
        rb, zb = (c.rate_boost if c.rate_boost > 1.0 else 0.0), (c.integral_boost if c.integral_boost > 1.0 else 0.0)
        self._loop = (c.causal_adaptation, c.anti_windup, c.windup_partial, c.integral, 1.0 - c.integral_leak,
                      rb, zb, c.ref_predict and bool(rb or zb))
        self._f_lo, self._f_hi = output_range(c.output, c.f_max)
        self._learn = c.train_passes > 0 and (c.eta > 0 or c.rho > 0)
        self._cb = math.sqrt(c.rho / c.eta) if c.eta > 0 else 0.0
        # work buffers of the network (never part of the state)
        self._Oa = np.empty(m + 1)
        self._tanh = np.empty(m)
        # the supervisor (D25), off for delay_max = 0
        self._sup = Supervisor(self) if c.delay_max else None
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to the initial state (the same weights: the generator is re-seeded)."""
        c = self.config
        n, m, L, cb = self._n, self._m, self._L, self._cb
        self._rng = np.random.default_rng(c.seed)
        W1, b1, W2, b2 = init_params(self._rng, L, m, n, c.weight_init)
        W1h, W2h, Ia = np.zeros((m, L + 1)), np.zeros((n, m + 1)), np.zeros(L + 1)
        W1h[:, :L], W2h[:, :m] = 0.5 * W1, 0.5 * W2
        if cb > 0:
            W1h[:, L], W2h[:, m] = 0.5 * b1 / cb, 0.5 * b2 / cb
        Ia[L] = cb
        self._W1h, self._W2h, self._Ia = W1h, W2h, Ia
        self._Ih = np.zeros((self._D - 1, L + 1))      # I(t-2), I(t-3), .. (a depth > 1)
        self._Ih[:, L] = cb
        self._bind()
        dims = self._dims
        v = {k: [0.0] * n for k in _LIST_KEYS}
        for k in _ROW_KEYS:
            v[k] = [[0.0] * n for _ in range(dims[k][0])]
        for k, init in _INITS.items():
            value = getattr(c, init) if isinstance(init, str) else float(init)
            v[k] = list(value) if isinstance(value, tuple) else [value] * n
        v["kp"] = [spr_gain(a, b, self._spr, lo, hi)
                   for a, b, lo, hi in zip(v["a"], v["b"], self._kp_lo, self._kp_hi)]
        if self._sup is not None:
            # D25: the delay in use and the bank's selection start at input_delay, the bank's models
            # at a = 0, b = 1; off, the supervisor's arrays stay 0 (as in a C block without it)
            v["dl"], v["sel"] = [float(c.input_delay)] * n, [float(c.input_delay)] * n
            bank_reset(v, n)
        self._v, self._d = v, c.input_delay
        self.t = 0
        self.adapt = True

    def _bind(self) -> None:
        c = self.config
        self._cache = None          # forward values of the last prediction (see _train)
        self._H = self._Ia[:self._L].reshape(c.y_lags + c.u_lags, self._n)   # history view of I
        self._Oa[self._m] = self._cb

    def get_state(self) -> dict:
        """The complete state as JSON-serialisable values (floats round-trip exactly)."""
        arrays = {k: list(self._v[k]) for k in _LIST_KEYS}
        arrays.update({k: [list(row) for row in self._v[k]] for k in _ROW_KEYS})
        arrays.update(W1h=self._W1h.tolist(), W2h=self._W2h.tolist(), Ia=self._Ia.tolist(), Ih=self._Ih.tolist())
        return stamped_state(arrays, self, STATE_VERSION)

    def set_state(self, state: dict) -> None:
        """Restore a state from :meth:`get_state`.

        Raises
        ------
        ValueError
            If the state is not one of this controller's (version, settings,
            missing keys, shapes, non-finite values).  Nothing is changed then.
        """
        new, t, adapt, rng = checked_state(state, self.config, STATE_VERSION, dict(self._dims))
        check_state(new, self._D, self._sup is not None)
        self._v = {k: new[k].tolist() for k in (*_LIST_KEYS, *_ROW_KEYS)}
        self._W1h, self._W2h, self._Ia, self._Ih = new["W1h"], new["W2h"], new["Ia"], new["Ih"]
        self._bind()
        self._d = int(self._v["dl"][0]) if self._sup is not None else self.config.input_delay
        self.t, self.adapt, self._rng = t, adapt, rng

    def network_params(self) -> tuple:
        """The network's ``(W1, b1, W2, b2)`` in the paper's form (eqs. 29-32)."""
        L, m, cb = self._L, self._m, self._cb
        return (2.0 * self._W1h[:, :L], 2.0 * cb * self._W1h[:, L],
                2.0 * self._W2h[:, :m], 2.0 * cb * self._W2h[:, m])

    def diagnostics(self) -> dict:
        """Per-channel diagnostics of the last sample (arrays of length n).

        Keys: ``a_hat``, ``b_hat``, ``f0_hat`` (the prediction for the next sample),
        ``kp``, ``k1`` .. ``k4``, ``e``, ``spr_ok`` (the SPR condition of eq. 17 with
        the gain in use: ``1 + b_hat kp > |a_hat|``), ``mode`` and ``delay`` (integers: the
        supervisor's, :meth:`supervision`).
        """
        v = self._v
        a, b, kp = np.array(v["a"]), np.array(v["b"]), np.array(v["kp"])
        return {
            "a_hat": a, "b_hat": b, "f0_hat": np.array(v["fh"][-1]), "kp": kp,
            "k1": np.array(v["k1"]), "k2": np.array(v["k2"]), "k3": np.array(v["k3"]),
            "k4": np.array(v["k4"]), "e": np.array(v["e"]), "spr_ok": 1.0 + b * kp > np.abs(a),
            **self.supervision(),
        }

    def supervision(self) -> dict:
        """The supervisor's signals (D25) after the last sample, integer arrays of length n:
        ``mode`` (0 full adaptation, 1 conservative, 2 conservative for good; 0 with the supervisor
        off) and ``delay``, the delay in use (``input_delay`` with the supervisor off)."""
        return {"mode": np.array(self._v["mode"], dtype=np.int64),
                "delay": np.full(self._n, self._d, dtype=np.int64)}

    def supervision_counts(self) -> list:
        """Per channel ``(mode, delay, since, sel)`` now: what :meth:`supervision_changes` compares with."""
        v = self._v
        return [(int(v["mode"][i]), self._d, v["since"][i], int(v["sel"][i])) for i in range(self._n)]

    def supervision_changes(self, before: list) -> list:
        """The supervisor's changes (D25) in the sample since ``before`` (:meth:`supervision_counts`),
        one line each (:func:`~controller_fmu.core.reference.supervise.change_message`): a channel
        changed when its count of samples since the last change restarted."""
        out = []
        for i, ((m0, d0, s0, _), (m1, d1, s1, k1)) in enumerate(zip(before, self.supervision_counts())):
            if s1 == 0.0 and s0 != 0.0:
                out.append(change_message(i, self.t - 1, m0, d0, m1, d1, k1, failed(self._v["failed"][i], k1)))
        return out

    _VALUE_KEYS = {"u": "u", "e": "e", "a_hat": "a", "b_hat": "b", "kp": "kp",
                   "k1": "k1", "k2": "k2", "k3": "k3", "k4": "k4"}

    def value(self, name: str, i: int):
        """One signal of channel ``i`` (0-based) after the last sample, without copies.

        ``name`` is ``u`` or a key of :meth:`diagnostics`; ``spr_ok`` is a bool, ``mode``
        and ``delay`` ints, the rest floats.  This is what the FMU's getters read.
        """
        v = self._v
        if name == "mode":
            return int(v["mode"][i])
        if name == "delay":
            return self._d
        if name == "spr_ok":
            return 1.0 + v["b"][i] * v["kp"][i] > abs(v["a"][i])
        if name == "f0_hat":
            return v["fh"][-1][i]
        return v[self._VALUE_KEYS[name]][i]

    # ----------------------------------------------------------------- inputs
    # ------------------------------------------------------------------- step
    def step(self, r, y) -> np.ndarray:
        """One sample: given ``r(t)`` and the measured ``y(t)``, return ``u(t)``.

        Parameters
        ----------
        r, y : array_like, shape (n,)
            Reference and measured output.

        Returns
        -------
        ndarray, shape (n,)
            Control ``u(t)``, finite and within ``[u_min, u_max]``.

        Raises
        ------
        ValueError
            For a wrong length or a value that is not finite or beyond
            ``input_max``, naming the channel; the state is then unchanged.
        """
        n, lim = self._n, self.config.input_max
        return self._step(checked_values(r, "r", n, lim), checked_values(y, "y", n, lim))

    def step_values(self, r: list, y: list) -> None:
        """:meth:`step` for callers that hold ``r`` and ``y`` as lists of ``n`` Python
        floats (the FMU adapter): the same checks of range and finiteness, no
        conversion, nothing returned (read :meth:`value`)."""
        if len(r) != self._n or len(y) != self._n:
            raise ValueError(f"r and y need {self._n} values each, got {len(r)} and {len(y)}")
        lim = self.config.input_max
        self._step(in_range(list(r), "r", lim), in_range(list(y), "y", lim))

    def _step(self, r: list, y: list) -> np.ndarray:
        """One sample of ``r``, ``y`` (lists of floats, already checked), in the order of
        ``docs/algorithm.md``."""
        if self.t == 0:
            self._at_rest(r, y)                                 # D3
        r_in = r
        if self.config.ref_predict:
            r = self._aim(r_in)                                 # D19: r_hat(t)
        I_prev = self._Ia.copy() if self._D > 1 else None      # I(t-1), for the history of inputs
        if self.adapt and self.t > 0:
            self._estimate(y)                                   # steps 1-3
        f0 = self._predict(y)                                   # step 4: f0hat(t+d)
        ec = self._proportional(r, y)                           # steps 5-6 (D17, D22)
        phi = self._adapt_and_limit(r, r_in, y, f0, ec)         # steps 7, 7b, 8 (D13, D17, D18, D21, D23, D24)
        if self._sup is not None:
            self._sup.step(self, r_in, y)                       # D25: the u applied, the supervisor
        self._advance(r, y, f0, phi, I_prev)
        self.t += 1
        return np.array(self._v["u"])

    def _at_rest(self, r: list, y: list) -> None:
        """D3: the plant taken as at rest before the first sample (so are the earlier network inputs)."""
        v = self._v
        self._H[:self._yl] = y
        v["y1"], v["rh"] = list(y), [list(r) for _ in range(self._D)]
        v["rx1"], v["rx2"] = list(r), list(r)
        self._Ih[:] = self._Ia

    def _aim(self, r_in: list) -> list:
        """Step 5 (first part), D19: the set-point the control aims at, ``r`` extrapolated by ``d`` samples."""
        v, n, d, lam_r = self._v, self._n, self._d, self.config.ref_forgetting
        rx1, rx2, rnum, rden = v["rx1"], v["rx2"], v["rnum"], v["rden"]
        r = [0.0] * n
        for i in range(n):
            r[i], rnum[i], rden[i] = predict_reference(r_in[i], rx1[i], rx2[i], rnum[i], rden[i], lam_r, d)
        v["rx2"], v["rx1"] = rx1, list(r_in)
        return r

    def _estimate(self, y: list) -> None:
        """Steps 1-3 (``t > 0``, adapting): RLS, projection, training of the network."""
        c, v, n, d = self.config, self._v, self._n, self._d
        rls, a_max, b_lo, b_hi, f_lo, f_hi = self._rls, c.a_max, self._b_lo, self._b_hi, self._f_lo, self._f_hi
        a_l, b_l, y1_l, ud_l = v["a"], v["b"], v["y1"], v["uh"][d - 1]
        p11_l, p12_l, p22_l, f0_l, nuf_l = v["p11"], v["p12"], v["p22"], v["fh"][self._D - d], v["nu_f"]
        fd = [0.0] * n
        for i in range(n):
            x1, x2 = y1_l[i], ud_l[i]
            # 1. RLS (eqs. 39-44) on x = [y(t-1), u(t-d)] and y(t) - f0hat(t)
            a, b, P, nuf_l[i] = rls_update((x1, x2), y[i], f0_l[i], (a_l[i], b_l[i]),
                                          (p11_l[i], p12_l[i], p22_l[i]), rls, nuf_l[i])
            # 2. projection: |a_hat| <= a_max, b_min <= sign_b b_hat <= b_max
            a, b = project(a, b, a_max, b_lo[i], b_hi[i])
            a_l[i], b_l[i] = a, b
            p11_l[i], p12_l[i], p22_l[i] = P
            # 3. training target (eqs. 28, 45): fd = y - a_hat y(t-1) - b_hat u(t-d)
            fd[i] = min(max(y[i] - a * x1 - b * x2, f_lo), f_hi)
        if self._learn:
            # on I(t-d), whose prediction was f0hat(t): for d = 1 still in the buffer
            self._train(fd, None if d == 1 else self._Ih[d - 2])

    def _predict(self, y: list) -> list:
        """Step 4: the modelling error of sample ``t+d`` (eq. 26) on ``I(t) = [y(t) .., u(t-1) ..]``."""
        c, v, H, yl = self.config, self._v, self._H, self._yl
        if yl == 2 and c.u_lags == 2:         # the default lags: one write of the whole input
            self._Ia[:self._L] = y + v["y1"] + v["uh"][0] + v["uh"][1]
        else:
            if yl > 1:
                H[1:yl] = H[0:yl - 1]
            H[0] = y
            if c.u_lags:
                H[yl + 1:] = H[yl:-1]
                H[yl] = v["uh"][0]            # u(t-1)
        return self._forward()

    def _proportional(self, r: list, y: list) -> list:
        """Steps 5 and 6 per channel: the error the proportional term acts on and the gain
        (written to ``kp``).

        Returns the errors ``r_aim(t) - y(t)``, or with ``d > 1`` ``r_aim(t) - y(t+d-1)``,
        ``y(t+d-1)`` predicted by the model from the inputs already applied.
        """
        v, n, d, spr, bo, rg = self._v, self._n, self._d, self._spr, self._bo, self._rg
        a_l, b_l, g_l, kp_l, kp_lo, kp_hi = v["a"], v["b"], v["g"], v["kp"], self._kp_lo, self._kp_hi
        uh, fh, rd_l = v["uh"], v["fh"][self._D - d:], v["rh"][d - 1]     # fh[j] = f0hat(t+j)
        ring = rg is not None and self.adapt and self.t > 0
        rq_l, rc0_l, rc1_l, rc2_l, re1_l, re2_l = v["rq"], v["rc0"], v["rc1"], v["rc2"], v["re1"], v["re2"]
        ec_l = [0.0] * n
        for i in range(n):
            yi, a, b = y[i], a_l[i], b_l[i]
            # 5. tracking error (eq. 7); with d > 1 on the predicted y(t+d-1)
            if d > 1:
                yp = yi
                for j in range(1, d):
                    yp = a * yp + b * uh[d - 1 - j][i] + fh[j][i]
                ec_l[i] = r[i] - yp
            else:
                ec_l[i] = r[i] - yi
            # 6. proportional gain from the SPR condition (eqs. 16-17), bounded,
            #    scaled by the limit-cycle guard's g (D17)
            kp = spr_gain(a, b, spr, kp_lo[i], kp_hi[i])
            if rg is not None:
                # the ringing guard (D22) on the causal error r_aim(t-d) - y(t): its scale q
                # multiplies D17's g in the gain (not in the integral)
                if ring:
                    rc0_l[i], rc1_l[i], rc2_l[i], re1_l[i], re2_l[i], rq_l[i] = ring_update(
                        rd_l[i] - yi, rc0_l[i], rc1_l[i], rc2_l[i], re1_l[i], re2_l[i], rq_l[i], rg)
                kp = guarded_gain(kp, a, b, g_l[i] * rq_l[i] if bo is not None else rq_l[i], kp_lo[i], kp_hi[i])
            elif bo is not None:
                kp = guarded_gain(kp, a, b, g_l[i], kp_lo[i], kp_hi[i])
            kp_l[i] = kp
        return ec_l

    def _adapt_and_limit(self, r: list, r_in: list, y: list, f0: list, ec_l: list) -> tuple:
        """Steps 7, 7b and 8 per channel: the adaptive gains, the integral, the limited
        control law (written to ``u``) and the limit-cycle guard.

        Returns the rows of ``phi(t)``.
        """
        v, n, d, adapt, law, chan, bo = self._v, self._n, self._d, self.adapt, self._law, self._chan, self._bo
        causal, aw, part, gi, keep, rb, zb, smooth = self._loop
        g_l, side_l, left_l, rsat_l, u_lo, u_hi = v["g"], v["side"], v["left"], v["rsat"], self._u_lo, self._u_hi
        uh, qh, rp_l, rd_l, e_l, kp_l, u_l = v["uh"], v["qh"], v["rh"][0], v["rh"][d - 1], v["e"], v["kp"], v["u"]
        u1_l, u2_l, b_l, K1, K2, K3, K4 = uh[0], uh[1], v["b"], v["k1"], v["k2"], v["k3"], v["k4"]
        Q1, Q2, Q3, Q4 = qh[4 * d - 4:4 * d]           # phi(t-d)
        if self._D == 1:   # phi(t-1) is read before phi(t) is written, channel by channel: in place
            N1, N2, N3, N4 = Q1, Q2, Q3, Q4
        else:
            N1, N2, N3, N4 = [0.0] * n, [0.0] * n, [0.0] * n, [0.0] * n   # phi(t)
        first_done, z_l, zs_l, rnum_l, rden_l = self.t > 0, v["z"], v["zsat"], v["rnum"], v["rden"]
        bm_l, bz_l, be_l, (BG1, BG2, BG3, BG4) = v["bm"], v["bz"], v["be"], v["bg"]
        for i in range(n):
            ri, yi, b, kp, ec = r[i], y[i], b_l[i], kp_l[i], ec_l[i]
            cs = smoothness(rnum_l[i], rden_l[i]) if smooth else 0.0
            # 7. adaptive gains (eqs. 18-22) on phi = [r, r(t-1), du(t-1), f0hat]
            p = (ri, rp_l[i], u1_l[i] - u2_l[i], f0[i])
            k = (K1[i], K2[i], K3[i], K4[i])
            if adapt:
                if causal:
                    # phi(t-d) with eps(t) = r(t-d) - y(t): the gains of t-d set u(t-d), seen in y(t)
                    q, ea = (Q1[i], Q2[i], Q3[i], Q4[i]), (rd_l[i] - yi) if first_done else 0.0
                else:
                    q, ea = p, ri - yi
                rate = 1.0
                if rb:
                    # D23: the rate of the gains follows the agreement of the gradient with its mean
                    (BG1[i], BG2[i], BG3[i], BG4[i]), bm_l[i] = rate_update(q, ea, (BG1[i], BG2[i], BG3[i], BG4[i]),
                                                                            bm_l[i], rb)
                    rate = 1.0 + cs * (bm_l[i] - 1.0)
                k, new = adapt_gains(k, q, ea, b, law, chan[i], rate)
            else:
                new = k
            # 7b. the leaky integral of the causal error r_aim(t-d) - y(t) (D21; none at t = 0),
            #     frozen while the last sample saturated on the side it pushes to
            zi = 0.0
            if gi:
                zi = z_l[i]
                if first_done:
                    gz = gi
                    if zb:
                        # D23 for the integral: its gain follows the agreement of the causal error with its mean
                        be_l[i], bz_l[i] = integral_rate_update(rd_l[i] - yi, be_l[i], bz_l[i], zb)
                        gz = gi * (1.0 + cs * (bz_l[i] - 1.0))
                    zi = z_l[i] = integral_update(zi, rd_l[i] - yi, b, g_l[i], zs_l[i], gz, keep,
                                                  u_lo[i], u_hi[i], aw)
            # 8. control law (eqs. 8-10) plus z, limited to [u_min, u_max]
            if aw and adapt:
                # anti-windup: undo the adaptive step beyond the limit (D13, D18; the leakage kept)
                new, u, uc, sat = limit_step(kp, ec, k, new, p, u_lo[i], u_hi[i], part, zi)
            else:
                u, uc = control_law(kp, ec, new, p, u_lo[i], u_hi[i], zi)
                sat = 0 if uc == u else (1 if u > uc else -1)
            e = r_in[i] - yi
            if bo is not None and adapt:
                # the limit-cycle guard (D17): back off kp at each reversal of the saturation
                # (D24: not at a reversal the set-point made)
                g_l[i], side_l[i], left_l[i], rsat_l[i] = backoff_update(g_l[i], side_l[i], left_l[i], sat, bo,
                                                                         r_in[i], e, rsat_l[i])
            zs_l[i] = float(sat)
            K1[i], K2[i], K3[i], K4[i] = new
            N1[i], N2[i], N3[i], N4[i] = p
            e_l[i], u_l[i] = e, uc
        return N1, N2, N3, N4

    def _advance(self, r: list, y: list, f0: list, phi: tuple, I_prev) -> None:
        """The histories one sample on: ``u``, ``r_aim``, ``f0hat``, ``y`` and, with ``d > 1``,
        ``phi`` and the network inputs."""
        v = self._v
        uh, rh, fh = v["uh"], v["rh"], v["fh"]
        uh.insert(0, list(v["u"]))
        uh.pop()
        rh.insert(0, r)
        rh.pop()
        fh.append(f0)
        del fh[0]
        v["y1"] = y
        if self._D > 1:
            qh = v["qh"]
            qh[4:] = qh[:-4]
            qh[:4] = list(phi)
            self._Ih = np.concatenate([I_prev[None], self._Ih[:-1]])
