"""The native controller step (controller_fmu/native/src/hs_controller.c) equals the Python core.

The C sources are compiled with ``cc`` into a temporary folder once per module and
driven through ctypes (:mod:`controller_fmu.native.ctypes_controller`): numpy's
generator reproduced bit for bit, the initial weights, every sample of recorded
``(r, y)`` sequences to 1e-12, each kernel against the core's, bad input and bad
settings refused with the core's messages, and state blocks validated.
"""
import ctypes
import math
import shutil
import struct
import subprocess

import numpy as np
import pytest

from controller_fmu.core import ControllerConfig, HyperstableController
from controller_fmu.core import _kernels as K
from controller_fmu.core.gains import adapt_gains, control_law, spr_gain
from controller_fmu.core.rls import bound_covariance, project, rls_correct
from controller_fmu.native.ctypes_controller import (SRC_DIR, HsConfig, NativeController, bench_step_us,
                                                     compile_shared, config_to_c, load_library)
from test_controller import CONFIGS as CORE_CONFIGS

TOL = 1e-12
DIAG = ("a_hat", "b_hat", "f0_hat", "kp", "k1", "k2", "k3", "k4", "e")
OWN_SOURCES = ("hs_controller.c", "hs_math.c", "hs_rng.c", "hs_bench.c")


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    """The controller, its generator and the benchmark as one shared library (fails on any warning)."""
    out = tmp_path_factory.mktemp("native") / "libhs_controller.so"
    return load_library(compile_shared(out, extra_sources=("hs_bench.c",)))


@pytest.fixture(scope="module")
def lib_no_int128(tmp_path_factory):
    """The same with the portable 64x64->128 multiplication of the generator (no __int128)."""
    out = tmp_path_factory.mktemp("native128") / "libhs_portable.so"
    return load_library(compile_shared(out, flags=("-DHS_RNG_NO_INT128",)))


# ------------------------------------------------------------------ build
def test_sources_compile_clean_for_win64(tmp_path):
    cc = shutil.which("x86_64-w64-mingw32-gcc")
    if cc is None:
        pytest.skip("x86_64-w64-mingw32-gcc is not installed (Debian: gcc-mingw-w64-x86-64)")
    for name in OWN_SOURCES:
        proc = subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-c", str(SRC_DIR / name),
                               "-o", str(tmp_path / (name + ".obj"))], capture_output=True, text=True)
        assert proc.returncode == 0 and not proc.stderr.strip(), proc.stderr


def test_no_heap_and_no_global_state_in_the_sources():
    import re
    for name in OWN_SOURCES:
        text = (SRC_DIR / name).read_text()
        assert not re.search(r"\b(malloc|calloc|realloc|free)\s*\(", text), name
        # file-scope variables: only const tables
        for line in text.splitlines():
            if re.match(r"^(static\s+)?(double|int|char|float|long|unsigned|size_t|uint\w+)\s+\w+\s*(\[|=|;)", line):
                raise AssertionError(f"{name}: global variable: {line}")


# --------------------------------------------------------------- generator
class _PCG(ctypes.Structure):
    _fields_ = [("state_hi", ctypes.c_uint64), ("state_lo", ctypes.c_uint64),
                ("inc_hi", ctypes.c_uint64), ("inc_lo", ctypes.c_uint64)]


SEEDS = (0, 1, 5, 12345, 2**32 + 7, 2**63 - 1)


def _rng_fns(lib):
    lib.hs_pcg64_seed.argtypes = [ctypes.POINTER(_PCG), ctypes.c_ulonglong]
    lib.hs_pcg64_double.restype = ctypes.c_double
    lib.hs_pcg64_double.argtypes = [ctypes.POINTER(_PCG)]
    lib.hs_pcg64_uniform.restype = ctypes.c_double
    lib.hs_pcg64_uniform.argtypes = [ctypes.POINTER(_PCG), ctypes.c_double, ctypes.c_double]
    lib.hs_seedseq_generate.argtypes = [ctypes.c_ulonglong, ctypes.POINTER(ctypes.c_uint32), ctypes.c_int]
    return lib


