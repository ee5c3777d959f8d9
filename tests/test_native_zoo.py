"""The C plant zoo (controller_fmu/native/src/hs_plant_zoo.c) against plants.ZOO.

The plant sources are compiled into a library in tmp_path and called through
ctypes: the registry holds every plant of plants.REGISTRY with the Python
interface; each zoo plant equals its Python model to 1e-12 over long runs with
seeded random inputs (default and random parameters; the unstable plants under a
stabilising feedback; the heater with random step lengths; the drifting gain over
several periods of its sample-count clock; the noisy plant's Box-Muller noise from
numpy's PCG64); it fails where the Python model raises (same message, block
untouched) and validates parameters with plants.base.check_params' messages.
Then each zoo plant is exported with build_native_fmu, fmpy's validation finds no
problem, and a co-simulation in fmpy equals the Python plant.
"""
from __future__ import annotations

import ctypes
import math
import struct
from dataclasses import fields

import native_plants_lib
import numpy as np
import pytest
from native_plants_lib import plant_library

import plants
from plants.base import PlantError

ZOO = list(getattr(plants, "ZOO", {}))
HS_ZOO_WORDS = 8     # hs_plant_zoo.h
QT_LEVELS = 4        # the block ends with the quadruple tank's four levels, after the zoo's words


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    return plant_library(tmp_path_factory.mktemp("native_zoo"))


def defaults(name):
    return {f.name: f.default for f in fields(plants.get(name).Params)}


class CPlant(native_plants_lib.CPlant):
    """The shared C plant driver with the zoo's block layout."""

    def zoo_offset(self):
        """Byte offset of the zoo's extra words in the block."""
        return len(self.mem) - 8 * (QT_LEVELS + HS_ZOO_WORDS)


# ---------------------------------------------------------------- registry
def test_zoo_is_registered():
    assert len(ZOO) >= 12       # the zoo of issue 14 (plants.ZOO)


def test_registry_holds_every_python_plant(lib):
    """Every registered Python plant has a C model with the same interface, nothing else."""
    assert lib.hs_plant_count() == len(plants.REGISTRY)
    c_names = [lib.hs_plant_at(i).contents.name.decode() for i in range(lib.hs_plant_count())]
    assert sorted(c_names) == plants.names()
    assert c_names[-len(ZOO):] == ZOO           # after the five core plants, in the order of plants.ZOO
    assert not lib.hs_plant_at(lib.hs_plant_count()) and not lib.hs_plant_at(-1)
    for name in plants.REGISTRY:
        cls, info = plants.get(name), lib.hs_plant_find(name.encode()).contents
        assert (info.n_u, info.n_y, bool(info.discrete)) == (cls.n_u, cls.n_y, cls.discrete), name
        assert info.class_name.decode() == cls.__name__
        assert info.params_class.decode() == cls.Params.__name__
        fs = fields(cls.Params)
        assert info.n_params == len(fs), name
        for i, f in enumerate(fs):
            assert info.param_names[i].decode() == f.name
            assert info.param_default[i] == f.default, (name, f.name)
            lo, hi = f.metadata.get("low"), f.metadata.get("high")
            assert info.param_low[i] == (-math.inf if lo is None else lo), (name, f.name)
            assert info.param_high[i] == (math.inf if hi is None else hi), (name, f.name)


# ------------------------------------------------------------ equivalence
#: input amplitude, and the feedback gain k of u = v - k y(t) that keeps the unstable plants bounded
DRIVE = {"resonant": (1.0, 0.0), "real_poles": (1.0, 0.0), "lead_zero": (1.0, 0.0),
         "input_coupled": (1.0, 0.0), "tanh_actuator": (6.0, 0.0), "nonmonotone": (5.0, 0.0),
         "unstable1": (1.0, 2.3), "unstable2": (1.0, 3.875), "drifting_gain": (2.0, 0.0),
         "noisy": (1.0, 0.0), "heater": (60.0, 0.0), "weak_actuator": (5.0, 0.0),
         "dead_time": (1.0, 0.0), "inverse_response": (1.0, 0.0), "three_lags": (1.0, 0.0), "zones3": (1.0, 0.0),
         "integrating": (1.0, 0.5), "load_step": (1.0, 0.0), "gain_jumps": (1.0, 0.0)}


