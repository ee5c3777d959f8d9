"""The native controller step (controller_fmu/native/src/hs_step.c) equals the Python core
and the reference implementation.

The C sources are compiled with ``cc`` into a temporary folder once per module and
driven through ctypes (:mod:`controller_fmu.native.ctypes_controller`): every sample
of recorded ``(r, y)`` sequences to 1e-12 on the core's own equivalence configs
(``tests/test_controller.py``) and on presets and settings of their own, bad input
refused with the core's messages, and state blocks validated; against the reference
(controller_fmu/core/reference/) to the core's own tolerance on the same open-loop protocol.  The generator and the
kernels: ``test_native_controller_kernels.py``; the settings, their table and the FMU
parameters: ``test_native_controller_settings.py``.
"""
import ctypes
import math
import struct

import numpy as np
import pytest

from controller_fmu.core import ControllerConfig, HyperstableController
from controller_fmu.core.reference import ReferenceController
from controller_fmu.native.ctypes_controller import STATE_KEYS, NativeController, compile_shared, load_library
from test_controller import CONFIGS as CORE_CONFIGS
from test_controller import open_loop_inputs, sine_reference

TOL = 1e-12
DIAG = ("a_hat", "b_hat", "f0_hat", "kp", "k1", "k2", "k3", "k4", "e")


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    """The controller, its generator and the benchmark as one shared library (fails on any warning)."""
    out = tmp_path_factory.mktemp("native") / "libhs_controller.so"
    return load_library(compile_shared(out, extra_sources=("hs_bench.c",)))

# -------------------------------------------------------------- the step
def _assert_same(py, c, k, where):
    dp, dc = py.diagnostics(), c.diagnostics()
    for key in DIAG:
        np.testing.assert_allclose(dc[key], dp[key], rtol=TOL, atol=TOL, err_msg=f"{where} sample {k}: {key}")
    np.testing.assert_array_equal(dc["spr_ok"], dp["spr_ok"], err_msg=f"{where} sample {k}: spr_ok")


def _open_loop(lib, cfg, samples=150):
    """Seeded random (r, y), adaptation off for samples 80-99 (the core's protocol)."""
    n = cfg.n
    py, c = HyperstableController(cfg), NativeController(lib, cfg)
    _assert_same(py, c, -1, "initial")
    for k, r, y, adapt in open_loop_inputs(n, samples):
        if adapt is not None:
            py.adapt = c.adapt = adapt
        np.testing.assert_allclose(c.step(r, y), py.step(r, y), rtol=TOL, atol=TOL, err_msg=f"open loop sample {k}")
        _assert_same(py, c, k, "open loop")
    for a, b in zip(c.network_params(), py.network_params()):
        np.testing.assert_allclose(a, b, rtol=TOL, atol=TOL)
    assert c.t == py.t == samples


def test_the_block_holds_every_array_of_the_cores_state(lib):
    state = HyperstableController(ControllerConfig.default(2, input_delay=2)).get_state()
    assert set(STATE_KEYS) == set(state) - {"version", "t", "adapt", "rng", "config"}
    c = NativeController(lib, ControllerConfig.default(2, input_delay=2))
    for key in STATE_KEYS:
        count = ctypes.c_size_t()
        assert lib.hs_controller_state_array(c._mem, key.encode(), ctypes.byref(count))
        assert count.value == np.size(state[key]), key


def _c_state(c):
    out = {}
    for key in STATE_KEYS:
        count = ctypes.c_size_t()
        ptr = c.lib.hs_controller_state_array(c._mem, key.encode(), ctypes.byref(count))
        out[key] = np.ctypeslib.as_array(ptr, (count.value,)).copy()
    return out


def _record_loop(cfg, samples, sine=False):
    """The Python controller in closed loop with the paper plant: (r, y, state before, u, diagnostics, state after);
    the reference is the paper's (steps) or, with ``sine``, two sines (where D23 acts)."""
    import plants
    from scenarios import paper_reference
    py, plant = HyperstableController(cfg), plants.create("paper")
    R = sine_reference(samples) if sine else paper_reference(samples) * 0.8
    rec = []
    for k in range(samples):
        y = np.array(plant.y, dtype=float)
        before = py.get_state()
        if k == samples // 3:
            py.adapt = False          # a stretch without adaptation
        if k == samples // 3 + 50:
            py.adapt = True
        before["adapt"] = py.adapt
        u = py.step(R[k], y)
        rec.append((R[k], y, before, u, py.diagnostics(), py.get_state()))
        plant.step(u)
    return rec


