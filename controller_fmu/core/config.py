"""Every setting of the hyperstable controller, validated at construction.

The settings follow ``docs/algorithm.md`` (the project's account of the algorithm).  Two
presets make the choice of safeguards visible:

``ControllerConfig.paper(n)``
    The paper's section-5 numbers with the minimum of safeguards that lets the
    algorithm run at all: projection of ``a_hat``/``b_hat`` (without it ``b_hat``
    crosses zero within ten samples and the gain explodes), a bounded
    covariance, and limits far outside the working range.  The network output is
    the paper's plain sigmoid.

``ControllerConfig.default(n)``
    The tuned default, one set of numbers for every plant (chosen on five
    plants of different kinds, none tuned alone): forgetting 0.99; SPR margin
    ``delta = 1``, which makes the proportional term the one-step dead-beat gain
    ``|a_hat| / b_hat``; adaptation rates fifty times the paper's with the
    *normalised* adaptive law (steps divided by ``1 + |phi|^2``, so that large
    signals cannot drive the gains away: without it the Narendra benchmark
    falls into a limit cycle at the output limits, and the quadruple tank
    sits at three times the floor), ``lam4`` 1500 times the paper's (so
    that ``k4`` reaches ``-1/b`` and the network's estimate is used); projection
    of ``k1``/``k4`` onto their known signs and of ``k3`` into the range where the
    control law's own recursion in ``u`` is stable; 16 hidden units learning at
    ``eta = 0.15``, a bipolar network output bounded by ``f_max = 1``; output limits
    of +-5 with anti-windup; gains bounded by 100 and ``k1``, ``k4`` by ``1.5 / |b_hat|``
    (their ideal values are ``+-1/b``); the proportional gain kept stabilising
    (``|a_hat - b_hat kp| <= 0.5``).  Checked beyond the scenarios on first- and
    second-order, unstable, oscillatory (``a < 0``), high-gain (``b = 5``) and noisy
    plants; plants with more than one sample of input delay are outside the
    model (``d = 1``) and end in a limit cycle at the output limits.

Each setting beyond the paper's is a design decision of ``docs/algorithm.md``
(the section "Design decisions", D1-D24), where the failure it prevents is stated
once.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np

__all__ = ["ControllerConfig", "in_range", "PER_CHANNEL_FIELDS", "OUTPUT_KINDS", "OUTPUT_CODES", "BOOL_FIELDS", "PRESETS"]

#: Network output kinds: ``bipolar`` is ``f_max (2 sigma - 1)``, ``sigmoid`` the
#: paper's ``f_max sigma`` in ``(0, f_max)``, ``linear`` an unbounded unit whose
#: value is clipped to ``[-f_max, f_max]`` where it is used.
OUTPUT_KINDS = ("bipolar", "sigmoid", "linear")

#: Integer codes of the output kinds (their index), for the FMU parameter ``output``.
OUTPUT_CODES = {kind: code for code, kind in enumerate(OUTPUT_KINDS)}

#: Settings that hold one value per channel (tuples of length ``n``).
PER_CHANNEL_FIELDS = (
    "a0", "b0", "sign_b", "lam1", "lam2", "lam3", "lam4", "u_min", "u_max",
)


def _meta(description: str, unit: str = "", low: float | None = None,
          high: float | None = None, low_open: bool = False,
          high_open: bool = False, inf_off: bool = False, off: float | None = None) -> dict:
    """Field metadata: description, unit and range (``None``: unbounded on that side).

    The range is the one in which ``docs/algorithm.md`` calls the setting sound.
    ``off``: the one value outside it that is allowed too and switches what the
    setting stands for off (``inf_off`` is ``off = math.inf`` for a bound with no
    upper end)."""
    if inf_off:
        off = math.inf
    return {"description": description, "unit": unit, "low": low, "high": high,
            "low_open": low_open, "high_open": high_open, "off": off}


def _range_text(m: dict) -> str:
    lo, hi, off = m["low"], m["high"], m.get("off")
    left = "(" if m["low_open"] or lo is None else "["
    right = ")" if m["high_open"] else "]"
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    if hi is None:
        right = "]" if off == math.inf else ")"
    text = f"{left}{lo_s}, {hi_s}{right}"
    return text if off is None else f"{text} ({off:g}: off)"


def in_range(value: float, m: dict) -> bool:
    """Whether ``value`` is allowed by the range of the metadata ``m`` (see :func:`_meta`)."""
    off, lo, hi = m.get("off"), m["low"], m["high"]
    if off is not None and value == off:
        return True
    ok = math.isfinite(value)
    if ok and lo is not None:
        ok = value > lo if m["low_open"] else value >= lo
    if ok and hi is not None:
        ok = value < hi if m["high_open"] else value <= hi
    return ok


@dataclass(frozen=True)
class ControllerConfig:
    """Settings of :class:`~controller_fmu.core.controller.HyperstableController`.

    Parameters
    ----------
    n : int
        Number of channels (plant inputs = plant outputs).
    y_lags, u_lags : int
        Network input lags: ``y(t) .. y(t-y_lags+1)`` and ``u(t-1) .. u(t-u_lags)``
        of every channel (eq. 26; 2 and 2 give the paper's ``L = 4n``).
    input_delay : int
        ``d``: ``u(t)`` first shows in ``y(t+d)``.  The paper's ``d = 1``; a Jacobi
        co-simulation master adds one sample (the plant gets ``u(t-1)``), so ``d = 2``
        there.
    hidden : int
        Hidden sigmoid units ``m`` (eq. 30).
    eta, rho : float
        Back-propagation learning rates of the weights (eqs. 33-34) and of the
        thresholds (eqs. 35-36).  ``eta`` is 0 (frozen; ``rho`` must be 0 then) or in
        ``[1e-12, 10]``: the fast step's threshold input ``sqrt(rho / eta)`` overflows
        for ``eta`` below about ``rho / 1.8e308`` (``u`` NaN from the first sample).
    train_passes : int
        Back-propagation passes per sample ``S``.
    weight_init : float
        Initial weights are uniform in ``+-weight_init / sqrt(fan_in)``.
    output : str
        Network output unit, one of :data:`OUTPUT_KINDS`.
    f_max : float
        Bound of the network output (and of its training target).
    forgetting : float
        RLS forgetting factor ``lam`` (eq. 43 with ``beta1 = lam``).
    p0 : float
        Initial covariance ``P = p0 I`` and the value a reset returns to.
    p_max : float
        Trace cap of ``P``.
    hs_pole : float
        Pole ``c`` of the prediction-error filter ``Hs`` (eq. 44).
    a0, b0 : tuple of float
        Initial estimates per channel.
    a_max : float
        Projection bound ``|a_hat| <= a_max``.
    b_min, b_max : float
        Projection bounds ``b_min <= sign_b * b_hat <= b_max``.
    sign_b : tuple of int
        Known control direction per channel, +1 or -1.
    delta : float
        SPR margin of eq. 17: ``kp = (|a_hat| - 1 + delta) / b_hat``.
    kp_min, kp_max : float
        Bounds of ``sign(b_hat) * kp``.
    lam1, lam2, lam3, lam4 : tuple of float
        Adaptation rates of ``k1 .. k4`` per channel (eqs. 18-21).
    leakage : float
        Sigma-modification: each adaptive step first scales ``k`` by ``1 - leakage``.
    dead_zone : float
        No gain adaptation while ``|e| <= dead_zone``.
    k_max : float
        Bound of every adaptive gain.
    k3_min, k3_max : float
        Bounds of ``k3`` (D10): inside ``(-0.5, 1)``, where the control law's
        recursion in ``u`` is stable, or ``-inf`` / ``inf``, which switch the bound off
        (the ``paper`` preset; ``k3`` is then bounded by ``k_max`` only).
    u_min, u_max : tuple of float
        Output limits per channel.
    anti_windup : bool
        Freeze the gains of a channel whose output would be limited (D13).
    windup_partial : bool
        With ``anti_windup``: keep the part of the adaptive step that takes ``u`` to
        the limit instead of undoing all of it (D18).  Prevents ``u`` staying at 0
        for ever on a set-point out of reach from the start (the first step from
        zero would already be limited, so every step was undone).
    backoff : float
        Limit-cycle guard (D17): factor applied to the scale ``g`` of ``kp`` each time
        the output saturates on the side opposite to the last saturation within
        ``backoff_window`` samples (1: off).  Prevents the lock of estimator and
        gain into a limit cycle at the output limits on plants the first-order
        model does not describe (on a lightly damped second-order plant the
        dead-beat ``kp = |a_hat| / b_hat`` is destabilising whatever ``b_hat``).  A
        reversal the set-point made (it moved towards the new side by more than half
        the error since the last saturation, D24, ``reversal_excuse``) is not counted: a
        sine that asks a slow heater for both limits had backed ``kp`` off to 0.
    backoff_window : int
        Samples after a saturation within which one on the other side counts as a
        reversal.
    backoff_recovery : float
        Per sample without saturation ``g += backoff_recovery (1 - g)``.  The guard
        moves ``kp`` towards the least gain that keeps the model's pole inside the
        unit circle (``sign(a_hat) max(0, |a_hat| - 1) / b_hat``), never beyond.
    ref_predict : bool
        Aim the control at the reference extrapolated by ``d`` samples with an
        adaptive factor (D19): ``r_hat = r + d c (r - r(t-1))``, ``c`` in ``[0, 1]``
        fitted to the reference's own increments (0 for steps).  Without it the
        error on a sine is the one-step floor ``r(t) - r(t-1)`` at best, 2 to 4 times
        a tuned PI's.
    ref_forgetting : float
        Forgetting factor of the fit of ``c``.
    integral : float
        Gain ``gamma`` of the leaky integral of the causal error (D21):
        ``z = clip((1 - integral_leak) z + gamma g (r_aim(t-d) - y(t)) / b_hat)`` is
        added to ``u`` (``g`` the guard's scale, D17); frozen while the last ``u`` sat
        at the limit it would push further into, and bounded by the output limits.
        0 switches it off.  Removes the offsets a drifting plant leaves (the one-step
        dead-beat law has no integral action of its own).
    integral_leak : float
        Per-sample leakage of the integral (its DC gain is ``integral / integral_leak``
        in units of ``1 / b_hat``): keeps it from carrying what the adaptive gains
        carry, which spoilt step responses (paper scenario) with a pure integral.
    ring_backoff : float
        The ringing guard (D22): while the causal error ``r_aim(t-d) - y(t)`` alternates
        from sample to sample (its lag-1 correlation below -0.1 and its lag-2 correlation
        above 0.5 of its energy, sums with forgetting 0.9), a per-channel scale ``q`` of
        ``kp`` (with D17's ``g``) is multiplied by ``ring_backoff`` each sample, down to
        0.1.  A dead-beat gain on a ``b_hat`` that lags the plant's ``b`` puts the loop's
        pole near -1.  1 switches it off.
    ring_recovery : float
        Per sample without ringing ``q += ring_recovery (1 - q)``.
    rate_boost : float
        The adaptive rate of the gains (D23): a per-channel multiplier ``m`` in
        ``[1, rate_boost]`` of the adaptive steps of ``k1 .. k4``, raised by 0.05 each
        sample the gradient ``phi(t-d) eps`` agrees with its running mean (forgetting 0.8)
        and cut by 0.8 when it disagrees (a delta-bar-delta rule), applied as
        ``1 + c (m - 1)`` with ``c`` the smoothness of the reference (D19; 0 for steps, so
        step responses are left alone).  On a smooth reference the gains chase a moving
        target (a plant whose gain drifts): at the fixed rates ``k1`` lagged the drift and
        the error on a ramp was 4.4 times a tuned PI's.  1 switches it off.
    integral_boost : float
        The same for the integral's gain (D23): a multiplier in ``[1, integral_boost]``
        driven by the causal error against its running mean.  1 switches it off.
    reversal_excuse : float
        D24, part of the limit-cycle guard: a reversal of the saturation is not counted
        when the set-point moved towards the new side, since the last saturation, by
        more than ``reversal_excuse |e|`` (the reference asked for both limits).  ``inf``
        switches it off (every reversal counts, D17 as it was).
    input_max : float
        Accepted range ``|r|, |y| <= input_max``.
    seed : int
        Seed of the generator of the initial network weights.

    Raises
    ------
    ValueError
        Naming the field, the value and the allowed range, for any bad setting.

    References
    ----------
    .. [1] ``docs/algorithm.md`` of this project.
    .. [2] P. A. Ioannou, J. Sun, *Robust Adaptive Control*, Prentice Hall, 1996.
    """

    n: int = field(default=2, metadata=_meta("number of channels", "", 1, 64))
    y_lags: int = field(default=2, metadata=_meta("output lags in the network input", "", 1, 8))
    u_lags: int = field(default=2, metadata=_meta("input lags in the network input", "", 0, 8))
    input_delay: int = field(default=1, metadata=_meta("samples from u to y seen by the controller (1; 2 under a Jacobi master)", "", 1, 8))
    hidden: int = field(default=16, metadata=_meta("hidden units of the network", "", 1, 256))
    eta: float = field(default=0.15, metadata=_meta("learning rate of the network weights (0: frozen)", "", 1e-12, 10, off=0.0))
    rho: float = field(default=0.05, metadata=_meta("learning rate of the network thresholds", "", 0, 10))
    train_passes: int = field(default=2, metadata=_meta("back-propagation passes per sample", "", 0, 100))
    weight_init: float = field(default=0.5, metadata=_meta("scale of the initial weights", "", 0, 10))
    output: str = field(default="bipolar", metadata=_meta("network output unit: bipolar, sigmoid or linear"))
    f_max: float = field(default=1.0, metadata=_meta("bound of the network output", "", 0, 1e6, low_open=True))
    forgetting: float = field(default=0.99, metadata=_meta("RLS forgetting factor", "", 0.5, 1.0))
    p0: float = field(default=100.0, metadata=_meta("initial RLS covariance", "", 0, 1e12, low_open=True))
    p_max: float = field(default=1e4, metadata=_meta("trace cap of the RLS covariance", "", 0, 1e15, low_open=True))
    hs_pole: float = field(default=0.0, metadata=_meta("pole of the prediction-error filter Hs", "", 0, 1, high_open=True))
    a0: tuple = field(default=0.0, metadata=_meta("initial estimate of a", "", -1e3, 1e3))
    b0: tuple = field(default=1.0, metadata=_meta("initial estimate of b", "", -1e6, 1e6))
    a_max: float = field(default=1.5, metadata=_meta("projection bound of |a_hat|", "", 0, 1e3, low_open=True))
    b_min: float = field(default=0.05, metadata=_meta("lower projection bound of sign_b*b_hat", "", 0, 1e6, low_open=True))
    b_max: float = field(default=10.0, metadata=_meta("upper projection bound of sign_b*b_hat", "", 0, 1e6, low_open=True))
    sign_b: tuple = field(default=1, metadata=_meta("known sign of the input gain b (+1 or -1)", "", -1, 1))
    delta: float = field(default=1.0, metadata=_meta("SPR margin of the proportional gain", "", 0, 100, low_open=True))
    pole_max: float = field(default=0.5, metadata=_meta("bound of the model's closed-loop pole |a_hat - b_hat kp|", "", 0, None, low_open=True, inf_off=True))
    kp_min: float = field(default=0.0, metadata=_meta("lower bound of sign(b_hat)*kp", "", -1e9, 1e9))
    kp_max: float = field(default=10.0, metadata=_meta("upper bound of sign(b_hat)*kp", "", -1e9, 1e9))
    lam1: tuple = field(default=0.415, metadata=_meta("adaptation rate of k1", "", 0, 1e3))
    lam2: tuple = field(default=0.0055, metadata=_meta("adaptation rate of k2", "", 0, 1e3))
    lam3: tuple = field(default=0.005, metadata=_meta("adaptation rate of k3", "", 0, 1e3))
    lam4: tuple = field(default=1.0, metadata=_meta("adaptation rate of k4", "", 0, 1e3))
    leakage: float = field(default=0.0, metadata=_meta("sigma-modification leakage of the gains", "", 0, 1, high_open=True))
    dead_zone: float = field(default=0.0, metadata=_meta("adaptation dead zone on |e|", "", 0, 1e6))
    normalize: bool = field(default=True, metadata=_meta("normalise the adaptive steps by 1 + |phi|^2"))
    sign_projection: bool = field(default=True, metadata=_meta("keep sign(b)*k1 >= 0 and sign(b)*k4 <= 0"))
    k3_min: float = field(default=-0.25, metadata=_meta("lower bound of k3 (stable u-recursion needs > -0.5)", "", -0.5, 1, low_open=True, high_open=True, off=-math.inf))
    k3_max: float = field(default=0.5, metadata=_meta("upper bound of k3 (stable u-recursion needs < 1)", "", -0.5, 1, low_open=True, high_open=True, off=math.inf))
    k_scale: float = field(default=1.5, metadata=_meta("bound of |k1|, |k4| in units of 1/|b_hat|", "", 0, None, low_open=True, inf_off=True))
    k_max: float = field(default=100.0, metadata=_meta("bound of the adaptive gains", "", 0, 1e9, low_open=True))
    u_min: tuple = field(default=-5.0, metadata=_meta("lower output limit", "", -1e9, 1e9))
    u_max: tuple = field(default=5.0, metadata=_meta("upper output limit", "", -1e9, 1e9))
    causal_adaptation: bool = field(default=True, metadata=_meta("adapt k1..k4 on phi(t-1) and r(t-1) - y(t)"))
    anti_windup: bool = field(default=True, metadata=_meta("freeze the gains while the output is limited"))
    input_max: float = field(default=1e6, metadata=_meta("accepted range of |r| and |y|", "", 0, 1e12, low_open=True))
    seed: int = field(default=0, metadata=_meta("seed of the initial network weights", "", 0, 2**63 - 1))
    # issue 14's safeguards (D17-D19), last: the FMU value references of the others stay
    windup_partial: bool = field(default=True, metadata=_meta("anti-windup keeps the part of the step that reaches the limit"))
    backoff: float = field(default=0.5, metadata=_meta("limit-cycle guard: factor on the kp scale at each reversal of the saturation (1: off)", "", 0, 1, low_open=True))
    backoff_window: int = field(default=40, metadata=_meta("samples within which saturations on both sides count as a reversal", "", 1, 100000))
    backoff_recovery: float = field(default=0.0002, metadata=_meta("per-sample recovery of the kp scale towards 1", "", 0, 1, high_open=True))
    ref_predict: bool = field(default=True, metadata=_meta("aim at the reference extrapolated by d samples (adaptive factor)"))
    ref_forgetting: float = field(default=0.98, metadata=_meta("forgetting factor of the reference prediction", "", 0.5, 1.0))
    # issue 14's integral action (D21), after them for the same reason
    integral: float = field(default=0.15, metadata=_meta("gain of the leaky integral of the causal error, in units of 1/b_hat (0: off)", "", 0, 1))
    integral_leak: float = field(default=0.02, metadata=_meta("per-sample leakage of the integral", "", 0, 1, high_open=True))
    # the ringing guard (D22), after them for the same reason
    ring_backoff: float = field(default=0.8, metadata=_meta("ringing guard: factor on the kp scale per sample of an alternating causal error (1: off)", "", 0, 1, low_open=True))
    ring_recovery: float = field(default=0.002, metadata=_meta("per-sample recovery of the ringing guard's kp scale towards 1", "", 0, 1, high_open=True))
    # the adaptive rates (D23), after them for the same reason
    rate_boost: float = field(default=8.0, metadata=_meta("largest factor of the adaptive rates of k1..k4 on smooth references (1: off)", "", 1, 1000))
    integral_boost: float = field(default=2.0, metadata=_meta("largest factor of the integral gain on smooth references (1: off)", "", 1, 1000))
    # a reversal the set-point made (D24), after them for the same reason
    reversal_excuse: float = field(default=0.5, metadata=_meta("limit-cycle guard: a reversal is not counted when r moved towards the new side by more than this times |e| (inf: off)", "", 0, None, low_open=True, inf_off=True))

    # ------------------------------------------------------------------ presets
    @classmethod
    def default(cls, n: int = 2, **overrides: Any) -> "ControllerConfig":
        """The tuned default preset for ``n`` channels (see the module docstring).

        Per-channel settings given as one number apply to every channel.
        """
        return cls(n=n, **overrides)

    @classmethod
    def paper(cls, n: int = 2, **overrides: Any) -> "ControllerConfig":
        """The paper's section-5 numbers plus the minimum of safeguards."""
        values = dict(lam1=0.0083, lam2=0.00011, lam3=0.0001, lam4=0.0006666,
                      u_min=-1e3, u_max=1e3)
        values.update(dict(
            hidden=9, eta=0.0025, rho=0.0025, train_passes=2, output="bipolar",
            f_max=1.0, forgetting=0.97, delta=1.0, kp_min=-1e6, kp_max=1e6,
            leakage=0.0, dead_zone=0.0, k_max=1e6, anti_windup=False, normalize=False,
            sign_projection=False, k3_min=-math.inf, k3_max=math.inf, pole_max=math.inf, k_scale=math.inf,
            causal_adaptation=False, windup_partial=False, backoff=1.0, ref_predict=False,
            integral=0.0, ring_backoff=1.0, rate_boost=1.0, integral_boost=1.0,
        ))
        values.update(overrides)
        return cls(n=n, **values)

    @classmethod
    def preset(cls, name: str, n: int = 2, **overrides: Any) -> "ControllerConfig":
        """The preset called ``name`` (``"default"`` or ``"paper"``)."""
        if name not in PRESETS:
            raise ValueError(f"preset = {name!r} is unknown; allowed: {', '.join(PRESETS)}")
        unknown = sorted(set(overrides) - {f.name for f in fields(cls)} | ({"n"} & set(overrides)))
        if unknown:
            raise ValueError(f"unknown controller setting(s): {', '.join(unknown)}; allowed: "
                             f"{', '.join(f.name for f in fields(cls) if f.name != 'n')}")
        return getattr(cls, name)(n, **overrides)

    # --------------------------------------------------------------- validation
    def __post_init__(self) -> None:
        self._check_scalar("n", int)
        n = self.n
        for f in fields(self):
            name = f.name
            if name == "n":
                continue
            value = getattr(self, name)
            if name in PER_CHANNEL_FIELDS:
                if isinstance(value, (int, float)) and not isinstance(value, bool):
                    value = (value,) * n
                if isinstance(value, list):
                    value = tuple(value)
                if not isinstance(value, tuple) or len(value) != n:
                    raise ValueError(
                        f"{name} = {value!r}: needs one value per channel "
                        f"(a sequence of length n = {n})")
                kind = int if name == "sign_b" else float
                value = tuple(self._coerce(f"{name}[{i + 1}]", v, kind, f.metadata)
                              for i, v in enumerate(value))
                object.__setattr__(self, name, value)
            elif name == "output":
                if value not in OUTPUT_KINDS:
                    raise ValueError(f"output = {value!r}: allowed: {', '.join(OUTPUT_KINDS)}")
            elif isinstance(f.default, bool):
                if not isinstance(value, (bool, int)) or value not in (0, 1):
                    raise ValueError(f"{name} = {value!r}: allowed: true or false")
                object.__setattr__(self, name, bool(value))
            else:
                kind = int if isinstance(f.default, int) and not isinstance(f.default, bool) else float
                self._check_scalar(name, kind)
        self._check_relations()

    def _check_scalar(self, name: str, kind: type) -> None:
        f = next(f for f in fields(self) if f.name == name)
        value = self._coerce(name, getattr(self, name), kind, f.metadata)
        object.__setattr__(self, name, value)

    @staticmethod
    def _coerce(label: str, value: Any, kind: type, meta: Any) -> Any:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            try:
                if isinstance(value, np.generic) and not isinstance(value, np.bool_):  # numpy scalars are welcome
                    value = value.item()
                else:
                    raise TypeError
            except TypeError:
                raise ValueError(f"{label} = {value!r}: must be a {kind.__name__} "
                                 f"in {_range_text(meta)}") from None
        if kind is int:
            if isinstance(value, float) and not value.is_integer():
                raise ValueError(f"{label} = {value!r}: must be a whole number "
                                 f"in {_range_text(meta)}")
            if isinstance(value, float) and not math.isfinite(value):
                raise ValueError(f"{label} = {value!r}: must be a whole number "
                                 f"in {_range_text(meta)}")
            value = int(value)
        else:
            value = float(value)
        if not in_range(value, meta):
            raise ValueError(f"{label} = {value!r} is out of range; allowed: {_range_text(meta)}")
        return value

    def _check_relations(self) -> None:
        if self.b_min >= self.b_max:
            raise ValueError(f"b_min = {self.b_min!r} must be below b_max = {self.b_max!r}")
        if self.rho > 0 and self.eta == 0:
            raise ValueError(f"rho = {self.rho!r} needs eta > 0: the thresholds learn with the weights "
                             f"(set both to 0 to freeze the network)")
        if self.k3_min > self.k3_max:
            raise ValueError(f"k3_min = {self.k3_min!r} must not exceed k3_max = {self.k3_max!r}")
        if self.kp_min > self.kp_max:
            raise ValueError(f"kp_min = {self.kp_min!r} must not exceed kp_max = {self.kp_max!r}")
        for i in range(self.n):
            if self.sign_b[i] not in (-1, 1):
                raise ValueError(f"sign_b[{i + 1}] = {self.sign_b[i]!r}; allowed: -1 or 1")
            if self.u_min[i] >= self.u_max[i]:
                raise ValueError(f"u_min[{i + 1}] = {self.u_min[i]!r} must be below "
                                 f"u_max[{i + 1}] = {self.u_max[i]!r}")
            if abs(self.a0[i]) > self.a_max:
                raise ValueError(f"a0[{i + 1}] = {self.a0[i]!r} is outside the projection "
                                 f"range; allowed: [{-self.a_max:g}, {self.a_max:g}] (a_max)")
            sb = self.sign_b[i] * self.b0[i]
            if not self.b_min <= sb <= self.b_max:
                lo, hi = sorted((self.sign_b[i] * self.b_min, self.sign_b[i] * self.b_max))
                raise ValueError(f"b0[{i + 1}] = {self.b0[i]!r} is outside the projection "
                                 f"range; allowed: [{lo:g}, {hi:g}] (b_min, b_max, sign_b)")
        if self.p0 > self.p_max:
            raise ValueError(f"p0 = {self.p0!r} must not exceed p_max = {self.p_max!r}")

    # ---------------------------------------------------------------- helpers
    @property
    def inputs(self) -> int:
        """Length ``L`` of the network input vector."""
        return self.n * (self.y_lags + self.u_lags)

    def replace(self, **changes: Any) -> "ControllerConfig":
        """A validated copy with ``changes`` applied."""
        return replace(self, **changes)

    def to_dict(self) -> dict:
        """Plain JSON-safe dict (tuples as lists)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict) -> "ControllerConfig":
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError``."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown controller setting(s): {', '.join(unknown)}; "
                             f"allowed: {', '.join(sorted(known))}")
        return cls(**data)

    @classmethod
    def describe(cls, name: str) -> dict:
        """Description, unit and range of the setting ``name``."""
        f = next((f for f in fields(cls) if f.name == name), None)
        if f is None:
            raise ValueError(f"unknown controller setting {name!r}")
        m = dict(f.metadata)
        m["range"] = _range_text(m) if m.get("low") is not None or m.get("high") is not None else ""
        return m


PRESETS = ("default", "paper")

#: The on/off settings (Boolean FMU parameters).
BOOL_FIELDS = tuple(f.name for f in fields(ControllerConfig) if isinstance(f.default, bool))