def _random_params(name, rng):
    """Parameters near the defaults (+-10 %), inside their ranges; a random whole seed."""
    out = {}
    for f in fields(plants.get(name).Params):
        v = f.default * (1 + rng.uniform(-0.1, 0.1))
        if f.name == "seed":
            v = float(rng.integers(0, 2**40))
        if f.name == "delay":
            v = float(rng.integers(1, 9))
        lo, hi = f.metadata.get("low"), f.metadata.get("high")
        out[f.name] = min(max(v, -math.inf if lo is None else lo), math.inf if hi is None else hi)
    return out


def _drive(name, rng, n):
    amp, _ = DRIVE[name]
    v = rng.uniform(-amp, amp, (n, plants.get(name).n_u))
    if name == "heater":
        v += amp * 0.8               # mostly in [0, 100] %, beyond both ends too: sat(u) is exercised
    return v


@pytest.mark.parametrize("name", ZOO)
@pytest.mark.parametrize("seed", [0, 1])
def test_zoo_plant_equals_python(lib, name, seed):
    rng = np.random.default_rng(100 + seed)
    params = _random_params(name, rng) if seed else {}
    py = plants.create(name, **params)
    cp = CPlant(lib, name, params)
    assert cp.rc == 0, cp.msg.value
    assert list(cp.y) == list(py.y)                 # the initial output (the heater at T_amb)
    n = 5000                                        # five periods of the drifting gain's T = 1000
    V = _drive(name, rng, n)
    dts = rng.choice([1.0, 0.3, 2.7, 0.5, 12.0], n) if not py.discrete else np.ones(n)
    k_fb = DRIVE[name][1]
    worst = 0.0
    for k in range(n):
        u = V[k] - k_fb * py.y
        y_py = py.step(u, float(dts[k]) if not py.discrete else None)
        rc, msg = cp.step(u, float(dts[k]))
        assert rc == 0, msg
        worst = max(worst, float(np.max(np.abs(cp.y - y_py) / np.maximum(1.0, np.abs(y_py)))))
    assert worst <= 1e-12, f"{name}: largest difference {worst:g}"
    assert lib.hs_plant_samples(cp.mem) == n
    assert np.ptp([py.step(v - k_fb * py.y, 1.0)[0] for v in V[:50]]) > 1e-3   # the plant does something
    assert cp.validate() == (0, cp.msg.value.decode())


@pytest.mark.parametrize("delay", range(1, 9))
def test_dead_time_equals_python_for_every_delay(lib, delay):
    """Each dead time 1 .. 8 reads its own word of the C input history (u(t-2) .. u(t-7) in the extra words)."""
    py, cp = plants.create("dead_time", delay=float(delay)), CPlant(lib, "dead_time", {"delay": float(delay)})
    ys = []
    for u in np.random.default_rng(delay).uniform(-1, 1, 400):
        ys.append(py.step([u])[0])
        assert cp.step([u]) == (0, cp.msg.value.decode()) and cp.y[0] == ys[-1]
    imp = CPlant(lib, "dead_time", {"delay": float(delay)})
    seen = []
    for k in range(10):
        imp.step([1.0 if k == 0 else 0.0])
        seen.append(imp.y[0])
    assert seen.index(next(v for v in seen if v)) == delay - 1          # u(0) first shows in y(delay)


def test_drifting_gain_follows_the_sample_count(lib):
    """a(t), b(t) at t - 1 = k: from y = 0 and u = 1, y(1) = b0 + b1, y(2) = a(1) y(1) + b(1)."""
    p = defaults("drifting_gain")
    cp = CPlant(lib, "drifting_gain", {"T": 4.0})
    cp.step([1.0])
    assert cp.y[0] == p["b0"] + p["b1"]
    cp.step([1.0])
    w = 2.0 * math.pi * 1 / 4.0
    assert cp.y[0] == (p["a0"] + p["a1"] * math.sin(w)) * (p["b0"] + p["b1"]) + p["b0"] + p["b1"] * math.cos(w)


