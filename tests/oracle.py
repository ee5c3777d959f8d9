"""A test oracle: the controller written as the plain composition of the pure functions.

:class:`ReferenceController` is the readable statement of one sample; the
production :class:`~controller_fmu.core.controller.HyperstableController` is an
optimised equivalent (fused, allocation-free updates), and the tests check the
two against each other over long random runs.

One call of :meth:`ReferenceController.step` is one sample of ``docs/algorithm.md``,
in its order: RLS estimate of ``a, b`` (1), projection (2), network training (3),
network prediction (4), tracking error (5), SPR proportional gain (6), adaptive
gains (7) and the limited control law (8).

It implements the decisions of ``docs/algorithm.md`` (D1-D24) in the most direct
way the pure functions allow.
"""
from __future__ import annotations

import numpy as np

from controller_fmu.core.config import ControllerConfig
from controller_fmu.core.gains import (adapt_gains, backoff_update, boost_update, boosted, control_law, guarded_gain,
                                       integral_update, limit_step, predict_reference, ring_update, smoothness,
                                       spr_gain)
from controller_fmu.core.network import forward, init_params, output_range, train
from controller_fmu.core.rls import bound_covariance, project, rls_correct
from controller_fmu.core.state import checked_state, checked_values, stamped_state

__all__ = ["ReferenceController"]

STATE_VERSION = 5

# arrays of the state, with their shapes as functions of the config
_STATE_ARRAYS = {
    "theta": lambda c: (c.n, 2),
    "P": lambda c: (c.n, 2, 2),
    "nu_f": lambda c: (c.n,),
    "W1": lambda c: (c.hidden, c.inputs),
    "b1": lambda c: (c.hidden,),
    "W2": lambda c: (c.n, c.hidden),
    "b2": lambda c: (c.n,),
    "K": lambda c: (4, c.n),
    "y_hist": lambda c: (max(c.y_lags, 2), c.n),
    "u_hist": lambda c: (max(c.u_lags, 2, c.input_delay), c.n),
    "r_hist": lambda c: (c.input_delay, c.n),
    "I_hist": lambda c: (c.input_delay, c.inputs),
    "f0_buf": lambda c: (c.input_delay, c.n),
    "e": lambda c: (c.n,),
    "kp": lambda c: (c.n,),
    "spr_ok": lambda c: (c.n,),
    "u": lambda c: (c.n,),
    "phi_hist": lambda c: (c.input_delay, 4, c.n),
    "g": lambda c: (c.n,),
    "side": lambda c: (c.n,),
    "left": lambda c: (c.n,),
    "r_raw": lambda c: (2, c.n),
    "r_fit": lambda c: (2, c.n),
    "z": lambda c: (c.n,),
    "zsat": lambda c: (c.n,),
    "rq": lambda c: (c.n,),
    "rc": lambda c: (3, c.n),
    "re": lambda c: (2, c.n),
    "bm": lambda c: (c.n,),
    "bg": lambda c: (4, c.n),
    "bz": lambda c: (c.n,),
    "be": lambda c: (1, c.n),
    "rsat": lambda c: (c.n,),
}


