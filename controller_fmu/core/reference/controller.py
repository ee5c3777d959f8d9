"""The reference controller: the functions of :mod:`.estimate` and :mod:`.control` composed in
the order of one sample of ``docs/algorithm.md``, with the state they carry from sample to sample."""
from __future__ import annotations

import numpy as np

from ..config import ControllerConfig
from ..network import init_params, train
from ..settings import SIGNALS, STATE_VERSION
from ..state import checked_state, checked_values, stamped_state
from .control import (adapt_gains, backoff_update, boost_update, boosted, control_errors, control_law, guarded_gain,
                      integral_update, limit_step, ring_update, spr_gain)
from .supervise import (BANK_FILTER, CONSERVATIVE, DELAY_RATIO, DWELL, EXCITE, FLIP_MIN, FLIP_ON, FLIP_POLE, FULL,
                        OUTSIDE, SETTLE, bank_reset, bank_select, bank_update, check_state, conservative_gain, conservative_law, failed,
                        flip_recent, flipped, stands_out, with_failed)
from .estimate import (bound_covariance, network_input, predict_modelling_error, predict_reference,
                       prediction_error, project, rls_correct, smoothness, training_target)

__all__ = ["ReferenceController"]

#: The arrays of the state, in the paper's symbols (not the fast layout that ``settings.toml``
#: declares for the core and the C block; under the same version), with their shapes as
#: functions of the settings.  The histories:
#: ``y_hist[j] = y(t-1-j)``, ``u_hist[j] = u(t-1-j)``, ``r_hist[j] = r_aim(t-1-j)``,
#: ``I_hist[j] = I(t-1-j)``, ``phi_hist[j] = phi(t-1-j)``, ``f0_buf[D-1-j]`` the network's
#: prediction made at ``t-1-j``, so ``f0_buf[D-d+j] = f0hat(t+j)`` (``D = depth(c)``, ``d`` the delay in use).
_STATE_ARRAYS = {
    "theta": lambda c: (c.n, 2), "P": lambda c: (c.n, 2, 2), "nu_f": lambda c: (c.n,),      # step 1, D15
    "W1": lambda c: (c.hidden, c.inputs), "b1": lambda c: (c.hidden,),                       # the network
    "W2": lambda c: (c.n, c.hidden), "b2": lambda c: (c.n,),
    "K": lambda c: (4, c.n),                                                                  # step 7
    "y_hist": lambda c: (max(c.y_lags, 2), c.n), "u_hist": lambda c: (max(c.u_lags, 2, depth(c)), c.n),
    "r_hist": lambda c: (depth(c), c.n), "I_hist": lambda c: (depth(c), c.inputs),
    "f0_buf": lambda c: (depth(c), c.n), "phi_hist": lambda c: (depth(c), 4, c.n),
    "e": lambda c: (c.n,), "kp": lambda c: (c.n,), "spr_ok": lambda c: (c.n,), "u": lambda c: (c.n,),
    "g": lambda c: (c.n,), "side": lambda c: (c.n,), "left": lambda c: (c.n,), "rsat": lambda c: (c.n,),  # D17, D24
    "r_raw": lambda c: (2, c.n), "r_fit": lambda c: (2, c.n),                                 # D19
    "z": lambda c: (c.n,), "zsat": lambda c: (c.n,),                                          # D21
    "rq": lambda c: (c.n,), "rc": lambda c: (3, c.n), "re": lambda c: (2, c.n),               # D22
    "bm": lambda c: (c.n,), "bg": lambda c: (4, c.n), "bz": lambda c: (c.n,), "be": lambda c: (1, c.n),  # D23
    "mode": lambda c: (c.n,), "dl": lambda c: (c.n,), "failed": lambda c: (c.n,), "since": lambda c: (c.n,),  # D25
    "flip": lambda c: (c.n,), "sel": lambda c: (c.n,), "lead": lambda c: (c.n,), "held": lambda c: (c.n,),
    "ex": lambda c: (c.n,), "flo": lambda c: (c.n,), "fhi": lambda c: (c.n,), "rlo": lambda c: (c.n,),
    "rhi": lambda c: (c.n,),
    "bank_theta": lambda c: (depth(c), c.n, 3), "bank_P": lambda c: (depth(c), c.n, 3, 3),
    "bank_J": lambda c: (depth(c), c.n),
}


