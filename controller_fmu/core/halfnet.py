"""The network of :class:`~controller_fmu.core.controller.HyperstableController`, in
the form its step uses: half weights with the thresholds folded in.

``W1h = [W1, b1 / c] / 2`` acting on ``Ia = [I, c]`` and ``W2h = [W2, b2 / c] / 2``
acting on ``Oa = [O, c]``, with ``c = sqrt(rho / eta)``: then
``sigma(W1 I + b1) = (1 + tanh(W1h Ia)) / 2`` is one product and one tanh, the
bipolar output is ``f_max tanh(W2h Oa)``, and a back-propagation step updates
weights (rate ``eta``) and thresholds (rate ``rho``) with one outer product per
layer.  The same network as :mod:`.network` (eqs. 29-38), checked against it.

The class is a mixin: it works on the controller's attributes ``_W1h``, ``_W2h``,
``_Ia``, ``_tanh``, ``_Oa``, ``_cache``, ``_m``, ``_n`` and ``config``.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["HalfWeightNetwork"]


class HalfWeightNetwork:
    """Forward pass and training of the half-weight network (a mixin)."""

    def _forward(self, Ia=None):
        """Network output on the input ``Ia`` (default: the current input buffer)
        (eqs. 29-32), a list of ``n`` floats (the linear unit's clipped to ``+-f_max``).

        Leaves the pre-activation ``h``, the hidden ``tanh`` and ``Oa`` in the work
        buffers: with ``input_delay = 1`` the first training pass of the next sample
        runs on the same input with the same weights and reuses them.
        """
        c, t, Oa = self.config, self._tanh, self._Oa
        # O = sigma(W1 I + b1) = (1 + tanh(W1h [I, c])) / 2
        h = np.dot(self._W1h, self._Ia if Ia is None else Ia)
        np.tanh(h, out=t)
        O = Oa[:-1]
        np.multiply(t, 0.5, out=O)
        O += 0.5
        # f = out(W2 O + b2) = out(2 W2h [O, c])
        z = np.dot(self._W2h, Oa)
        self._cache = (h, z)
        if c.output == "bipolar":
            # f_max (2 sigma - 1) = f_max tanh(net / 2); Python floats are cheaper for few channels
            if self._n <= 4:
                return [c.f_max * math.tanh(x) for x in z.tolist()]
            return (c.f_max * np.tanh(z)).tolist()
        if c.output == "sigmoid":
            return (c.f_max * (0.5 + 0.5 * np.tanh(z))).tolist()
        # linear: unbounded unit, clipped to [-f_max, f_max] where it is used
        return np.minimum(np.maximum(2.0 * z, -c.f_max), c.f_max).tolist()

    def _train(self, target_l: list, Ia=None) -> None:
        """``train_passes`` back-propagation steps (eqs. 33-38) on the half weights.

        All passes see the same input ``Ia``, so the passes' input-to-hidden
        updates ``W1h += g_s [I, c]'`` add up to one: they are accumulated in
        ``acc = sum g_s`` and applied once, and pass ``s`` gets its pre-activation as
        ``h_0 + acc |[I, c]|^2`` instead of a new product.  The first pass reuses the
        forward values of the last prediction (same input, same weights); with an
        explicit ``Ia`` (the input of ``input_delay`` samples ago) it runs its own.
        """
        c = self.config
        eta_half = 0.5 * c.eta
        kind, f_max = c.output, c.f_max
        W1h, W2h, t, Oa = self._W1h, self._W2h, self._tanh, self._Oa
        O = Oa[:-1]
        W2m = W2h[:, :self._m]
        if Ia is not None:
            self._forward(Ia)
        else:
            Ia = self._Ia
            if self._cache is None:
                self._forward()
        h0, z = self._cache
        acc = None
        small = self._n <= 4
        gk = eta_half * 0.5 * f_max
        target = None if small and kind == "bipolar" else np.array(target_l)
        for s in range(c.train_passes):
            if s:
                # forward (eqs. 29-32) with W1h + acc [I, c]': h = h0 + acc |[I, c]|^2
                if s == 1:
                    ss = float(np.dot(Ia, Ia))
                np.tanh(h0 + acc * ss, out=t)
                np.multiply(t, 0.5, out=O)
                O += 0.5
                z = np.dot(W2h, Oa)
            # delta_k = f'(net) (f_kd - f)   -- eq. 37; edk = (eta / 2) delta_k
            if kind == "bipolar" and small:
                # the same with Python floats: cheaper than six numpy calls on n <= 4 values
                tl = [math.tanh(x) for x in z.tolist()]
                edk = np.array([(1.0 - ta * ta) * (tg - f_max * ta) * gk for ta, tg in zip(tl, target_l)])
            elif kind == "bipolar":
                # f = f_max tau, tau = tanh(z): f' = (f_max / 2) (1 - tau^2)
                tau = np.tanh(z)
                err = target - tau if f_max == 1.0 else target - f_max * tau
                edk = (1.0 - tau * tau) * err
                edk *= eta_half * 0.5 * f_max
            elif kind == "sigmoid":
                f = f_max * (0.5 + 0.5 * np.tanh(z))
                edk = f * (1.0 - f / f_max) * (target - f)
                edk *= eta_half
            else:
                edk = target - 2.0 * z
                edk *= eta_half
            # delta_j = O (1 - O) sum_k delta_k W_kj = (1 - t^2) / 2 (delta_k @ W2h)   -- eq. 38
            # so (eta / 2) delta_j = (1 - t^2) / 2 (edk @ W2h), taken before W2h changes
            edj = (1.0 - t * t) * np.dot(edk, W2m)
            # W_kj += eta delta_k O_j, beta_k += rho delta_k  (half weights: eta / 2)   -- eqs. 34, 36
            W2h += edk[:, None] * Oa
            edj *= 0.5
            acc = edj if acc is None else acc + edj
        # W_jp += eta delta_j I_p, beta_j += rho delta_j  (half weights: eta / 2)   -- eqs. 33, 35
        W1h += acc[:, None] * Ia
        self._cache = None