class ReferenceController:
    """The same controller as :class:`~controller_fmu.core.controller.HyperstableController`
    (same settings, same interface: ``step``, ``diagnostics``, ``get_state``,
    ``set_state``, ``reset``, ``adapt``), written as the plain composition of the pure
    functions: the statement of the algorithm that the optimised class is tested
    against.  About 130 us per sample (n = 2) instead of 35.
    """

    def __init__(self, config: ControllerConfig | None = None):
        self.config = config if config is not None else ControllerConfig.default(2)
        c = self.config
        # constant per-channel settings as arrays
        self._sign_b = np.array(c.sign_b, dtype=float)
        self._lam = np.array([c.lam1, c.lam2, c.lam3, c.lam4], dtype=float)
        self._u_min = np.array(c.u_min, dtype=float)
        self._u_max = np.array(c.u_max, dtype=float)
        self._f_lo, self._f_hi = output_range(c.output, c.f_max)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to the initial state (the same weights: the generator is re-seeded)."""
        c = self.config
        n = c.n
        self._rng = np.random.default_rng(c.seed)
        W1, b1, W2, b2 = init_params(self._rng, c.inputs, c.hidden, n, c.weight_init)
        self._s = {
            "theta": np.stack([np.array(c.a0, float), np.array(c.b0, float)], axis=1),
            "P": np.broadcast_to(c.p0 * np.eye(2), (n, 2, 2)).copy(),
            "nu_f": np.zeros(n),
            "W1": W1, "b1": b1, "W2": W2, "b2": b2,
            "K": np.zeros((4, n)),
            "y_hist": np.zeros((max(c.y_lags, 2), n)),
            "u_hist": np.zeros((max(c.u_lags, 2, c.input_delay), n)),
            "r_hist": np.zeros((c.input_delay, n)),
            "I_hist": np.zeros((c.input_delay, c.inputs)),
            "f0_buf": np.zeros((c.input_delay, n)),
            "e": np.zeros(n),
            "kp": np.zeros(n),
            "spr_ok": np.zeros(n),
            "u": np.zeros(n),
            "phi_hist": np.zeros((c.input_delay, 4, n)),
            "g": np.ones(n), "side": np.zeros(n), "left": np.zeros(n),
            "r_raw": np.zeros((2, n)), "r_fit": np.zeros((2, n)),
            "z": np.zeros(n), "zsat": np.zeros(n),
            "rq": np.ones(n), "rc": np.zeros((3, n)), "re": np.zeros((2, n)),
            "bm": np.ones(n), "bg": np.zeros((4, n)), "bz": np.ones(n), "be": np.zeros((1, n)), "rsat": np.zeros(n),
        }
        kp, ok = spr_gain(self._s["theta"][:, 0], self._s["theta"][:, 1], c.delta, c.kp_min, c.kp_max, c.pole_max)
        self._s["kp"], self._s["spr_ok"] = kp, ok.astype(float)
        self.t = 0
        self.adapt = True

    def get_state(self) -> dict:
        """The complete state as JSON-serialisable values (floats round-trip exactly)."""
        return stamped_state({k: v.tolist() for k, v in self._s.items()}, self, STATE_VERSION)

    def set_state(self, state: dict) -> None:
        """Restore a state from :meth:`get_state` (``ValueError`` as the core's ``set_state``)."""
        shapes = {k: f(self.config) for k, f in _STATE_ARRAYS.items()}
        new, t, adapt, rng = checked_state(state, self.config, STATE_VERSION, shapes)
        self._s, self.t, self.adapt, self._rng = new, t, adapt, rng

    def diagnostics(self) -> dict:
        """Per-channel diagnostics of the last sample (arrays of length n).

        Keys: ``a_hat``, ``b_hat``, ``f0_hat`` (the prediction for the next sample),
        ``kp``, ``k1`` .. ``k4``, ``e``, ``spr_ok``.
        """
        s = self._s
        return {
            "a_hat": s["theta"][:, 0].copy(), "b_hat": s["theta"][:, 1].copy(),
            "f0_hat": s["f0_buf"][-1].copy(), "kp": s["kp"].copy(),
            "k1": s["K"][0].copy(), "k2": s["K"][1].copy(),
            "k3": s["K"][2].copy(), "k4": s["K"][3].copy(),
            "e": s["e"].copy(), "spr_ok": s["spr_ok"].astype(bool),
        }

    # ----------------------------------------------------------------- inputs
    # ------------------------------------------------------------------- step
    def step(self, r, y) -> np.ndarray:
        """One sample: as :meth:`HyperstableController.step
        <controller_fmu.core.controller.HyperstableController.step>`."""
        n, lim = self.config.n, self.config.input_max
        r = np.array(checked_values(r, "r", n, lim))
        y = np.array(checked_values(y, "y", n, lim))
        c, s = self.config, self._s
        d = c.input_delay
        if self.t == 0:
            # plant taken as at rest before the first sample (so are the earlier network inputs)
            s["y_hist"][:] = y
            s["r_hist"][:] = r
            s["r_raw"][:] = r
            s["I_hist"][:] = np.concatenate([y, s["y_hist"][:c.y_lags - 1].ravel(), s["u_hist"][:c.u_lags].ravel()])
        r_in = r
        if c.ref_predict:
            # the set-point the control aims at: r extrapolated by d samples (D19)
            r, num, den = predict_reference(r_in, s["r_raw"][0], s["r_raw"][1], s["r_fit"][0], s["r_fit"][1],
                                            c.ref_forgetting, d)
            s["r_fit"], s["r_raw"] = np.stack([num, den]), np.stack([r_in, s["r_raw"][0]])
        y1, u1, u2, ud = s["y_hist"][0], s["u_hist"][0], s["u_hist"][1], s["u_hist"][d - 1]
        theta, P, K = s["theta"], s["P"], s["K"]
        W = (s["W1"], s["b1"], s["W2"], s["b2"])
        adapt = self.adapt and self.t > 0

        if adapt:
            # 1. RLS (eqs. 39-44): x = [y(t-1), u(t-d)],
            #    nu = Hs[y - x' theta - f0hat(t)], theta += k nu, P = (P - k x'P)/lam
            x = np.stack([y1, ud], axis=1)
            nu = y - (x * theta).sum(1) - s["f0_buf"][0]
            if c.hs_pole:
                nu = c.hs_pole * s["nu_f"] + (1.0 - c.hs_pole) * nu
                s["nu_f"] = nu
            theta, P = rls_correct(theta, P, x, nu, c.forgetting)
            P = bound_covariance(P, c.p_max, c.p0)
            # 2. projection: |a_hat| <= a_max, b_min <= sign_b b_hat <= b_max
            theta = project(theta, c.a_max, c.b_min, c.b_max, self._sign_b)
            # 3. teach the network (eqs. 28, 45): fd = y - a_hat y(t-1) - b_hat u(t-d)
            #    on the input I(t-d) whose prediction was f0hat(t)
            fd = y - theta[:, 0] * y1 - theta[:, 1] * ud
            W = train(W, s["I_hist"][d - 1], fd, c.eta, c.rho, c.train_passes, c.output, c.f_max)

        # 4. predict the modelling error of sample t+d (eq. 26):
        #    I(t) = [y(t) .. y(t-y_lags+1), u(t-1) .. u(t-u_lags)]
        I = np.concatenate([y, s["y_hist"][:c.y_lags - 1].ravel(), s["u_hist"][:c.u_lags].ravel()])
        f0_next = np.clip(forward(W, I, c.output, c.f_max)[1], -c.f_max, c.f_max)

        # 5. tracking error (eq. 7), and with d > 1 the error the control can still act on:
        #    y(t+d-1) predicted by the model with the inputs already applied
        e, e_aim = r_in - y, r - y
        a_hat, b_hat = theta[:, 0], theta[:, 1]
        y_pred = y
        for j in range(1, d):
            y_pred = a_hat * y_pred + b_hat * s["u_hist"][d - 1 - j] + s["f0_buf"][j]
        e_c = r - y_pred
        # 6. proportional gain from the SPR condition (eqs. 16-17)
        kp, spr_ok = spr_gain(a_hat, b_hat, c.delta, c.kp_min, c.kp_max, c.pole_max)
        if c.ring_backoff < 1.0 and self.adapt and self.t > 0:
            # the ringing guard (D22) on the causal error r_aim(t-d) - y(t)
            rc, re = s["rc"], s["re"]
            c0, c1, c2, e1, e2, s["rq"] = ring_update(s["r_hist"][d - 1] - y, rc[0], rc[1], rc[2], re[0], re[1],
                                                      s["rq"], c.ring_backoff, c.ring_recovery)
            s["rc"], s["re"] = np.stack([c0, c1, c2]), np.stack([e1, e2])
        if c.backoff < 1.0 or c.ring_backoff < 1.0:
            # scaled by the limit-cycle guard (D17) and the ringing guard (D22)
            scale = (s["g"] if c.backoff < 1.0 else 1.0) * (s["rq"] if c.ring_backoff < 1.0 else 1.0)
            kp = guarded_gain(kp, a_hat, b_hat, scale, c.kp_min, c.kp_max)
            spr_ok = 1.0 + b_hat * kp > np.abs(a_hat)
        # 7. adaptive gains (eqs. 18-22), l = sign(b_hat)
        phi = np.stack([r, s["r_hist"][0], u1 - u2, f0_next])
        if c.causal_adaptation:
            # phi(t-d) with eps(t) = r(t-d) - y(t) (none at t = 0)
            phi_a, e_a = s["phi_hist"][d - 1], (s["r_hist"][d - 1] - y) if self.t > 0 else np.zeros(c.n)
        else:
            phi_a, e_a = phi, e_aim
        # the smoothness of the reference (D19's c; 0 without the prediction)
        smooth = smoothness(s["r_fit"][0], s["r_fit"][1]) if c.ref_predict else np.zeros(c.n)
        rate = None
        if c.rate_boost > 1.0 and self.adapt:
            # the adaptive rate of the gains (D23)
            s["bg"], s["bm"] = boost_update(phi_a * e_a, s["bg"], s["bm"], c.rate_boost)
            rate = boosted(s["bm"], smooth)
        K_new = adapt_gains(K, phi_a, e_a, np.sign(b_hat), self._lam, c.leakage,
                            c.dead_zone, c.k_max, c.normalize, c.sign_projection,
                            (c.k3_min, c.k3_max), b_hat, c.k_scale, rate) if self.adapt else K
        # the leaky integral of the causal error r_aim(t-d) - y(t) (D21; none at t = 0), frozen
        # while the last sample saturated on the side it pushes to
        z = None
        if c.integral:
            if self.t > 0:
                gain = c.integral
                if c.integral_boost > 1.0:
                    # the adaptive rate of the integral (D23)
                    s["be"], s["bz"] = boost_update((s["r_hist"][d - 1] - y)[None], s["be"], s["bz"], c.integral_boost)
                    gain = c.integral * boosted(s["bz"], smooth)
                s["z"] = integral_update(s["z"], s["r_hist"][d - 1] - y, b_hat, s["g"], s["zsat"], gain,
                                         c.integral_leak, self._u_min, self._u_max, c.anti_windup)
            z = s["z"]
        # 8. control law (eqs. 8-10) plus z, limited to [u_min, u_max]
        if c.anti_windup and self.adapt:
            # anti-windup (D13, D18): the adaptive step undone beyond the limits (the leakage
            # kept, so a limit cycle cannot freeze the gains), or the part reaching the limit kept
            K_old = (1.0 - c.leakage) * K
            K_new, u, sat = limit_step(kp, e_c, K_old, K_new, phi, self._u_min, self._u_max, c.windup_partial, z)
        else:
            u_free = control_law(kp, e_c, K_new, phi, z)
            u = np.clip(u_free, self._u_min, self._u_max)
            sat = np.sign(u_free - u)
        if c.backoff < 1.0 and self.adapt:
            # the limit-cycle guard (D17): back off kp at each reversal of the saturation
            # (not at a reversal the set-point made: D24)
            s["g"], s["side"], s["left"], s["rsat"] = backoff_update(s["g"], s["side"], s["left"], sat, c.backoff,
                                                                     c.backoff_window, c.backoff_recovery, r_in, e,
                                                                     s["rsat"], c.reversal_excuse)

        # advance the histories
        s["y_hist"] = np.concatenate([y[None], s["y_hist"][:-1]])
        s["u_hist"] = np.concatenate([u[None], s["u_hist"][:-1]])
        s["r_hist"] = np.concatenate([r[None], s["r_hist"][:-1]])
        s["I_hist"] = np.concatenate([I[None], s["I_hist"][:-1]])
        s["f0_buf"] = np.concatenate([s["f0_buf"][1:], f0_next[None]])
        s["phi_hist"] = np.concatenate([phi[None], s["phi_hist"][:-1]])
        s.update(theta=theta, P=P, K=K_new, e=e, kp=kp, spr_ok=spr_ok.astype(float), u=u, zsat=sat.astype(float))
        s["W1"], s["b1"], s["W2"], s["b2"] = W
        self.t += 1
        return u.copy()