def depth(c: ControllerConfig) -> int:
    """The depth of the histories a delay reads, ``max(input_delay, delay_max)``: the largest
    delay the supervisor (D25) may put in use, and the number of the bank's models."""
    return max(c.input_delay, c.delay_max)


class ReferenceController:
    """The controller of ``docs/algorithm.md`` as the plain composition of its steps.

    The same settings and interface as :class:`~controller_fmu.core.controller.HyperstableController`
    (``step``, ``diagnostics``, ``get_state``, ``set_state``, ``reset``, ``adapt``) and the same
    numbers to rounding: the statement of the algorithm the fast steps are tested against.

    Parameters
    ----------
    config : ControllerConfig, optional
        Settings; ``ControllerConfig.default(2)`` when omitted.
    """

    def __init__(self, config: ControllerConfig | None = None):
        self.config = c = config if config is not None else ControllerConfig.default(2)
        # constant per-channel settings as arrays
        self._sign_b = np.array(c.sign_b, dtype=float)
        self._lam = np.array([c.lam1, c.lam2, c.lam3, c.lam4], dtype=float)
        self._u_min = np.array(c.u_min, dtype=float)
        self._u_max = np.array(c.u_max, dtype=float)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to the initial state (the same weights: the generator is re-seeded)."""
        c = self.config
        self._rng = np.random.default_rng(c.seed)
        shapes = {k: f(c) for k, f in _STATE_ARRAYS.items()}
        s = {k: np.zeros(shape) for k, shape in shapes.items()}
        s["W1"], s["b1"], s["W2"], s["b2"] = init_params(self._rng, c.inputs, c.hidden, c.n, c.weight_init)
        s["theta"] = np.stack([np.array(c.a0, float), np.array(c.b0, float)], axis=1)
        s["P"] = np.broadcast_to(c.p0 * np.eye(2), (c.n, 2, 2)).copy()
        for key in ("g", "rq", "bm", "bz"):          # the scales and multipliers start at 1
            s[key] = np.ones(c.n)
        kp, ok = spr_gain(s["theta"][:, 0], s["theta"][:, 1], c.delta, c.kp_min, c.kp_max, c.pole_max)
        s["kp"], s["spr_ok"] = kp, ok.astype(float)
        s["dl"][:], s["sel"][:] = c.input_delay, c.input_delay                    # D25
        s["bank_theta"], s["bank_P"], s["bank_J"] = bank_reset(depth(c), c.n)
        self._s = s
        self.t = 0
        self.adapt = True

    def get_state(self) -> dict:
        """The complete state as JSON-serialisable values (floats round-trip exactly)."""
        return stamped_state({k: v.tolist() for k, v in self._s.items()}, self, STATE_VERSION)

    def set_state(self, state: dict) -> None:
        """Restore a state from :meth:`get_state` (``ValueError`` as the core's ``set_state``)."""
        shapes = {k: f(self.config) for k, f in _STATE_ARRAYS.items()}
        new, t, adapt, rng = checked_state(state, self.config, STATE_VERSION, shapes)
        check_state(new, depth(self.config), bool(self.config.delay_max))
        self._s, self.t, self.adapt, self._rng = new, t, adapt, rng

    def diagnostics(self) -> dict:
        """Per-channel diagnostics of the last sample (arrays of length n): the signals of
        ``settings.toml`` but ``u``, as the core's."""
        s = self._s
        values = {"e": s["e"], "a_hat": s["theta"][:, 0], "b_hat": s["theta"][:, 1], "f0_hat": s["f0_buf"][-1],
                  "kp": s["kp"], "k1": s["K"][0], "k2": s["K"][1], "k3": s["K"][2], "k4": s["K"][3],
                  "spr_ok": s["spr_ok"].astype(bool), **self.supervision()}
        return {g.name: values[g.name].copy() for g in SIGNALS[1:]}

    # ------------------------------------------------------------------- step
    def step(self, r, y) -> np.ndarray:
        """One sample: as :meth:`HyperstableController.step
        <controller_fmu.core.controller.HyperstableController.step>`."""
        c, s = self.config, self._s
        r_in = np.array(checked_values(r, "r", c.n, c.input_max))
        y = np.array(checked_values(y, "y", c.n, c.input_max))
        if self.t == 0:
            self._at_rest(r_in, y)
        # the set-point the control aims at: r extrapolated by d samples (D19)
        r = self._aim(r_in) if c.ref_predict else r_in
        theta, P, W = s["theta"], s["P"], (s["W1"], s["b1"], s["W2"], s["b2"])
        if self.adapt and self.t > 0:
            theta, P, W = self._estimate(y, theta, P, W)                                      # steps 1-3
        I = network_input(y, s["y_hist"], s["u_hist"], c.y_lags, c.u_lags)                   # step 4
        f0_next = predict_modelling_error(W, I, c.output, c.f_max)
        e, e_aim, e_p = control_errors(r_in, r, y, theta, s["u_hist"], self._f0_ahead(), self._d())  # step 5
        kp, spr_ok = self._gain(theta, y)                                                     # step 6
        # the regressor of the adaptive gains: phi = [r, r(t-1), du(t-1), f0hat(t+d)]
        phi = np.stack([r, s["r_hist"][0], s["u_hist"][0] - s["u_hist"][1], f0_next])
        K_new = self._adapt(phi, e_aim, theta[:, 1], y)                                       # step 7
        z = self._integral(theta[:, 1], y) if c.integral else None                            # step 7b
        K_new, u, sat = self._limited_law(kp, e_p, K_new, phi, z)                             # step 8
        if c.backoff < 1.0 and self.adapt:
            # the limit-cycle guard (D17): back off kp at each reversal of the saturation
            # (not at a reversal the set-point made: D24)
            s["g"], s["side"], s["left"], s["rsat"] = backoff_update(s["g"], s["side"], s["left"], sat, c.backoff,
                                                                     c.backoff_window, c.backoff_recovery, r_in, e,
                                                                     s["rsat"], c.reversal_excuse)
        if c.delay_max:
            u = self._supervise(r_in, y, u, theta, P, K_new)                                   # D25
        self._advance(y, u, r, I, f0_next, phi)
        s.update(theta=theta, P=P, K=K_new, e=e, kp=kp, spr_ok=spr_ok.astype(float), u=u, zsat=sat.astype(float))
        s["W1"], s["b1"], s["W2"], s["b2"] = W
        self.t += 1
        return u.copy()

    def _d(self) -> int:
        """The delay in use (``input_delay`` unless the supervisor, D25, switched it)."""
        return int(self._s["dl"][0]) if self.config.delay_max else self.config.input_delay

    def _f0_ahead(self) -> np.ndarray:
        """``f0hat(t) .. f0hat(t+d-1)``, the network's predictions for this sample on."""
        return self._s["f0_buf"][depth(self.config) - self._d():]

    def supervision(self) -> dict:
        """The supervisor's signals (D25) after the last sample, as the core's :meth:`supervision
        <controller_fmu.core.controller.HyperstableController.supervision>`."""
        d = self._d() if self.config.delay_max else self.config.input_delay
        return {"mode": self._s["mode"].astype(np.int64), "delay": np.full(self.config.n, d, dtype=np.int64)}

    def _supervise(self, r_in: np.ndarray, y: np.ndarray, u: np.ndarray, theta: np.ndarray, P: np.ndarray,
                   K: np.ndarray) -> np.ndarray:
        """D25 after step 8: the conservative law in modes 1 and 2, then (adapting, ``t > 0``)
        the bank one sample on and the transitions; ``theta``, ``P``, ``K`` (the sample's new
        estimates and gains) are changed in place by a switch.  Returns the ``u`` applied."""
        c, s = self.config, self._s
        u_hist, sb = s["u_hist"], self._sign_b
        bank = s["bank_theta"]
        n_ch = np.arange(c.n)
        sel = s["sel"].astype(int)
        model = bank[sel - 1, n_ch]                       # the selected model of each channel
        ki = conservative_gain(model[:, 0], model[:, 1], sel, sb)
        u = np.where(s["mode"] > FULL, conservative_law(u_hist[0], ki, sb, r_in - y, self._u_min, self._u_max), u)
        # the countdowns of the limits reached move on every sample (before the bank, as the C step)
        s["flo"], s["fhi"], s["rlo"], s["rhi"] = flip_recent(u, s["flo"], s["fhi"], s["rlo"], s["rhi"], r_in,
                                                             self._u_min, self._u_max)
        if not (self.adapt and self.t > 0):
            return u
        # the excitation: the bank learns only while the loop is excited
        du = (u - u_hist[0]) / (self._u_max - self._u_min)
        s["ex"] = BANK_FILTER * s["ex"] + (1.0 - BANK_FILTER) * du * du
        excited = s["ex"] >= EXCITE
        theta_b, P_b, J_b = bank_update(bank, s["bank_P"], s["bank_J"], y, s["y_hist"][0], u_hist)
        s["bank_theta"] = np.where(excited[None, :, None], theta_b, bank)
        s["bank_P"] = np.where(excited[None, :, None, None], P_b, s["bank_P"])
        s["bank_J"] = np.where(excited[None, :], J_b, s["bank_J"])
        s["sel"], s["lead"], s["held"] = bank_select(s["bank_J"], s["sel"], s["lead"], s["held"])
        # D19's smoothness of the set-point (1 without ref_predict: no step is known, none excused)
        smooth = smoothness(s["r_fit"][0], s["r_fit"][1]) if c.ref_predict else np.ones(c.n)
        hit = flipped(s["flo"], s["fhi"], s["rlo"], s["rhi"], r_in, r_in - y, c.reversal_excuse, smooth)
        s["since"] = s["since"] + 1.0
        s["flip"] = np.where(s["mode"] == FULL, FLIP_POLE * s["flip"] + (1.0 - FLIP_POLE) * hit, s["flip"])
        for i in range(c.n):
            u[i] = self._transition(i, u[i], theta, P, K)
        return u

    def _transition(self, i: int, u: float, theta: np.ndarray, P: np.ndarray, K: np.ndarray) -> float:
        """D25's transitions of channel ``i`` (see ``docs/algorithm.md``); returns its ``u``."""
        c, s = self.config, self._s
        d, k, J = self._d(), int(s["sel"][i]), s["bank_J"][:, i]
        if s["mode"][i] == FULL:
            if (k != d and k < depth(c) - 1 and not failed(s["failed"][i], k) and s["held"][i] >= SETTLE
                    and J[k - 1] < DELAY_RATIO * J[d - 1] and s["ex"][i] >= EXCITE
                    and stands_out(J, k, depth(c))):
                # evidence (2): another delay explains the data far better -- switch, warm
                self._switch(i, k, theta, P)
            elif s["since"][i] >= FLIP_MIN and s["flip"][i] >= FLIP_ON:
                # evidence (1): the limit cycle -- the conservative law, from mid-range
                s["failed"][i] = with_failed(s["failed"][i], d)
                s["mode"][i], s["since"][i], s["flip"][i] = CONSERVATIVE, 0.0, 0.0
                return 0.5 * (self._u_min[i] + self._u_max[i])
        elif s["mode"][i] == CONSERVATIVE and s["since"][i] >= DWELL and s["held"][i] >= SETTLE:
            # clean: not one of the bank's two longest delays (its guard), or one that stands out
            clean = k < depth(c) - 1 or stands_out(J, k, depth(c))
            if failed(s["failed"][i], k) or (not clean and s["ex"][i] < EXCITE):
                # the bank settled on a delay that failed, or on its edge with the loop too still
                # for it to learn more: no delay it holds fits -- for good
                s["mode"][i] = OUTSIDE
                s["since"][i] = 0.0
            elif clean:                      # else wait
                # back to full adaptation with the bank's delay, the adaptive parts afresh
                self._switch(i, k, theta, P)
                s["mode"][i] = FULL
                K[:, i] = 0.0
                s["z"][i], s["g"][i], s["rq"][i], s["bm"][i], s["bz"][i] = 0.0, 1.0, 1.0, 1.0, 1.0
        return u

    def _switch(self, i: int, k: int, theta: np.ndarray, P: np.ndarray) -> None:
        """Delay ``k`` in use (for every channel: the network's training input is shared), channel
        ``i``'s ``a_hat, b_hat`` from the bank's model of ``k`` (projected) with ``P = p0 I``."""
        c, s = self.config, self._s
        # the delay the loop leaves failed for every channel (one delay for all: a channel that
        # wants another cannot take the loop back, which would switch to and fro for ever)
        d = self._d()
        for j in range(c.n):
            s["failed"][j] = with_failed(s["failed"][j], d)
        s["dl"][:] = k
        theta[i] = project(s["bank_theta"][k - 1, i, :2], c.a_max, c.b_min, c.b_max, self._sign_b[i])
        P[i] = c.p0 * np.eye(2)
        s["since"][i], s["flip"][i] = 0.0, 0.0

    def _at_rest(self, r: np.ndarray, y: np.ndarray) -> None:
        """D3: before the first sample the plant is taken as at rest (so are the earlier network
        inputs): ``y(-1) = .. = y(0)``, ``u(-1) = .. = 0``, ``r(-1) = r(0)``."""
        c, s = self.config, self._s
        s["y_hist"][:] = y
        s["r_hist"][:] = r
        s["r_raw"][:] = r
        s["I_hist"][:] = network_input(y, s["y_hist"], s["u_hist"], c.y_lags, c.u_lags)

    def _aim(self, r: np.ndarray) -> np.ndarray:
        """D19: ``r_hat(t)``, with the fit of the reference's increments advanced."""
        c, s = self.config, self._s
        r_hat, num, den = predict_reference(r, s["r_raw"][0], s["r_raw"][1], s["r_fit"][0], s["r_fit"][1],
                                            c.ref_forgetting, self._d())
        s["r_fit"], s["r_raw"] = np.stack([num, den]), np.stack([r, s["r_raw"][0]])
        return r_hat

    def _estimate(self, y: np.ndarray, theta: np.ndarray, P: np.ndarray, W: tuple) -> tuple:
        """Steps 1-3 (``t > 0``, adapting): RLS, projection, training of the network."""
        c, s = self.config, self._s
        d = self._d()
        y1, ud = s["y_hist"][0], s["u_hist"][d - 1]
        # 1. RLS (eqs. 39-44) on x = [y(t-1), u(t-d)], nu = Hs[y - x' theta - f0hat(t)], P bounded (D7)
        x = np.stack([y1, ud], axis=1)
        nu = prediction_error(y, x, theta, self._f0_ahead()[0], s["nu_f"], c.hs_pole)
        if c.hs_pole:
            s["nu_f"] = nu
        theta, P = rls_correct(theta, P, x, nu, c.forgetting)
        P = bound_covariance(P, c.p_max, c.p0)
        # 2. projection: |a_hat| <= a_max, b_min <= sign_b b_hat <= b_max
        theta = project(theta, c.a_max, c.b_min, c.b_max, self._sign_b)
        # 3. teach the network (eqs. 28, 45) on the input I(t-d) whose prediction was f0hat(t)
        fd = training_target(y, theta, y1, ud)
        W = train(W, s["I_hist"][d - 1], fd, c.eta, c.rho, c.train_passes, c.output, c.f_max)
        return theta, P, W

    def _gain(self, theta: np.ndarray, y: np.ndarray) -> tuple:
        """Step 6: the SPR gain (eqs. 16-17, D5, D6), scaled by the guards D17 and D22."""
        c, s = self.config, self._s
        a_hat, b_hat = theta[:, 0], theta[:, 1]
        kp, spr_ok = spr_gain(a_hat, b_hat, c.delta, c.kp_min, c.kp_max, c.pole_max)
        if c.ring_backoff < 1.0 and self.adapt and self.t > 0:
            # the ringing guard (D22) on the causal error r_aim(t-d) - y(t)
            rc, re = s["rc"], s["re"]
            c0, c1, c2, e1, e2, s["rq"] = ring_update(s["r_hist"][self._d() - 1] - y, rc[0], rc[1], rc[2],
                                                      re[0], re[1], s["rq"], c.ring_backoff, c.ring_recovery)
            s["rc"], s["re"] = np.stack([c0, c1, c2]), np.stack([e1, e2])
        if c.backoff < 1.0 or c.ring_backoff < 1.0:
            # scaled by the limit-cycle guard (D17) and the ringing guard (D22)
            scale = (s["g"] if c.backoff < 1.0 else 1.0) * (s["rq"] if c.ring_backoff < 1.0 else 1.0)
            kp = guarded_gain(kp, a_hat, b_hat, scale, c.kp_min, c.kp_max)
            spr_ok = 1.0 + b_hat * kp > np.abs(a_hat)
        return kp, spr_ok

    def _smoothness(self) -> np.ndarray:
        """D19's ``c`` of the reference, the factor of D23's rates (0 without the prediction)."""
        s = self._s
        return smoothness(s["r_fit"][0], s["r_fit"][1]) if self.config.ref_predict else np.zeros(self.config.n)

    def _adapt(self, phi: np.ndarray, e_aim: np.ndarray, b_hat: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Step 7: the adaptive gains (eqs. 18-22, D1, D8-D12) at D23's rate; the gains kept
        while ``adapt`` is off."""
        c, s = self.config, self._s
        if not self.adapt:
            return s["K"]
        if c.causal_adaptation:
            # D1: phi(t-d) with eps(t) = r(t-d) - y(t) (none at t = 0)
            phi_a = s["phi_hist"][self._d() - 1]
            e_a = (s["r_hist"][self._d() - 1] - y) if self.t > 0 else np.zeros(c.n)
        else:
            phi_a, e_a = phi, e_aim
        rate = None
        if c.rate_boost > 1.0:
            # the adaptive rate of the gains (D23)
            s["bg"], s["bm"] = boost_update(phi_a * e_a, s["bg"], s["bm"], c.rate_boost)
            rate = boosted(s["bm"], self._smoothness())
        return adapt_gains(s["K"], phi_a, e_a, np.sign(b_hat), self._lam, c.leakage, c.dead_zone, c.k_max,
                           c.normalize, c.sign_projection, (c.k3_min, c.k3_max), b_hat, c.k_scale, rate)

    def _integral(self, b_hat: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Step 7b: D21's leaky integral of the causal error ``r_aim(t-d) - y(t)`` (none at
        ``t = 0``), at D23's rate, frozen while the last sample saturated on the side it pushes to."""
        c, s = self.config, self._s
        if self.t > 0:
            e_c = s["r_hist"][self._d() - 1] - y
            gain = c.integral
            if c.integral_boost > 1.0:
                # the adaptive rate of the integral (D23)
                s["be"], s["bz"] = boost_update(e_c[None], s["be"], s["bz"], c.integral_boost)
                gain = c.integral * boosted(s["bz"], self._smoothness())
            s["z"] = integral_update(s["z"], e_c, b_hat, s["g"], s["zsat"], gain, c.integral_leak,
                                     self._u_min, self._u_max, c.anti_windup)
        return s["z"]

    def _limited_law(self, kp: np.ndarray, e_p: np.ndarray, K_new: np.ndarray, phi: np.ndarray, z) -> tuple:
        """Step 8: the control law (eqs. 8-10) plus ``z``, limited to ``[u_min, u_max]``; with
        anti-windup (D13, D18) the adaptive step undone beyond the limits (the leakage kept, so a
        limit cycle cannot freeze the gains), or the part reaching the limit kept.

        Returns the gains kept, ``u`` and ``sat`` (+1/-1: ``u`` of the full step above/below the limits).
        """
        c = self.config
        if c.anti_windup and self.adapt:
            K_old = (1.0 - c.leakage) * self._s["K"]
            return limit_step(kp, e_p, K_old, K_new, phi, self._u_min, self._u_max, c.windup_partial, z)
        u_free = control_law(kp, e_p, K_new, phi, z)
        u = np.clip(u_free, self._u_min, self._u_max)
        return K_new, u, np.sign(u_free - u)

    def _advance(self, y, u, r, I, f0_next, phi) -> None:
        """The histories one sample on."""
        s = self._s
        s["y_hist"] = np.concatenate([y[None], s["y_hist"][:-1]])
        s["u_hist"] = np.concatenate([u[None], s["u_hist"][:-1]])
        s["r_hist"] = np.concatenate([r[None], s["r_hist"][:-1]])
        s["I_hist"] = np.concatenate([I[None], s["I_hist"][:-1]])
        s["f0_buf"] = np.concatenate([s["f0_buf"][1:], f0_next[None]])
        s["phi_hist"] = np.concatenate([phi[None], s["phi_hist"][:-1]])