def test_heater_is_the_exact_solution(lib):
    """One step of dt from T_amb at full power: T_inf - (T_inf - T_amb) exp(-dt / tau)."""
    p = defaults("heater")
    cp = CPlant(lib, "heater")
    assert list(cp.y) == [p["T_amb"]]
    cp.step([250.0], 3.0)                            # saturated at u_max
    T_inf = p["T_amb"] + p["K"] * p["u_max"]
    assert cp.y[0] == T_inf + (p["T_amb"] - T_inf) * math.exp(-3.0 / p["tau"])
    before = bytes(cp.mem.raw)
    for dt in (0.0, -1.0, math.nan, math.inf):
        rc, msg = cp.step([50.0], dt)
        assert rc == 1 and msg == f"dt = {dt!r} is out of range; allowed: (0, inf) seconds"
        assert bytes(cp.mem.raw) == before


def test_noisy_generator_is_numpys_pcg64(lib):
    """After n steps the C block holds numpy's PCG64 state (two draws per sample) and x."""
    seed = 123456789012
    py, cp = plants.create("noisy", seed=seed), CPlant(lib, "noisy", {"seed": seed})
    rng = np.random.default_rng(5)
    for u in rng.uniform(-1, 1, 777):
        py.step([u])
        cp.step([u])
    assert cp.y[0] == py.y[0]
    off = cp.zoo_offset()
    x, s_hi, s_lo, i_hi, i_lo = struct.unpack_from("<d4Q", cp.mem.raw, off)
    st = py.get_state()["extra"]
    assert x == st["x"]
    assert (s_hi << 64 | s_lo) == st["rng"]["state"]["state"]
    assert (i_hi << 64 | i_lo) == st["rng"]["state"]["inc"]
    ref = np.random.default_rng(seed)
    ref.random(2 * 777)
    assert st["rng"]["state"] == ref.bit_generator.state["state"]   # two random() per sample


def test_noisy_noise_is_standard_normal():
    """The Box-Muller noise has the moments of N(0, 1) (x held at 0 by u = 0)."""
    py = plants.create("noisy", sigma=1.0, seed=7)
    w = np.array([py.step([0.0])[0] for _ in range(40000)])
    assert abs(w.mean()) < 0.02 and abs(w.std() - 1.0) < 0.02
    assert abs(np.mean(w ** 4) - 3.0) < 0.1                     # the kurtosis of a Gaussian
    assert abs(np.mean(np.abs(w) < 1.0) - 0.6827) < 0.01


# --------------------------------------------------------------- failures
@pytest.mark.parametrize("name, params, u_seq", [
    # inputs are bounded (|u| <= 1e6): a plant leaves its domain by its own growth
    ("unstable1", {"a": 100.0}, [[1e6]] * 200),                  # 100^k 1e6 overflows near k = 151
])
def test_plant_error_same_message_state_untouched(lib, name, params, u_seq):
    py, cp = plants.create(name, **params), CPlant(lib, name, params)
    for u in u_seq:
        before_c, before_py = bytes(cp.mem.raw), py.get_state()
        try:
            py.step(u)
        except PlantError as exc:
            rc, msg = cp.step(u)
            assert (rc, msg) == (1, str(exc))
            assert bytes(cp.mem.raw) == before_c
            assert py.get_state() == before_py
            break
        assert cp.step(u) == (0, cp.msg.value.decode())
    else:
        pytest.fail("the Python plant did not fail")


@pytest.mark.parametrize("name", ["unstable1", "lead_zero", "input_coupled"])
def test_an_input_beyond_the_bound_is_refused_like_the_python_plant(lib, name):
    py, cp = plants.create(name), CPlant(lib, name)
    u = [1.7e308] * py.n_u
    before = bytes(cp.mem.raw)
    with pytest.raises(ValueError) as exc:
        py.step(u)
    rc, msg = cp.step(u)
    assert rc == 2 and msg == str(exc.value) and bytes(cp.mem.raw) == before


def test_non_finite_input_refused(lib):
    cp = CPlant(lib, "input_coupled")
    cp.step([0.1, 0.2])
    before = bytes(cp.mem.raw)
    for bad in (math.nan, math.inf, -math.inf):
        rc, msg = cp.step([0.0, bad])
        assert rc == 2 and msg == f"u[2] = {bad!r} is not finite; allowed: finite values"
        assert bytes(cp.mem.raw) == before