@pytest.mark.parametrize("which", ["int128", "portable"])
@pytest.mark.parametrize("seed", SEEDS)
def test_generator_is_bit_identical_to_numpy(lib, lib_no_int128, which, seed):
    L = _rng_fns(lib if which == "int128" else lib_no_int128)
    words = (ctypes.c_uint32 * 8)()
    L.hs_seedseq_generate(seed, words, 8)
    assert list(words) == np.random.SeedSequence(seed).generate_state(8, np.uint32).tolist()
    g = _PCG()
    L.hs_pcg64_seed(ctypes.byref(g), seed)
    st = np.random.PCG64(seed).state["state"]
    assert (g.state_hi << 64 | g.state_lo, g.inc_hi << 64 | g.inc_lo) == (st["state"], st["inc"])
    got = [L.hs_pcg64_double(ctypes.byref(g)) for _ in range(3000)]
    got += [L.hs_pcg64_uniform(ctypes.byref(g), -0.37, 0.37) for _ in range(500)]
    rng = np.random.default_rng(seed)
    want = rng.random(3000).tolist() + rng.uniform(-0.37, 0.37, 500).tolist()
    assert got == want        # bit for bit


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("shape", [dict(n=1, hidden=1, y_lags=1, u_lags=0), dict(n=2), dict(n=5, hidden=9, weight_init=2.5),
                                   dict(n=3, hidden=7, y_lags=3, u_lags=1, eta=0.0, rho=0.0)])
def test_initial_weights_equal_the_cores(lib, seed, shape):
    cfg = ControllerConfig.default(seed=seed, **shape)
    for got, want in zip(NativeController(lib, cfg).network_params(), HyperstableController(cfg).network_params()):
        np.testing.assert_array_equal(got, want)


def test_caller_given_weights_start_the_same_controller(lib):
    cfg = ControllerConfig.default(2, seed=7)
    ref = NativeController(lib, cfg)
    given = NativeController(lib, cfg, weights=HyperstableController(cfg).network_params())
    rng = np.random.default_rng(3)
    for _ in range(30):
        r, y = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
        assert np.array_equal(ref.step(r, y), given.step(r, y))
    given.reset()
    for a, b in zip(given.network_params(), HyperstableController(cfg).network_params()):
        np.testing.assert_array_equal(a, b)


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
    rng = np.random.default_rng(9)
    r = rng.uniform(-1, 1.5, n)
    for k in range(samples):
        r = rng.uniform(-1, 1.5, n) if k % 30 == 0 or k < 5 else r
        y = rng.uniform(-2, 2, n)
        if k == 80:
            py.adapt = c.adapt = False
        if k == 100:
            py.adapt = c.adapt = True
        np.testing.assert_allclose(c.step(r, y), py.step(r, y), rtol=TOL, atol=TOL, err_msg=f"open loop sample {k}")
        _assert_same(py, c, k, "open loop")
    for a, b in zip(c.network_params(), py.network_params()):
        np.testing.assert_allclose(a, b, rtol=TOL, atol=TOL)
    assert c.t == py.t == samples


STATE_KEYS = ("a", "b", "p11", "p12", "p22", "nu_f", "k1", "k2", "k3", "k4", "y1", "e", "kp", "u",
              "g", "side", "left", "rx1", "rx2", "rnum", "rden", "uh", "rh", "fh", "qh", "W1h", "W2h", "Ia", "Ih")


def _c_state(c):
    out = {}
    for key in STATE_KEYS:
        count = ctypes.c_size_t()
        ptr = c.lib.hs_controller_state_array(c._mem, key.encode(), ctypes.byref(count))
        out[key] = np.ctypeslib.as_array(ptr, (count.value,)).copy()
    return out


def _record_loop(cfg, samples):
    """The Python controller in closed loop with the paper plant: (r, y, state before, u, diagnostics, state after)."""
    import plants
    from scenarios import paper_reference
    py, plant = HyperstableController(cfg), plants.create("paper")
    R = paper_reference(samples) * 0.8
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


def _recorded_loop(lib, cfg, samples=1500):
    """Every sample of a recorded closed loop, the C step started from the Python state:
    u, the diagnostics and the whole next state.

    This compares the step itself: run free, the loop amplifies rounding (see
    test_free_running_replay_is_as_close_as_the_cores_own_oracle).
    """
    c = NativeController(lib, cfg)
    for k, (r, y, before, u, dp, after) in enumerate(_record_loop(cfg, samples)):
        c.load_core_state(before)
        uc = c.step(r, y)
        dc = c.diagnostics()
        _close({"u": uc, **dc, **_c_state(c)}, {"u": u, **dp, **after}, ("u", *DIAG, *STATE_KEYS), f"loop sample {k}")
        assert np.array_equal(dc["spr_ok"], dp["spr_ok"]) and c.t == after["t"], k


