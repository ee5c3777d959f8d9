"""The C plants and small models (controller_fmu/native/src/hs_plant*.c) against the Python ones.

The C files are compiled into a library in tmp_path and called through ctypes:
each plant equals its Python model to 1e-12 over long runs with seeded random
inputs (and random parameters), fails where the Python model raises (same
message, block untouched), and validates parameters with plants.base.check_params'
messages.  The PI baseline equals DiscretePI; the reference table and the
pass-through do what their Python runtimes do.
"""
import ctypes
import math
import struct
from dataclasses import fields

import numpy as np
import pytest
from native_plants_lib import MSG, CPlant, arr, plant_library

import plants
from controller_fmu.core.pi import DiscretePI
from plants.base import PlantError


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    return plant_library(tmp_path_factory.mktemp("native_plants"))


# ---------------------------------------------------------------- registry
def test_registry_matches_python(lib):
    assert lib.hs_plant_count() == len(plants.REGISTRY)   # the core five and the zoo (hs_plant_zoo.c)
    for name in plants.REGISTRY:
        cls, info = plants.get(name), lib.hs_plant_find(name.encode()).contents
        assert (info.n_u, info.n_y, bool(info.discrete)) == (cls.n_u, cls.n_y, cls.discrete)
        assert info.class_name.decode() == cls.__name__
        assert info.params_class.decode() == cls.Params.__name__
        fs = fields(cls.Params)
        assert info.n_params == len(fs)
        for i, f in enumerate(fs):
            assert info.param_names[i].decode() == f.name
            assert info.param_default[i] == f.default
            lo, hi = f.metadata.get("low"), f.metadata.get("high")
            assert info.param_low[i] == (-math.inf if lo is None else lo)
            assert info.param_high[i] == (math.inf if hi is None else hi)
    assert not lib.hs_plant_find(b"nonesuch")


# ------------------------------------------------------------ equivalence
def _inputs(name, rng, n):
    if name == "quadruple_tank":
        return rng.uniform(-1.0, 11.0, (n, 2))   # beyond [0, v_max] too: the clip is exercised
    scale = {"paper": 0.6, "narendra": 1.0, "switching": 1.0, "coupled3": 0.5}[name]
    return rng.uniform(-scale, scale, (n, plants.get(name).n_u))


def _random_params(name, rng):
    """Parameters near the defaults (+-10 %), inside the ranges."""
    cls = plants.get(name)
    out = {}
    for f in fields(cls.Params):
        v = f.default * (1 + rng.uniform(-0.1, 0.1)) if f.name not in ("switch_at", "d_eps") else f.default
        hi = f.metadata.get("high")
        out[f.name] = min(v, hi) if hi is not None else v
    return out


@pytest.mark.parametrize("name", ["paper", "narendra", "quadruple_tank", "switching", "coupled3"])
@pytest.mark.parametrize("seed", [0, 1])
def test_plant_equals_python(lib, name, seed):
    rng = np.random.default_rng(seed)
    params = _random_params(name, rng) if seed else {}
    py = plants.create(name, **params)
    cp = CPlant(lib, name, list(params.values()) if params else None, Ts=1.0)
    assert cp.rc == 0, cp.msg.value
    np.testing.assert_allclose(cp.y, py.y, rtol=0, atol=1e-12)
    n = 3000   # past the switching plant's switch at sample 1500
    U = _inputs(name, rng, n)
    dts = rng.choice([1.0, 0.3, 2.7, 0.5], n) if not py.discrete else np.ones(n)
    worst = 0.0
    for k in range(n):
        y_py = py.step(U[k], float(dts[k]) if not py.discrete else None)
        rc, msg = cp.step(U[k], float(dts[k]))
        assert rc == 0, msg
        y_c = cp.y
        worst = max(worst, float(np.max(np.abs(y_c - y_py) / np.maximum(1.0, np.abs(y_py)))))
    assert worst <= 1e-12, f"{name}: largest difference {worst:g}"
    assert lib.hs_plant_samples(cp.mem) == n
    assert np.abs(py.y).max() > 1e-3   # the run did something