@pytest.mark.parametrize("name, field, value", [
    ("resonant", "rho", 1.0), ("resonant", "w", -0.1), ("resonant", "w", 3.2), ("real_poles", "p2", -1.0),
    ("tanh_actuator", "s", 0.0), ("drifting_gain", "T", 0.5), ("noisy", "sigma", -0.01),
    ("noisy", "seed", -1.0), ("noisy", "seed", 2e15), ("noisy", "seed", 2.5), ("heater", "tau", 0.0),
    ("heater", "K", math.nan), ("heater", "u_max", math.inf), ("weak_actuator", "b", -math.inf),
    ("lead_zero", "b1", math.nan), ("unstable2", "p1", math.inf), ("input_coupled", "b21", math.nan),
    ("nonmonotone", "c2", math.inf), ("unstable1", "c", math.nan),
    ("dead_time", "delay", 2.5), ("dead_time", "delay", 0.0), ("dead_time", "delay", 9.0), ("dead_time", "b", math.nan),
    ("inverse_response", "p1", 1.0), ("inverse_response", "k2", math.inf), ("three_lags", "tau", 0.0),
    ("three_lags", "K", math.nan), ("zones3", "b23", math.inf), ("integrating", "q", math.nan),
    ("load_step", "period", 0.5), ("load_step", "load", -math.inf), ("gain_jumps", "b_lo", math.nan),
    ("gain_jumps", "period", 0.0),
])
def test_parameter_messages_equal_python(lib, name, field, value):
    with pytest.raises(ValueError) as exc:
        plants.create(name, **{field: value})
    cp = CPlant(lib, name, {field: value})
    assert cp.rc == 1
    assert cp.msg.value.decode() == str(exc.value)


def test_every_zoo_parameter_range_is_checked(lib):
    """Just outside each finite bound the C refuses with Python's message; on it both accept."""
    checked = 0
    for name in ZOO:
        for f in fields(plants.get(name).Params):
            for bound, outside in (("low", -1), ("high", 1)):
                b = f.metadata.get(bound)
                if b is None:
                    continue
                bad = b + outside * max(abs(b), 1.0) * 1e-6
                with pytest.raises(ValueError) as exc:
                    plants.create(name, **{f.name: bad})
                cp = CPlant(lib, name, {f.name: bad})
                assert (cp.rc, cp.msg.value.decode()) == (1, str(exc.value))
                plants.create(name, **{f.name: float(b)})
                assert CPlant(lib, name, {f.name: float(b)}).rc == 0
                checked += 1
    assert checked >= 10


# -------------------------------------------------------- the block itself
def test_noisy_block_is_relocatable_and_validated(lib):
    rng = np.random.default_rng(3)
    a = CPlant(lib, "noisy", {"seed": 42.0})
    for u in rng.uniform(-1, 1, 50):
        a.step([u])
    b = CPlant(lib, "noisy")
    ctypes.memmove(b.mem, a.mem, len(a.mem))     # a saved state, restored elsewhere
    for u in rng.uniform(-1, 1, 50):
        a.step([u])
        b.step([u])
    assert bytes(a.mem.raw) == bytes(b.mem.raw)
    assert a.validate()[0] == 0
    raw, off = bytearray(a.mem.raw), a.zoo_offset()
    bad = bytearray(raw)
    struct.pack_into("<d", bad, off, math.nan)                # x
    assert a.validate(bad) == (1, "plant state: the noisy plant's x is not finite")
    bad = bytearray(raw)
    struct.pack_into("<Q", bad, off + 32, 2)                  # the generator's increment, even
    assert a.validate(bad)[0] == 1 and "increment" in a.msg.value.decode()
    bad = bytearray(raw)
    struct.pack_into("<d", bad, 32 + 8 * 3, 1.5)              # seed (p[3]) not whole
    assert a.validate(bad)[0] == 1 and "whole" in a.msg.value.decode()
    c = CPlant(lib, "heater")
    assert c.validate(raw) == (1, "plant state is of plant noisy; expected: heater")