def _close(got: dict, want: dict, keys, where: str) -> None:
    """All of ``keys`` within TOL (one vector comparison; per-key messages on failure)."""
    g = np.concatenate([np.ravel(np.asarray(got[k], dtype=float)) for k in keys])
    w = np.concatenate([np.ravel(np.asarray(want[k], dtype=float)) for k in keys])
    if not np.all(np.abs(g - w) <= TOL + TOL * np.abs(w)):
        for k in keys:
            np.testing.assert_allclose(np.ravel(got[k]), np.ravel(want[k]), rtol=TOL, atol=TOL, err_msg=f"{where}: {k}")


def _recorded_loop(lib, cfg, samples=1500, sine=False):
    """Every sample of a recorded closed loop, the C step started from the Python state:
    u, the diagnostics and the whole next state.

    This compares the step itself: run free, the loop amplifies rounding (see
    test_free_running_replay_is_as_close_as_the_reference).
    """
    c = NativeController(lib, cfg)
    rec = _record_loop(cfg, samples, sine)
    for k, (r, y, before, u, dp, after) in enumerate(rec):
        c.load_core_state(before)
        uc = c.step(r, y)
        dc = c.diagnostics()
        _close({"u": uc, **dc, **_c_state(c)}, {"u": u, **dp, **after}, ("u", *DIAG, *STATE_KEYS), f"loop sample {k}")
        assert np.array_equal(dc["spr_ok"], dp["spr_ok"]) and c.t == after["t"], k
    return rec


def _diff(a: dict, b: dict) -> float:
    return max(float(np.max(np.abs(np.asarray(a[k], float) - np.asarray(b[k], float)))) for k in DIAG)


@pytest.mark.parametrize("kw", [kw for kw in CORE_CONFIGS if kw.get("loop", True) and kw.get("n", 2) == 2],
                         ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items()) or "default")
def test_free_running_replay_is_as_close_as_the_reference(lib, kw):
    """Replayed free-running, the C step stays within 1e-12 of the core, or where the loop
    amplifies rounding beyond that, within ten times the distance of the reference implementation
    (controller_fmu/core/reference/, the plain composition of the sample's steps) on the same sequence."""
    cfg = ControllerConfig.default(2, seed=4, **kw)
    c, ref = NativeController(lib, cfg), ReferenceController(cfg)
    worst_ref = 0.0
    for k, (r, y, before, u, dp, _) in enumerate(_record_loop(cfg, 1500)):
        c.adapt = ref.adapt = before["adapt"]
        uc, ur = c.step(r, y), ref.step(r, y)
        worst_ref = max(worst_ref, float(np.max(np.abs(ur - u))), _diff(ref.diagnostics(), dp))
        dist = max(float(np.max(np.abs(uc - u))), _diff(c.diagnostics(), dp))
        assert dist <= max(TOL, 10.0 * worst_ref), (k, dist, worst_ref)


@pytest.mark.parametrize("kw", CORE_CONFIGS, ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items()) or "default")
def test_native_step_equals_the_reference_on_the_cores_equivalence_configs(lib, kw):
    """The C step against the reference implementation directly, on the open-loop protocol and
    to the tolerance of the core's own test against it (test_controller.py)."""
    kw = dict(kw)
    n = kw.pop("n", 2)
    kw.pop("loop", None)
    cfg = ControllerConfig.default(n, seed=4, **kw)
    c, ref = NativeController(lib, cfg), ReferenceController(cfg)
    for k, r, y, adapt in open_loop_inputs(n, 150):
        if adapt is not None:
            c.adapt = ref.adapt = adapt
        np.testing.assert_allclose(c.step(r, y), ref.step(r, y), rtol=1e-9, atol=1e-9, err_msg=f"sample {k}")


@pytest.mark.parametrize("kw", CORE_CONFIGS, ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items()) or "default")
def test_native_step_equals_the_core_on_the_cores_equivalence_configs(lib, kw):
    kw = dict(kw)
    n = kw.pop("n", 2)
    loop = kw.pop("loop", True)
    cfg = ControllerConfig.default(n, seed=4, **kw)
    _open_loop(lib, cfg)
    if n == 2 and loop:
        _recorded_loop(lib, cfg)