def test_switching_switches_at_its_sample(lib):
    """The C model changes its coefficients at sample switch_at, as the Python one."""
    params = [f.default for f in fields(plants.get("switching").Params)]
    params[0] = 3.0
    py, early, late = plants.create("switching", switch_at=3), CPlant(lib, "switching", params), \
        CPlant(lib, "switching", [1e9] + params[1:])
    for k in range(1, 6):
        y_py = py.step([1.0, 1.0])
        early.step([1.0, 1.0])
        late.step([1.0, 1.0])
        assert list(early.y) == list(y_py)
        assert (list(early.y) == list(late.y)) == (k < 3)   # samples 1, 2 before the switch


# --------------------------------------------------------------- failures
def _py_error(plant, u_seq):
    for u in u_seq:
        try:
            plant.step(u)
        except PlantError as exc:
            return str(exc)
    return None


@pytest.mark.parametrize("name, u_seq", [
    ("paper", [[2.0, -1.0 / 0.38], [0.0, 0.0]]),                  # D = 1 + y1 y2 = 0 at sample 2
    ("coupled3", [[1.0 / 0.6, -2.0, 0.0], [0.0, 0.0, 0.0]]),           # D = 1 + y1 y2 = 0
])
def test_plant_error_same_message_state_untouched(lib, name, u_seq):
    expected = _py_error(plants.create(name), u_seq)
    assert expected is not None
    cp = CPlant(lib, name)
    for u in u_seq:
        before = bytes(cp.mem.raw)
        rc, msg = cp.step(u)
        if rc:
            assert rc == 1
            assert msg == expected
            assert bytes(cp.mem.raw) == before
            break
    else:
        pytest.fail("the C plant did not fail")


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_refused(lib, bad):
    cp = CPlant(lib, "paper")
    cp.step([0.1, 0.2])
    before = bytes(cp.mem.raw)
    rc, msg = cp.step([0.0, bad])
    assert rc == 2
    assert msg == f"u[2] = {bad!r} is not finite; allowed: finite values"
    assert bytes(cp.mem.raw) == before


@pytest.mark.parametrize("name, field, value", [
    ("quadruple_tank", "gamma1", 1.5), ("quadruple_tank", "A1", 0.0), ("quadruple_tank", "max_step", -1.0),
    ("paper", "d_eps", -1e-3), ("switching", "switch_at", -2.0), ("coupled3", "c2", math.nan),
    ("narendra", "b", math.inf), ("quadruple_tank", "kc", 1e-7),
])
def test_parameter_messages_equal_check_params(lib, name, field, value):
    cls = plants.get(name)
    with pytest.raises(ValueError) as exc:
        cls(**{field: value})
    params = [value if f.name == field else f.default for f in fields(cls.Params)]
    cp = CPlant(lib, name, params)
    assert cp.rc == 1
    assert cp.msg.value.decode() == str(exc.value)


@pytest.mark.parametrize("Ts", [0.0, -1.0, math.nan, math.inf])
def test_bad_Ts_refused(lib, Ts):
    cp = CPlant(lib, "paper", Ts=Ts)
    assert cp.rc == 1
    assert cp.msg.value.decode() == f"Ts = {Ts!r} is out of range; allowed: (0, inf) seconds"


def test_tank_refuses_non_positive_dt(lib):
    cp = CPlant(lib, "quadruple_tank")
    before = bytes(cp.mem.raw)
    rc, msg = cp.step([3.0, 3.0], 0.0)
    assert rc == 1 and "dt = 0.0 is out of range" in msg
    assert bytes(cp.mem.raw) == before