def _diff(a: dict, b: dict) -> float:
    return max(float(np.max(np.abs(np.asarray(a[k], float) - np.asarray(b[k], float)))) for k in DIAG)


@pytest.mark.parametrize("kw", [kw for kw in CORE_CONFIGS if kw.get("loop", True) and kw.get("n", 2) == 2],
                         ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items()) or "default")
def test_free_running_replay_is_as_close_as_the_cores_own_oracle(lib, kw):
    """Replayed free-running, the C step stays within 1e-12 of the core, or where the loop
    amplifies rounding beyond that, within ten times the distance of the core's own oracle
    (tests/oracle.py, the plain composition of the pure functions) on the same sequence."""
    from oracle import ReferenceController
    cfg = ControllerConfig.default(2, seed=4, **kw)
    c, ref = NativeController(lib, cfg), ReferenceController(cfg)
    worst_oracle = 0.0
    for k, (r, y, before, u, dp, _) in enumerate(_record_loop(cfg, 1500)):
        c.adapt = ref.adapt = before["adapt"]
        uc, ur = c.step(r, y), ref.step(r, y)
        worst_oracle = max(worst_oracle, float(np.max(np.abs(ur - u))), _diff(ref.diagnostics(), dp))
        dist = max(float(np.max(np.abs(uc - u))), _diff(c.diagnostics(), dp))
        assert dist <= max(TOL, 10.0 * worst_oracle), (k, dist, worst_oracle)


@pytest.mark.parametrize("kw", CORE_CONFIGS, ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items()) or "default")
def test_native_step_equals_the_core_on_the_cores_equivalence_configs(lib, kw):
    kw = dict(kw)
    n = kw.pop("n", 2)
    loop = kw.pop("loop", True)
    cfg = ControllerConfig.default(n, seed=4, **kw)
    _open_loop(lib, cfg)
    if n == 2 and loop:
        _recorded_loop(lib, cfg)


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


# ---------------------------------------------------------------- settings
def test_presets_equal_the_cores(lib):
    for name, fn in (("default", lib.hs_config_default), ("paper", lib.hs_config_paper)):
        for n in (1, 2, 5):
            got = HsConfig()
            fn(ctypes.byref(got), n)
            want = config_to_c(ControllerConfig.preset(name, n))
            for field, _ in HsConfig._fields_:
                g, w = getattr(got, field), getattr(want, field)
                if hasattr(g, "_length_"):
                    g, w = list(g)[:n], list(w)[:n]
                assert g == w, (name, n, field)
            assert lib.hs_config_check(ctypes.byref(got), None, 0) == 0


BAD = [
    ("n", [0, 65]), ("y_lags", [0, 9]), ("u_lags", [-1, 9]), ("input_delay", [0, 9]), ("hidden", [0, 257]),
    ("eta", [-0.1, 10.5, math.nan, math.inf]), ("rho", [-1.0, 11.0]), ("train_passes", [-1, 101]),
    ("weight_init", [-0.5, 10.1]), ("f_max", [0.0, -1.0, 2e6, math.nan]), ("forgetting", [0.4, 1.2, 1e-300]),
    ("p0", [0.0, 2e12]), ("p_max", [0.0, 1e16]), ("hs_pole", [-0.1, 1.0]),
    ("a0", [1001.0, -2000.0, 1.6]), ("b0", [2e6, 20.0, -1.0, 0.04]), ("a_max", [0.0, 1001.0]),
    ("b_min", [0.0, 20.0, 1e7]), ("b_max", [2e6, 0.01]), ("sign_b", [0, 2, -2]), ("delta", [0.0, 101.0]),
    ("pole_max", [0.0, -1.0, -math.inf, math.nan]), ("kp_min", [-2e9, 20.0]), ("kp_max", [2e9, -1.0]),
    ("lam1", [-1.0, 1001.0]), ("lam2", [-1e-9]), ("lam3", [1e4]), ("lam4", [math.inf]),
    ("leakage", [1.0, -0.1]), ("dead_zone", [-1.0, 2e6]), ("normalize", [2, -1]), ("sign_projection", [3]),
    ("k3_min", [-2e9, 1.0]), ("k3_max", [2e9, -1.0]), ("k_scale", [0.0, -math.inf, math.nan]),
    ("k_max", [0.0, 2e9]), ("u_min", [6.0, -2e9]), ("u_max", [2e9, -6.0]), ("causal_adaptation", [2]),
    ("anti_windup", [5]), ("windup_partial", [2]), ("backoff", [0.0, 1.5, math.nan]),
    ("backoff_window", [0, 100001]), ("ref_predict", [2]), ("ref_forgetting", [0.4, 1.01]),
    ("backoff_recovery", [1.0, -0.1]),
    ("input_max", [0.0, 2e12]), ("seed", [2**63, 2**64 - 1]),
]
PER_CHANNEL = ("a0", "b0", "sign_b", "lam1", "lam2", "lam3", "lam4", "u_min", "u_max")