@pytest.mark.parametrize("kw", [dict(), dict(u_min=-0.3, u_max=0.3), dict(rate_boost=3.0, integral_boost=5.0),
                                dict(u_min=-0.3, u_max=0.3, reversal_excuse=math.inf), dict(input_delay=2),
                                dict(causal_adaptation=False)])
def test_native_step_equals_the_core_on_a_smooth_reference(lib, kw):
    """The adaptive rates (D23) and the reversals the set-point made (D24, at the tight limits), which
    act only on a smooth reference: the recorded closed loop on a sine, the multipliers at work."""
    rec = _recorded_loop(lib, ControllerConfig.default(2, seed=6, **kw), samples=800, sine=True)
    assert max(max(after["bm"]) for *_, after in rec) > 1.5
    assert max(max(after["bz"]) for *_, after in rec) > 1.2


EXTRA = [
    ("default", 1, {}), ("default", 5, {}), ("paper", 1, {}), ("paper", 2, {}), ("paper", 5, {}),
    ("default", 2, dict(input_delay=2, causal_adaptation=False, hs_pole=0.5)),
    ("default", 2, dict(input_delay=3)),
    ("paper", 2, dict(input_delay=2)),
    ("default", 2, dict(output="sigmoid", f_max=1.5)),
    ("default", 2, dict(output="linear", u_lags=3, y_lags=1)),
    ("default", 5, dict(output="sigmoid", hs_pole=0.2)),        # n > 4: the core's numpy branches
    ("default", 5, dict(output="linear", f_max=0.5)),
    ("default", 2, dict(hs_pole=0.6, pole_max=math.inf, k_scale=math.inf, delta=1.6)),
    ("default", 2, dict(pole_max=0.1, delta=0.5, leakage=0.02, dead_zone=0.1, train_passes=4)),
    ("default", 2, dict(train_passes=0, sign_b=(1, -1), b0=(1.0, -1.0), u_min=(-2.0, -3.0), u_max=(1.0, 4.0))),
    ("default", 3, dict(train_passes=1, eta=0.5, rho=0.0, hidden=3, weight_init=3.0, seed=2**63 - 1)),
    ("default", 2, dict(ref_predict=False, backoff=1.0, windup_partial=False)),
    ("default", 2, dict(input_delay=2, ref_forgetting=0.5, backoff_window=3, backoff_recovery=0.2)),
    ("paper", 2, dict(ref_predict=True, backoff=0.7, windup_partial=True, anti_windup=True)),
]


@pytest.mark.parametrize("preset,n,kw", EXTRA)
def test_native_step_equals_the_core_for_presets_and_settings(lib, preset, n, kw):
    cfg = ControllerConfig.preset(preset, n, **{"seed": 12345, **kw})
    _open_loop(lib, cfg, samples=200)
    if n == 2 and kw.get("input_delay", 1) == 1 and preset == "paper":
        _recorded_loop(lib, cfg, samples=800)


def test_adapt_off_freezes_estimates_network_and_gains_but_not_the_histories(lib):
    c = NativeController(lib, ControllerConfig.default(2))
    rng = np.random.default_rng(0)
    for _ in range(20):
        c.step(rng.uniform(0, 1, 2), rng.uniform(-1, 1, 2))
    c.adapt = False
    d0, W0 = c.diagnostics(), c.network_params()
    us = [c.step(rng.uniform(0, 1, 2), rng.uniform(-1, 1, 2)) for _ in range(20)]
    d1, W1 = c.diagnostics(), c.network_params()
    for key in ("a_hat", "b_hat", "k1", "k2", "k3", "k4"):
        np.testing.assert_array_equal(d0[key], d1[key])
    for a, b in zip(W0, W1):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(us[0], us[-1]) and not np.array_equal(d0["f0_hat"], d1["f0_hat"])
    c.adapt = True
    c.step([0.5, 0.5], [0.1, 0.2])
    assert not np.array_equal(c.diagnostics()["k1"], d1["k1"])


def test_reset_returns_to_the_initial_block(lib):
    c = NativeController(lib, ControllerConfig.default(2, seed=3))
    initial = c.block()
    first = [c.step([1.0, 0.5], [0.1 * k, -0.05 * k]) for k in range(30)]
    c.adapt = False
    c.reset()
    assert c.block() == initial and c.adapt and c.t == 0
    assert all(np.array_equal(a, c.step([1.0, 0.5], [0.1 * k, -0.05 * k])) for k, a in enumerate(first))