# -------------------------------------------------------- the block itself
def test_block_is_relocatable_and_validated(lib):
    rng = np.random.default_rng(3)
    a = CPlant(lib, "quadruple_tank")
    for u in rng.uniform(0, 8, (50, 2)):
        a.step(u, 1.0)
    b = CPlant(lib, "quadruple_tank")
    ctypes.memmove(b.mem, a.mem, len(a.mem))   # a saved state, restored elsewhere
    for u in rng.uniform(0, 8, (50, 2)):
        a.step(u, 0.7)
        b.step(u, 0.7)
    assert bytes(a.mem.raw) == bytes(b.mem.raw)
    msg = ctypes.create_string_buffer(MSG)
    size = len(a.mem)
    assert lib.hs_plant_validate_block(a.mem, size, a.info, msg, MSG) == 0
    assert lib.hs_plant_validate_block(a.mem, size - 8, a.info, msg, MSG) == 1
    assert "bytes" in msg.value.decode()
    assert lib.hs_plant_validate_block(a.mem, size, lib.hs_plant_find(b"paper"), msg, MSG) == 1
    assert "quadruple_tank" in msg.value.decode()
    raw = bytearray(a.mem.raw)
    bad = bytearray(raw)
    bad[0] ^= 0xFF                            # the tag
    assert lib.hs_plant_validate_block(arr_bytes(bad), size, a.info, msg, MSG) == 1
    bad = bytearray(raw)
    struct.pack_into("<d", bad, size - 8, math.nan)   # the last level h4
    assert lib.hs_plant_validate_block(arr_bytes(bad), size, a.info, msg, MSG) == 1
    assert "h[4]" in msg.value.decode()
    bad = bytearray(raw)
    struct.pack_into("<d", bad, 32 + 8 * 10, 2.0)   # gamma1 (p[10]) out of [0, 1]
    assert lib.hs_plant_validate_block(arr_bytes(bad), size, a.info, msg, MSG) == 1
    assert msg.value.decode().startswith("QuadrupleTankParams.gamma1 = 2.0 is out of range")


def arr_bytes(b):
    return ctypes.create_string_buffer(bytes(b), len(b))


# ------------------------------------------------------------------ the PI
def _pi(lib, kp, ki, lo, hi):
    n = len(kp)
    mem = ctypes.create_string_buffer(lib.hs_pi_size(n))
    msg = ctypes.create_string_buffer(MSG)
    rc = lib.hs_pi_init(mem, len(mem), n, arr(kp), arr(ki), arr(lo), arr(hi), msg, MSG)
    return rc, mem, msg.value.decode()


def test_pi_equals_discrete_pi(lib):
    rng = np.random.default_rng(7)
    kp, ki, lo, hi = [0.8, 0.3, 1.5], [0.2, 0.05, 0.4], [-1.0, -2.0, -0.5], [1.0, 2.0, 0.5]
    py = DiscretePI(kp, ki, lo, hi)
    rc, mem, msg = _pi(lib, kp, ki, lo, hi)
    assert rc == 0, msg
    u_c, e_c, m = arr([0] * 3), arr([0] * 3), ctypes.create_string_buffer(MSG)
    limited = 0
    for _ in range(4000):
        r, y = rng.uniform(-2, 2, 3), rng.uniform(-2, 2, 3)
        u_py = py.step(r, y)
        assert lib.hs_pi_step(mem, arr(r), arr(y), u_c, m, MSG) == 0
        np.testing.assert_allclose(u_c[:3], u_py, rtol=0, atol=1e-12)
        lib.hs_pi_output(mem, u_c, e_c)
        np.testing.assert_allclose(e_c[:3], py.e, rtol=0, atol=1e-12)
        limited += int(np.sum((u_py == lo) | (u_py == hi)))
    assert limited > 100          # the conditional integration was exercised
    assert lib.hs_pi_validate_block(mem, len(mem), 3, m, MSG) == 0
    assert lib.hs_pi_validate_block(mem, len(mem), 2, m, MSG) == 1