def test_the_c_settings_are_the_cores_fields_in_order_and_all_are_checked():
    from dataclasses import fields
    names = [f.name for f in fields(ControllerConfig)]
    assert [name for name, _ in HsConfig._fields_] == names
    assert {name for name, _ in BAD} == set(names) - {"output"}


def _bad_cases():
    for field, values in BAD:
        for v in values:
            yield field, v
    yield "eta", 0.0          # rho > 0 needs eta > 0
    yield "p0", 2e4           # p0 > p_max


@pytest.mark.parametrize("field,value", list(_bad_cases()))
def test_check_refuses_what_the_core_refuses_with_its_message(lib, field, value):
    good = ControllerConfig.default(2)
    c = config_to_c(good)
    if field in PER_CHANNEL:
        getattr(c, field)[1] = value                      # the second channel
        override = {field: (getattr(good, field)[0], value)}
    else:
        setattr(c, field, value)
        override = {field: value}
    with pytest.raises(ValueError) as want:
        ControllerConfig(**override) if field == "n" else ControllerConfig.default(2, **override)
    msg = ctypes.create_string_buffer(400)
    assert lib.hs_config_check(ctypes.byref(c), msg, 400) == 1
    assert msg.value.decode() == str(want.value)
    assert lib.hs_controller_size(ctypes.byref(c)) == 0
    mem = (ctypes.c_double * 4096)()
    assert lib.hs_controller_init(mem, ctypes.sizeof(mem), ctypes.byref(c), msg, 400) == 1


def test_check_refuses_an_unknown_output_kind_naming_the_kinds(lib):
    c = config_to_c(ControllerConfig.default(2))
    c.output = 3
    msg = ctypes.create_string_buffer(400)
    assert lib.hs_config_check(ctypes.byref(c), msg, 400) == 1
    assert msg.value.decode().startswith("output = 3: allowed: bipolar, sigmoid, linear")


def test_check_accepts_the_edges_the_core_accepts(lib):
    for kw in (dict(pole_max=math.inf, k_scale=math.inf), dict(forgetting=0.5, hs_pole=0.0, leakage=0.0),
               dict(forgetting=1.0, p0=1e4, seed=2**63 - 1, k_max=1e9, input_max=1e12),
               dict(eta=0.0, rho=0.0, train_passes=0, u_lags=0, y_lags=8, hidden=256)):
        c = config_to_c(ControllerConfig.default(3, **kw))
        msg = ctypes.create_string_buffer(400)
        assert lib.hs_config_check(ctypes.byref(c), msg, 400) == 0, (kw, msg.value)