# -------------------------------------------------------------- bad input
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 2e6, -1e6 * (1 + 1e-15)])
@pytest.mark.parametrize("which", ["r", "y"])
def test_bad_input_leaves_the_block_untouched_with_the_cores_message(lib, bad, which):
    cfg = ControllerConfig.default(2)
    c, py = NativeController(lib, cfg), HyperstableController(cfg)
    for k in range(10):
        c.step([0.5, 0.2], [0.1 * k, 0.0])
        py.step([0.5, 0.2], [0.1 * k, 0.0])
    before = c.block()
    args = {"r": [0.5, 0.5], "y": [0.1, 0.2]}
    args[which] = [0.5, bad]
    with pytest.raises(ValueError) as want:
        py.step(args["r"], args["y"])
    with pytest.raises(ValueError) as got:
        c.step(args["r"], args["y"])
    assert str(got.value) == str(want.value)
    assert c.block() == before


@pytest.mark.parametrize("bad", [1e-5, 1.5e-05, 0.0001, -0.00012345, 0.1, 123456.789, 1e15, 1e16, -9.999999999999999e15,
                                 1.2345678901234567e+300, 2.5e-7, 7e22, 1.0000000000000002])
def test_bad_input_message_writes_the_value_as_python_does(lib, bad):
    cfg = ControllerConfig.default(2, input_max=1e-9)
    c, py = NativeController(lib, cfg), HyperstableController(cfg)
    with pytest.raises(ValueError) as want:
        py.step([0.0, 0.0], [0.0, bad])
    with pytest.raises(ValueError) as got:
        c.step([0.0, 0.0], [0.0, bad])
    assert str(got.value) == str(want.value)


def test_step_refuses_null_arguments(lib):
    c = NativeController(lib, ControllerConfig.default(2))
    before = c.block()
    msg = ctypes.create_string_buffer(200)
    assert lib.hs_controller_step(c._mem, None, None, None, msg, 200) == 2
    assert b"NULL" in msg.value and c.block() == before

# ------------------------------------------------------------------ blocks
def _ran(lib, cfg, k=40, seed=1):
    c = NativeController(lib, cfg)
    rng = np.random.default_rng(seed)
    for _ in range(k):
        c.step(rng.uniform(0, 1, cfg.n), rng.uniform(-1, 1, cfg.n))
    return c


def test_block_roundtrip_continues_bit_identically(lib):
    cfg = ControllerConfig.default(2, seed=3, input_delay=2)
    a = _ran(lib, cfg)
    snap = a.block()
    ref = [a.step([0.3 * k % 1, 0.2], [0.1, -0.01 * k]) for k in range(60)]
    b = NativeController(lib, cfg)
    assert b.validate(snap) == ""
    b.set_block(snap)
    assert all(np.array_equal(u, b.step([0.3 * k % 1, 0.2], [0.1, -0.01 * k])) for k, u in enumerate(ref))
    assert a.block() == b.block()


def _patch(data: bytes, old: float, new: float) -> bytes:
    key = struct.pack("<d", old)
    at = data.find(key)
    assert at >= 0 and at % 8 == 0
    return data[:at] + struct.pack("<d", new) + data[at + 8:]


def test_validate_block_refuses_crafted_blocks_and_set_block_changes_nothing(lib):
    cfg = ControllerConfig.default(2, seed=4)
    c = _ran(lib, cfg)
    good = c.block()
    target = _ran(lib, cfg, k=5, seed=8)
    before = target.block()
    W1_init = HyperstableController(cfg).network_params()[0]
    cases = {
        "magic": b"X" + good[1:],
        "version": good[:4] + struct.pack("<I", 99) + good[8:],
        "bytes": good[:-8],
        "header": good[:64],
        "config": _ran(lib, ControllerConfig.default(2, seed=9)).block(),
        "non-finite": _patch(good, c.value("a_hat", 1), math.nan),
        "non-finite ": _patch(good, c.value("k4", 0), math.inf),
        "seed": _patch(good, 0.5 * W1_init[0, 0], 0.25),
    }
    assert target.validate(good) == ""
    for expect, data in cases.items():
        msg = target.validate(data)
        assert expect.strip() in msg, (expect, msg)
        with pytest.raises(ValueError):
            target.set_block(data)
        assert target.block() == before
    other = NativeController(lib, ControllerConfig.default(3))
    assert "bytes" in other.validate(good)