def test_pi_bad_input_and_parameters(lib):
    rc, mem, _ = _pi(lib, [1.0, 1.0], [0.1, 0.1], [-1, -1], [1, 1])
    before = bytes(mem.raw)
    m, u = ctypes.create_string_buffer(MSG), arr([0, 0])
    assert lib.hs_pi_step(mem, arr([0.0, math.nan]), arr([0, 0]), u, m, MSG) == 2
    assert m.value.decode() == "r[2] = nan is not finite; allowed: finite values"
    assert lib.hs_pi_step(mem, arr([0.0, 0.0]), arr([-math.inf, 0]), u, m, MSG) == 2
    assert m.value.decode() == "y[1] = -inf is not finite; allowed: finite values"
    assert bytes(mem.raw) == before
    rc, _, msg = _pi(lib, [1.0, math.inf], [0.1, 0.1], [-1, -1], [1, 1])
    assert rc == 1 and msg == "kp[2] = inf is out of range; allowed: finite values"
    rc, _, msg = _pi(lib, [1.0, 1.0], [0.1, 0.1], [-1, 2.0], [1, 1])
    assert rc == 1 and msg == "u_min[2] = 2.0 must be below u_max[2]"


# ------------------------------------------------- reference, pass-through
def test_reference_table(lib):
    table = np.arange(12, dtype=float).reshape(4, 3) + 0.5
    mem = ctypes.create_string_buffer(lib.hs_ref_size(3, 4))
    m = ctypes.create_string_buffer(MSG)
    assert lib.hs_ref_init(mem, len(mem), 3, 4, arr(table.ravel()), m, MSG) == 0
    r = arr([0, 0, 0])
    for next_k, row in [(0, 0), (1, 0), (2, 1), (4, 3), (9, 3)]:   # held after the last sample
        lib.hs_ref_output(mem, next_k, r)
        assert r[:3] == list(table[row])
    assert lib.hs_ref_validate_block(mem, len(mem), m, MSG) == 0
    assert lib.hs_ref_validate_block(mem, len(mem) - 8, m, MSG) == 1
    bad = table.copy()
    bad[2, 1] = math.nan
    assert lib.hs_ref_init(mem, len(mem), 3, 4, arr(bad.ravel()), m, MSG) == 1
    assert m.value.decode() == "reference table row 3, r[2] = nan is not finite; allowed: finite values"


def test_pass_through(lib):
    src = (ctypes.c_int * 3)(2, 0, 2)
    mem = ctypes.create_string_buffer(lib.hs_pass_size(3))
    m = ctypes.create_string_buffer(MSG)
    assert lib.hs_pass_init(mem, len(mem), 3, 3, src, m, MSG) == 0
    out = arr([0, 0, 0])
    lib.hs_pass_output(mem, arr([1.5, 2.5, 3.5]), out)
    assert out[:3] == [3.5, 1.5, 3.5]
    assert lib.hs_pass_validate_block(mem, len(mem), m, MSG) == 0
    bad = (ctypes.c_int * 1)(3)
    assert lib.hs_pass_init(mem, len(mem), 3, 1, bad, m, MSG) == 1
    assert m.value.decode() == "source[1] = 3 is out of range; allowed: 0 .. 2"


# ---------------------------------------------------------------- messages
def test_repr_double_equals_python(lib):
    rng = np.random.default_rng(11)
    values = [0.0, -0.0, 1.0, 0.1, 1e-9, 1e16, 1e15, 123456789012345678.0, 1e-5, 1e-4, 0.0001234,
              5e-324, 1.7976931348623157e308, -2.5, 3.0, 1500.0, math.nan, math.inf, -math.inf]
    values += list(rng.standard_normal(300) * 10.0 ** rng.integers(-30, 30, 300))
    buf = ctypes.create_string_buffer(64)
    for v in values:
        lib.hs_repr_double(buf, 64, float(v))
        assert buf.value.decode() == repr(float(v))