def test_init_refuses_too_small_or_misaligned_memory(lib):
    c = config_to_c(ControllerConfig.default(2))
    size = lib.hs_controller_size(ctypes.byref(c))
    mem = (ctypes.c_double * (size // 8 + 2))()
    msg = ctypes.create_string_buffer(300)
    assert lib.hs_controller_init(mem, size - 8, ctypes.byref(c), msg, 300) == 1
    assert b"allowed: at least" in msg.value
    assert lib.hs_controller_init(ctypes.addressof(mem) + 4, size, ctypes.byref(c), msg, 300) == 1
    assert b"aligned" in msg.value
    assert lib.hs_controller_init(mem, size, ctypes.byref(c), msg, 300) == 0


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


# ------------------------------------------------------------------ kernels
def _dp(vals):
    arr = np.ascontiguousarray(vals, dtype=float)
    return arr, arr.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


@pytest.mark.parametrize("seed", range(20))
def test_rls_kernel_equals_the_cores_kernel_and_the_pure_functions(lib, seed):
    rng = np.random.default_rng(seed)
    x, theta = rng.normal(size=2) * 3, rng.normal(size=2)
    A = rng.normal(size=(2, 2))
    P = (A @ A.T + 0.1 * np.eye(2)) * rng.choice([1.0, 1e3])
    y, f0, nu_prev = rng.normal(), rng.uniform(-1, 1), rng.normal()
    hs = rng.choice([0.0, 0.3])
    s = K.RLSSettings(lam=rng.uniform(0.9, 1.0), p_max=500.0, p0=100.0, hs=hs)
    a, b, Pk, nu = K.rls_update(tuple(x), y, f0, tuple(theta), (P[0, 0], P[0, 1], P[1, 1]), s, nu_prev)
    st, sp = _dp([theta[0], theta[1], P[0, 0], P[0, 1], P[1, 1], nu_prev])
    xa, xp = _dp(x)
    _, setp = _dp([s.lam, s.hs, s.p_max, s.p0])
    lib.hs_kernel_rls(sp, xp, y, f0, setp)
    assert st.tolist() == [a, b, *Pk, nu]                  # the same operations: the same bits
    if hs == 0.0:
        th_ref, P_ref = rls_correct(theta, P, x, np.array(y - x @ theta - f0), s.lam)
        P_ref = bound_covariance(P_ref, s.p_max, s.p0)
        np.testing.assert_allclose(st[:2], th_ref, rtol=TOL, atol=TOL)
        np.testing.assert_allclose(st[2:5], [P_ref[0, 0], P_ref[0, 1], P_ref[1, 1]], rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_projection_kernel_equals_the_pure_projection(lib, sign):
    rng = np.random.default_rng(1)
    lo, hi = sorted((sign * 0.05, sign * 10.0))
    for _ in range(100):
        th, thp = _dp(rng.normal(scale=3, size=2))
        want = project(th.copy(), 1.5, 0.05, 10.0, np.array(sign))
        lib.hs_kernel_project(thp, 1.5, lo, hi)
        np.testing.assert_array_equal(th, want)
        assert tuple(th) == K.project(*want, 1.5, lo, hi)


@pytest.mark.parametrize("pole_max", [0.5, 0.3, 2e9, math.inf])
@pytest.mark.parametrize("delta", [1.0, 1.8, 0.2])
def test_spr_gain_kernel_equals_the_cores_kernel_and_the_pure_gain(lib, pole_max, delta):
    rng = np.random.default_rng(2)
    pole = None if math.isinf(pole_max) else pole_max
    spr = K.SPRSettings(delta - 1.0, pole, pole is not None and abs(delta - 1.0) > pole)
    for _ in range(200):
        a = rng.uniform(-1.5, 1.5)
        b = rng.choice([-1, 1]) * rng.uniform(0.05, 5)
        lo, hi = (0.0, 10.0) if b > 0 else (-10.0, 0.0)
        got = lib.hs_kernel_spr_gain(a, b, delta, pole_max, lo, hi)
        assert got == K.spr_gain(a, b, spr, lo, hi)
        want = spr_gain(np.array([a]), np.array([b]), delta, 0.0, 10.0, pole_max)[0][0]
        assert got == pytest.approx(want, rel=TOL, abs=TOL)


@pytest.mark.parametrize("seed", range(20))
def test_adaptive_gain_kernel_equals_the_cores_kernel_and_the_pure_law(lib, seed):
    rng = np.random.default_rng(seed)
    sign = float(rng.choice([-1.0, 1.0]))
    lam = tuple(rng.uniform(0, 0.5, 4))
    km = float(rng.choice([100.0, 1e9]))
    lo, hi = [-km, -km, -0.25, -km], [km, km, 0.5, km]
    if seed % 2:      # sign projection
        lo[0], hi[0] = (0.0, km) if sign > 0 else (-km, 0.0)
        lo[3], hi[3] = (-km, 0.0) if sign > 0 else (0.0, km)
    leak, dz, norm = float(rng.choice([0.0, 0.01])), float(rng.choice([0.0, 0.3])), bool(seed % 3)
    ks = [1.5, 2e9, math.inf][seed % 3]
    b = sign * rng.uniform(0.05, 1e3 if km > 1e3 else 5.0)
    k = tuple(rng.normal(size=4) * (1e7 if km > 1e3 else 1.0))
    q = tuple(rng.normal(size=4) * 2)
    e = float(rng.normal())
    leaked, new = K.adapt_gains(k, q, e, b, K.GainLaw(leak, dz, norm, None if math.isinf(ks) else ks),
                                K.GainChannel(sign, lam, tuple(lo), tuple(hi)))
    ka, kp_ = _dp(k)
    kn, knp = _dp(np.zeros(4))
    _, qp = _dp(q)
    _, setp = _dp([sign, *lam, *lo, *hi, leak, dz, float(norm), ks, b])
    lib.hs_kernel_adapt_gains(kp_, knp, qp, e, setp)
    assert tuple(ka) == leaked and tuple(kn) == new
    if km == 100.0:        # the pure law (its k3 range inside [-k_max, k_max])
        pure = adapt_gains(np.array(k)[:, None], np.array(q)[:, None], np.array([e]), np.array([sign]),
                           np.array(lam)[:, None], leak, dz, km, norm, bool(seed % 2), (-0.25, 0.5),
                           np.array([b]), ks)[:, 0]
        np.testing.assert_allclose(kn, pure, rtol=TOL, atol=TOL)


def test_control_law_kernel_equals_the_pure_law(lib):
    rng = np.random.default_rng(5)
    for _ in range(200):
        kp, ec = rng.normal(size=2)
        k, p = rng.normal(size=4), rng.normal(size=4) * 3
        _, kpp = _dp(k)
        _, pp = _dp(p)
        got = lib.hs_kernel_control_law(kp, ec, kpp, pp, -2.0, 2.0)
        assert got == K.control_law(kp, ec, tuple(k), tuple(p), -2.0, 2.0)[1]
        want = float(np.clip(control_law(np.array([kp]), np.array([ec]), k[:, None], p[:, None]), -2, 2)[0])
        assert got == pytest.approx(want, rel=TOL, abs=TOL)


@pytest.mark.parametrize("partial", [False, True])
def test_limit_step_kernel_equals_the_cores_kernel(lib, partial):
    rng = np.random.default_rng(6)
    sats = set()
    for _ in range(300):
        kp, ec = rng.normal(size=2)
        k, new, p = tuple(rng.normal(size=4)), tuple(rng.normal(size=4) * 2), tuple(rng.normal(size=4) * 2)
        kept, u, uc, sat = K.limit_step(kp, ec, k, new, p, -2.0, 2.0, partial)
        ka, kpt = _dp(k)
        _, knp = _dp(new)
        _, pp = _dp(p)
        _, setp = _dp([kp, ec, -2.0, 2.0, float(partial)])
        out, outp = _dp(np.zeros(3))
        lib.hs_kernel_limit_step(kpt, knp, pp, setp, outp)
        assert tuple(ka) == kept and tuple(out) == (u, uc, float(sat))
        sats.add(sat)
    assert sats == {-1, 0, 1}


def test_backoff_kernel_equals_the_cores_kernel(lib):
    rng = np.random.default_rng(7)
    bo = K.Backoff(0.5, 40.0, 0.001)
    _, setp = _dp(list(bo))
    g, side, left = 1.0, 0.0, 0.0
    s, sp = _dp([g, side, left])
    for _ in range(500):
        sat = int(rng.choice([-1, 0, 0, 0, 0, 1]))
        g, side, left = K.backoff_update(g, side, left, sat, bo)
        lib.hs_kernel_backoff(sp, sat, setp)
        assert tuple(s) == (g, side, left)
    assert g < 1.0


def test_reference_prediction_kernel_equals_the_cores_kernel(lib):
    rng = np.random.default_rng(8)
    num = den = 0.0
    s, sp = _dp([num, den])
    r1 = r2 = 0.3
    for k in range(300):
        r = float(np.sin(0.05 * k)) if k < 150 else float(rng.choice([0.5, 1.0]))
        want, num, den = K.predict_reference(r, r1, r2, num, den, 0.98, 2)
        _, rp = _dp([r, r1, r2])
        assert lib.hs_kernel_reference(sp, rp, 0.98, 2) == want and tuple(s) == (num, den)
        r1, r2 = r, r1


# --------------------------------------------------------------- benchmark
def test_benchmark_runs_and_refuses_bad_arguments(lib):
    us = bench_step_us(lib, 2, 2000)
    assert 0.0 < us < 1e4
    assert bench_step_us(lib, 0, 10) < 0 and bench_step_us(lib, 2, 0) < 0
