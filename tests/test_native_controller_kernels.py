"""The native controller's generator and kernels (controller_fmu/native/src/hs_kernels.c,
hs_laws.h, hs_rng.c) equal numpy's and the core's.

numpy's generator reproduced bit for bit (with and without ``__int128``), the initial
weights, each per-channel kernel against the core's kernel (the same bits) and the reference
implementation's function for its step (controller_fmu/core/reference/, to 1e-12), the
sources' build hygiene and the benchmark.
"""
import ctypes
import math
import shutil
import subprocess

import numpy as np
import pytest

from controller_fmu.core import ControllerConfig, HyperstableController
from controller_fmu.core import _kernels as K
from controller_fmu.core.reference import (adapt_gains, bound_covariance, control_law, guarded_gain,
                                           prediction_error, project, rls_correct, spr_gain)
from controller_fmu.native.ctypes_controller import (SOURCES, SRC_DIR, NativeController, bench_step_us,
                                                     compile_shared, load_library)

TOL = 1e-12
OWN_SOURCES = (*SOURCES, "hs_bench.c")
#: the controller's headers: its interface and the private ones of its files
OWN_HEADERS = ("hs_controller.h", "hs_block.h", "hs_laws.h")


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
    for name in OWN_SOURCES + OWN_HEADERS:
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
@pytest.mark.parametrize("shape", [dict(n=1, hidden=1, y_lags=1, u_lags=0), dict(n=2),
                                   dict(n=5, hidden=9, weight_init=2.5),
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

# ------------------------------------------------------------------ kernels
def _dp(vals):
    arr = np.ascontiguousarray(vals, dtype=float)
    return arr, arr.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


@pytest.mark.parametrize("seed", range(20))
def test_rls_kernel_equals_the_cores_kernel_and_the_reference(lib, seed):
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
    # the reference's step 1: the (filtered, D15) prediction error, the correction, the bound (D7)
    nu_ref = prediction_error(np.array([y]), x[None], theta[None], np.array([f0]), np.array([nu_prev]), hs)[0]
    th_ref, P_ref = rls_correct(theta, P, x, np.array(nu_ref), s.lam)
    P_ref = bound_covariance(P_ref, s.p_max, s.p0)
    assert nu == pytest.approx(nu_ref, rel=TOL, abs=TOL)
    np.testing.assert_allclose(st[:2], th_ref, rtol=TOL, atol=TOL)
    np.testing.assert_allclose(st[2:5], [P_ref[0, 0], P_ref[0, 1], P_ref[1, 1]], rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_projection_kernel_equals_the_reference_projection(lib, sign):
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
def test_spr_gain_kernel_equals_the_cores_kernel_and_the_reference_gain(lib, pole_max, delta):
    rng = np.random.default_rng(2)
    spr = K.SPRSettings.of(delta, pole_max)
    for _ in range(200):
        a = rng.uniform(-1.5, 1.5)
        b = rng.choice([-1, 1]) * rng.uniform(0.05, 5)
        lo, hi = (0.0, 10.0) if b > 0 else (-10.0, 0.0)
        got = lib.hs_kernel_spr_gain(a, b, delta, pole_max, lo, hi)
        assert got == K.spr_gain(a, b, spr, lo, hi)
        want = spr_gain(np.array([a]), np.array([b]), delta, 0.0, 10.0, pole_max)[0][0]
        assert got == pytest.approx(want, rel=TOL, abs=TOL)


def test_guarded_gain_kernel_equals_the_cores_kernel_and_the_reference_gain(lib):
    """Step 6 under the limit-cycle guard (D17), on models inside and outside the unit circle."""
    rng = np.random.default_rng(12)
    for _ in range(400):
        a = rng.uniform(-1.5, 1.5)
        b = rng.choice([-1, 1]) * rng.uniform(0.05, 5)
        kp, g = rng.uniform(-3, 3), rng.choice([1.0, 0.5, rng.uniform(0.01, 1)])
        lo, hi = (0.0, 10.0) if b > 0 else (-10.0, 0.0)
        got = lib.hs_kernel_guarded_gain(kp, a, b, g, lo, hi)
        assert got == K.guarded_gain(kp, a, b, g, lo, hi)
        want = guarded_gain(np.array([kp]), np.array([a]), np.array([b]), np.array([g]), 0.0, 10.0)[0]
        assert got == pytest.approx(want, rel=TOL, abs=TOL)
    # backing off never leaves an unstable model unstable: |a - b kp| <= 1 at g -> 0
    for a in (1.4, -1.3):
        for b in (0.5, -2.0):
            kp = 1.1 * a / b
            assert abs(a - b * lib.hs_kernel_guarded_gain(kp, a, b, 1e-9, -10.0, 10.0)) <= 1.0 + 1e-9


@pytest.mark.parametrize("seed", range(20))
def test_adaptive_gain_kernel_equals_the_cores_kernel_and_the_reference_law(lib, seed):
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
    rate = float(rng.uniform(1.0, 8.0))          # D23's factor on the step
    leaked, new = K.adapt_gains(k, q, e, b, K.GainLaw(leak, dz, norm, None if math.isinf(ks) else ks),
                                K.GainChannel(sign, lam, tuple(lo), tuple(hi)), rate)
    ka, kp_ = _dp(k)
    kr, krp = _dp(np.zeros(4))
    lib.hs_kernel_adapt_gains_rate(kp_, krp, qp, e, setp, rate)
    assert tuple(ka) == leaked and tuple(kr) == new
    if km == 100.0:        # the reference law (its k3 range inside [-k_max, k_max])
        want = adapt_gains(np.array(k)[:, None], np.array(q)[:, None], np.array([e]), np.array([sign]),
                           np.array(lam)[:, None], leak, dz, km, norm, bool(seed % 2), (-0.25, 0.5),
                           np.array([b]), ks)[:, 0]
        np.testing.assert_allclose(kn, want, rtol=TOL, atol=TOL)


def test_control_law_kernel_equals_the_reference_law(lib):
    rng = np.random.default_rng(5)
    for _ in range(200):
        kp, ec = rng.normal(size=2)
        k, p = rng.normal(size=4), rng.normal(size=4) * 3
        _, kpp = _dp(k)
        _, pp = _dp(p)
        z = float(rng.choice([0.0, rng.normal()]))      # the integral of D21, 0 or not
        got = lib.hs_kernel_control_law(kp, ec, kpp, pp, -2.0, 2.0, z)
        assert got == K.control_law(kp, ec, tuple(k), tuple(p), -2.0, 2.0, z)[1]
        want = float(np.clip(control_law(np.array([kp]), np.array([ec]), k[:, None], p[:, None],
                                         np.array([z])), -2, 2)[0])
        assert got == pytest.approx(want, rel=TOL, abs=TOL)


@pytest.mark.parametrize("partial", [False, True])
def test_limit_step_kernel_equals_the_cores_kernel(lib, partial):
    rng = np.random.default_rng(6)
    sats = set()
    for _ in range(300):
        kp, ec = rng.normal(size=2)
        k, new, p = tuple(rng.normal(size=4)), tuple(rng.normal(size=4) * 2), tuple(rng.normal(size=4) * 2)
        z = float(rng.choice([0.0, rng.normal()]))
        kept, u, uc, sat = K.limit_step(kp, ec, k, new, p, -2.0, 2.0, partial, z)
        ka, kpt = _dp(k)
        _, knp = _dp(new)
        _, pp = _dp(p)
        _, setp = _dp([kp, ec, -2.0, 2.0, float(partial), z])
        out, outp = _dp(np.zeros(3))
        lib.hs_kernel_limit_step(kpt, knp, pp, setp, outp)
        assert tuple(ka) == kept and tuple(out) == (u, uc, float(sat))
        sats.add(sat)
    assert sats == {-1, 0, 1}


@pytest.mark.parametrize("aw", [False, True])
def test_integral_kernel_equals_the_cores_kernel(lib, aw):
    rng = np.random.default_rng(9)
    z, frozen, bounded = 0.0, 0, 0
    for _ in range(500):
        ec, b, g = float(rng.normal()), float(rng.uniform(0.05, 2.0)), float(rng.uniform(0.1, 1.0))
        sat = float(rng.choice([-1.0, 0.0, 0.0, 1.0]))
        gain, keep = float(rng.choice([0.15, 1.0])), float(rng.choice([0.98, 1.0]))
        _, setp = _dp([gain, keep, -1.0, 1.5, float(aw)])
        want = K.integral_update(z, ec, b, g, sat, gain, keep, -1.0, 1.5, aw)
        got = lib.hs_kernel_integral(z, ec, b, g, sat, setp)
        assert got == want
        frozen += aw and sat * ec > 0
        bounded += want in (-1.0, 1.5)
        z = want
    assert bounded > 0 and (frozen > 0) == aw


def test_ringing_guard_kernel_equals_the_cores_kernel(lib):
    rng = np.random.default_rng(10)
    rg = K.RingGuard(0.8, 0.002)
    st = (0.0, 0.0, 0.0, 0.0, 0.0, 1.0)          # c0, c1, c2, e1, e2, q
    s, sp = _dp(list(st))
    lows = 0
    for k in range(600):
        # stretches of an alternating error (ringing), of noise, of a smooth error
        ec = [(-1.0) ** k * 0.5 * 0.97 ** (k % 50), float(rng.normal()) * 0.1, 0.2 * np.sin(0.05 * k)][k // 200]
        c0, c1, c2, e1, e2, q = st
        st = K.ring_update(ec, c0, c1, c2, e1, e2, q, rg)
        lib.hs_kernel_ring(sp, ec, rg.factor, rg.recovery)
        assert tuple(s) == st
        lows += st[5] < 0.5
    assert lows > 0 and st[5] > 0.5               # backed off while ringing, recovering after


def test_backoff_kernel_equals_the_cores_kernel(lib):
    rng = np.random.default_rng(7)
    bo = K.Backoff(0.5, 40.0, 0.001, 0.5)
    _, setp = _dp(list(bo))
    g, side, left, rs = 1.0, 0.0, 0.0, 0.0
    s, sp = _dp([g, side, left, rs])
    excused = 0
    for k in range(500):
        sat = int(rng.choice([-1, 0, 0, 0, 0, 1]))
        # a set-point that sometimes jumps (D24 excuses a reversal it made) and an error
        r, e = float(np.sin(0.3 * k) + rng.choice([0.0, 2.0 * sat])), float(rng.normal())
        before = g
        g, side, left, rs2 = K.backoff_update(g, side, left, sat, bo, r, e, rs)
        excused += sat != 0 and sat == -s[1] and g == before
        rs = rs2
        lib.hs_kernel_backoff(sp, sat, r, e, setp)
        assert tuple(s) == (g, side, left, rs)
    assert g < 1.0 and excused > 0


def test_rate_kernels_equal_the_cores_kernels(lib):
    """D23: the gains' and the integral's adaptive rates."""
    rng = np.random.default_rng(11)
    mean, m = (0.0,) * 4, 1.0
    s, sp = _dp([*mean, m])
    zm, zmean = 1.0, 0.0
    z, zp = _dp([zmean, zm])
    peak = 1.0
    for k in range(600):
        # a gradient that keeps its direction, then one that alternates
        q = tuple(1.0 + 0.1 * rng.normal(size=4))
        ea = float(0.05 + 0.01 * rng.normal()) * (1.0 if k < 300 else (-1.0) ** k)
        mean, m = K.rate_update(q, ea, mean, m, 8.0)
        _, qp = _dp(q)
        lib.hs_kernel_rate(sp, qp, ea, 8.0)
        assert tuple(s) == (*mean, m)
        zmean, zm = K.integral_rate_update(ea, zmean, zm, 2.0)
        lib.hs_kernel_integral_rate(zp, ea, 2.0)
        assert tuple(z) == (zmean, zm)
        peak = max(peak, m)
    assert peak == 8.0 and m == 1.0 and zm == 1.0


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