@pytest.mark.parametrize("name, words", [("dead_time", 6), ("inverse_response", 2), ("three_lags", 3)])
def test_issue21_extra_state_is_validated(lib, name, words):
    """The state words of the plants of hs_plant_zoo2.c: each non-finite word is refused, a good block kept."""
    a = CPlant(lib, name)
    for u in np.random.default_rng(4).uniform(-1, 1, 20):
        a.step([u])
    raw, off = bytearray(a.mem.raw), a.zoo_offset()
    assert a.validate(bytes(raw)) == (0, a.msg.value.decode())
    for j in range(words):
        bad = bytearray(raw)
        struct.pack_into("<d", bad, off + 8 * j, math.inf)
        assert a.validate(bad) == (1, f"plant state: the {name} plant's state holds a non-finite value"), j
    if name == "dead_time":
        bad = bytearray(raw)
        struct.pack_into("<d", bad, 32 + 8 * 2, 2.5)              # delay (p[2]) not whole
        assert a.validate(bad) == (1, "plant state: the dead-time plant's delay is not a whole number")


def test_reset_reseeds(lib):
    """A fresh block of the same seed repeats the noise; another seed draws other noise."""
    runs = []
    for seed in (3.0, 3.0, 4.0):
        cp = CPlant(lib, "noisy", {"seed": seed})
        ys = []
        for _ in range(20):
            cp.step([0.0])
            ys.append(cp.y[0])
        runs.append(ys)
    assert runs[0] == runs[1] and runs[0] != runs[2]


# ------------------------------------------------------------------ FMUs
fmpy = pytest.importorskip("fmpy")


@pytest.fixture(scope="module")
def space(tmp_path_factory):
    """A module folder with its own XDG cache (exports never touch the user's)."""
    root = tmp_path_factory.mktemp("native_zoo_fmu")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_CACHE_HOME", str(root / "cache"))
        yield root


def _slave(path, workdir):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(str(path))
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path), unzipdir=str(workdir)),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="zoo")
    s.instantiate()
    return s, {v.name: v.valueReference for v in md.modelVariables}


def _cosim(s, vr, py, V, hs, k_fb, t, ks):
    """Drive FMU instance s and Python plant py alike over samples ks; the largest difference and t."""
    uv, yv = [vr[f"u[{i + 1}]"] for i in range(py.n_u)], [vr[f"y[{i + 1}]"] for i in range(py.n_y)]
    worst = 0.0
    for k in ks:
        u = V[k] - k_fb * py.y
        s.setReal(uv, list(u))
        s.doStep(t, float(hs[k]))
        t += float(hs[k])
        want = py.step(u, float(hs[k]) if not py.discrete else None)
        worst = max(worst, float(np.max(np.abs(np.array(s.getReal(yv)) - want) / np.maximum(1.0, np.abs(want)))))
    return worst, t


@pytest.mark.parametrize("name", ZOO)
def test_zoo_fmu_exports_validates_and_equals_python(space, name):
    from fmpy.validation import validate_fmu

    from controller_fmu.export import plant_identifier, plant_settings
    from controller_fmu.native.export import build_native_fmu
    params = {"seed": 11.0} if name == "noisy" else {}
    path = build_native_fmu("plant", plant_settings(name, 1.0, params), space / name, plant_identifier(name))
    assert validate_fmu(str(path)) == []
    s, vr = _slave(path, space / f"x_{name}")
    py = plants.create(name, **params)
    yv = [vr[f"y[{i + 1}]"] for i in range(py.n_y)]
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    assert s.getReal(yv) == list(py.y)
    rng = np.random.default_rng(9)
    V, k_fb = _drive(name, rng, 300), DRIVE[name][1]
    hs = rng.choice([1.0, 0.25, 3.5], 300) if not py.discrete else np.ones(300)   # the heater: any step
    worst, t = _cosim(s, vr, py, V, hs, k_fb, 0.0, range(150))
    saved, py_saved, t_saved = s.getFMUstate(), py.get_state(), t
    more, _ = _cosim(s, vr, py, V, hs, k_fb, t, range(150, 300))
    assert max(worst, more) <= 1e-12, f"{name}: largest difference {max(worst, more):g}"
    end = s.getReal(yv)
    s.setFMUstate(saved)                        # back to sample 150, the second half again
    py.set_state(py_saved)
    _cosim(s, vr, py, V, hs, k_fb, t_saved, range(150, 300))
    assert s.getReal(yv) == end == list(py.y)
    s.freeFMUstate(saved)
    s.terminate()
    s.freeInstance()
