"""The supervisor (D25) of the native step (controller_fmu/native/src/hs_supervise.c) equals the
Python core's: every sample of the recorded closed loops where it acts (tests/supervisor_cases.py:
the delay switch, the conservative law and its return, the conservative law for good) to 1e-12,
the whole state included; a block taken in any mode continues bit-identically; a block whose
supervisor is not one is refused, by the validation and by the step, with the state untouched."""
import ctypes
import math
import json
import struct

import numpy as np
import pytest

import plants
from controller_fmu.core import ControllerConfig, HyperstableController
from controller_fmu.native.ctypes_controller import STATE_KEYS, NativeController, compile_shared, load_library
from supervisor_cases import CASES, closed_loop, continue_alike, square

TOL = 1e-12


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    out = tmp_path_factory.mktemp("native_sup") / "libhs_controller.so"
    return load_library(compile_shared(out))


def _array(c, key):
    count = ctypes.c_size_t()
    ptr = c.lib.hs_controller_state_array(c._mem, key.encode(), ctypes.byref(count))
    return np.ctypeslib.as_array(ptr, (count.value,))


def _state(c):
    return {key: _array(c, key).copy() for key in STATE_KEYS}


@pytest.mark.parametrize("case", list(CASES))
def test_every_sample_of_a_loop_where_it_acts_equals_the_core(lib, case):
    """The C step started from the core's state before each sample gives the core's u and its
    whole next state (the bank, the evidence, the modes, the delay in use) within 1e-12."""
    plant, params, samples, period, delay_max, want = CASES[case]
    cfg = ControllerConfig.default(1, seed=0, delay_max=delay_max)
    py, c, p = HyperstableController(cfg), NativeController(lib, cfg), plants.create(plant, **params)
    R = square(samples, period)
    seen = []
    for k in range(samples):
        y = np.array(p.y, dtype=float)
        before = py.get_state()
        u = py.step(R[k], y)
        c.load_core_state(before)
        uc = c.step(R[k], y)
        after, got = py.get_state(), _state(c)
        np.testing.assert_allclose(uc, u, rtol=TOL, atol=TOL, err_msg=f"sample {k}: u")
        g = np.concatenate([np.ravel(got[key]) for key in STATE_KEYS])
        w = np.concatenate([np.ravel(np.asarray(after[key], dtype=float)) for key in STATE_KEYS])
        if not np.all(np.abs(g - w) <= TOL + TOL * np.abs(w)):
            for key in STATE_KEYS:
                np.testing.assert_allclose(got[key], np.ravel(after[key]), rtol=TOL, atol=TOL,
                                           err_msg=f"sample {k}: {key}")
        now = (float(got["mode"][0]), float(got["dl"][0]))
        if not seen or seen[-1] != now:
            seen.append(now)
        p.step(u, 1.0)
    # the loop went through the transitions the case names, in their order
    assert seen[1:] == want, seen


@pytest.mark.parametrize("excuse", [0.5, math.inf])
def test_every_sample_of_a_followed_set_point_equals_the_core(lib, excuse):
    """The loop whose reversals the set-point makes (supervisor_cases.FOLLOWED), with a stretch
    without adaptation: the C step from the core's state gives the core's u and whole state on
    every sample.  With D24's excuse the share stays low; without it (inf) the supervisor acts."""
    from supervisor_cases import FOLLOWED
    plant, params, samples, period, amp = FOLLOWED
    cfg = ControllerConfig.default(1, seed=0, delay_max=8, reversal_excuse=excuse)
    py, c, p = HyperstableController(cfg), NativeController(lib, cfg), plants.create(plant, **params)
    R = square(samples, period, high=amp, low=-amp)
    both, flip, modes = 0, 0.0, set()
    for k in range(samples):
        y = np.array(p.y, dtype=float)
        py.adapt = not 600 <= k < 700
        before = py.get_state()
        before["adapt"] = py.adapt
        u = py.step(R[k], y)
        c.load_core_state(before)
        np.testing.assert_allclose(c.step(R[k], y), u, rtol=TOL, atol=TOL, err_msg=f"sample {k}: u")
        after, got = py.get_state(), _state(c)
        for key in ("flo", "fhi", "rlo", "rhi", "flip", "mode"):
            np.testing.assert_allclose(got[key], np.ravel(after[key]), rtol=TOL, atol=TOL, err_msg=f"{k}: {key}")
        both += bool(got["flo"][0] > 0 and got["fhi"][0] > 0)
        flip = max(flip, float(got["flip"][0]))
        modes.add(float(got["mode"][0]))
        p.step(u, 1.0)
    if excuse == 0.5:   # both limits within the window on most samples, yet the share stayed low
        assert both > 0.7 * samples and flip < 0.1 and modes == {0.0}, (both, flip, modes)
    else:
        assert 1.0 in modes, modes


@pytest.mark.parametrize("case", list(CASES))
def test_run_free_the_c_step_makes_the_cores_transitions(lib, case):
    """Free-running (each its own loop), the C controller changes mode and delay at the samples
    the core does."""
    plant, params, samples, period, delay_max, want = CASES[case]
    cfg = ControllerConfig.default(1, seed=0, delay_max=delay_max)
    R = square(samples, period)
    _, core_events = closed_loop(HyperstableController(cfg), plant, params, R)
    c, p, events, last = NativeController(lib, cfg), plants.create(plant, **params), [], (0.0, 1.0)
    for k in range(samples):
        p.step(c.step(R[k], p.y), 1.0)
        now = (float(_array(c, "mode")[0]), float(_array(c, "dl")[0]))
        if now != last:
            events.append((k, *now))
            last = now
    assert events == core_events
    assert [e[1:] for e in events] == want


@pytest.mark.parametrize("stop, delay_max, where", [(400, 8, (0.0, 3.0)), (550, 1, (1.0, 1.0)),
                                                     (1100, 1, (2.0, 1.0))])
def test_a_block_taken_in_any_mode_continues_bit_identically(lib, stop, delay_max, where):
    cfg = ControllerConfig.default(1, seed=0, delay_max=delay_max)
    a, p, R = NativeController(lib, cfg), plants.create("dead_time", delay=3.0), square(1400, 100)
    for k in range(stop):
        p.step(a.step(R[k], p.y), 1.0)
    assert (float(_array(a, "mode")[0]), float(_array(a, "dl")[0])) == where
    snap, plant_state = a.block(), p.get_state()
    b = NativeController(lib, cfg)
    assert b.validate(snap) == ""
    b.set_block(snap)
    q = plants.create("dead_time", delay=3.0)
    q.set_state(plant_state)
    continue_alike(a, b, p, q, R, stop)


def _patch_array(c, data: bytes, key: str, i: int, value: float) -> bytes:
    """``data`` (c's block) with element ``i`` of state array ``key`` set to ``value``."""
    count = ctypes.c_size_t()
    ptr = c.lib.hs_controller_state_array(c._mem, key.encode(), ctypes.byref(count))
    at = ctypes.addressof(ptr.contents) - ctypes.addressof(c._mem) + 8 * i
    return data[:at] + struct.pack("<d", value) + data[at + 8:]


@pytest.mark.parametrize("key, value, why", [("mode", 3.0, "mode"), ("mode", 0.5, "mode"), ("dl", 2.0, "dl"),
                                             ("dl", 9.0, "dl"), ("dl", 2.5, "dl"), ("sel", 0.0, "sel"), ("sel", 9.0, "sel"),
                                             ("failed", 256.0, "failed"), ("held", -1.0, "held"),
                                             ("flo", -1.0, "flo"), ("fhi", 0.5, "fhi"), ("fhi", 9.0, "fhi")])
def test_a_supervisor_that_is_not_one_is_refused(lib, key, value, why):
    """validate / set_block refuse it (the target untouched), the step refuses it when it was
    written into the block, and the core's set_state refuses the same values.  (A block's delay
    in use is its header's d; dl = 2 against d = 3 is refused by the validation, while the step
    takes a dl in 1 .. 8 written into the block as the delay in use: that is how a core state is
    loaded.)"""
    cfg = ControllerConfig.default(1, seed=0, delay_max=8)
    c, R = NativeController(lib, cfg), square(300, 100)
    p = plants.create("dead_time", delay=3.0)
    for k in range(300):
        p.step(c.step(R[k], p.y), 1.0)
    good = c.block()
    bad = _patch_array(c, good, key, 0, value)
    target = NativeController(lib, cfg)
    before = target.block()
    msg = target.validate(bad)
    assert "supervisor (D25)" in msg and why in msg, msg
    with pytest.raises(ValueError):
        target.set_block(bad)
    assert target.block() == before
    if (key, value) == ("dl", 2.0):
        return
    # written through hs_controller_state_array: the step refuses, changes nothing, says why
    _array(c, key)[0] = value
    held = c.block()
    with pytest.raises(ValueError, match="supervisor"):
        c.step([1.0], [0.0])
    assert c.block() == held
    # the core refuses the same state
    py = HyperstableController(cfg)
    state = json.loads(json.dumps(py.get_state()))
    state[key][0] = value
    with pytest.raises(ValueError, match=f"supervisor.*{why}"):
        py.set_state(state)


@pytest.mark.parametrize("scenario, seed, kind", [("drifting_gain", 9, "stands_out"), ("drifting_gain", 9, "excite"),
                                                  ("resonant97_sine", 3, "edge"), ("resonant97_sine", 4, "wait")])
def test_a_switch_the_evidence_refuses_is_refused_alike(lib, scenario, seed, kind):
    """Zoo runs where the bank's selection passes the ratio test but the evidence is not clean
    (it does not stand out: a spoilt model in use; the loop is not excited; the bank's edge), or
    where the conservative law waits because the bank settled on one of its two longest delays:
    the C step, started from the core's state on every sample, gives the core's u and state, and
    the refusal of that kind happened."""
    from controller_fmu.core.reference.supervise import DELAY_RATIO, DWELL, EXCITE, SETTLE, failed, stands_out
    from scenarios.scenario.spec import find
    from scenarios.studies.pi_tuning import make_plant
    from scenarios.studies.zoo import ZOO_DIR
    sc = find(str(ZOO_DIR / f"{scenario}.toml"))
    cfg = ControllerConfig.preset("default", sc.n, **dict(sc.overrides, seed=seed, delay_max=8))
    py, c, p, R = HyperstableController(cfg), NativeController(lib, cfg), make_plant(sc, seed), sc.reference(seed)
    refused = {"stands_out": 0, "edge": 0, "excite": 0, "wait": 0}
    for k in range(len(R)):
        y = np.array(p.y, dtype=float)
        before = py.get_state()
        u = py.step(R[k], y)
        c.load_core_state(before)
        np.testing.assert_allclose(c.step(R[k], y), u, rtol=TOL, atol=TOL, err_msg=f"sample {k}")
        after, got = py.get_state(), _state(c)
        for key in ("mode", "dl", "sel", "failed", "since", "ex", "flo", "fhi", "flip", "sJ", "sth", "sP", "a", "b"):
            np.testing.assert_allclose(got[key], np.ravel(after[key]), rtol=TOL, atol=TOL, err_msg=f"{k}: {key}")
        J, sel, d = [row[0] for row in after["sJ"]], int(after["sel"][0]), int(after["dl"][0])
        if after["mode"][0] == 0 and sel != d and after["held"][0] >= SETTLE and J[sel - 1] < DELAY_RATIO * J[d - 1]:
            if sel >= 7:
                refused["edge"] += 1
            elif after["ex"][0] < EXCITE:
                refused["excite"] += 1
            elif not stands_out(J, sel, 8):
                refused["stands_out"] += 1
        if (after["mode"][0] == 1 and after["since"][0] >= DWELL and after["held"][0] >= SETTLE and sel >= 7
                and not failed(after["failed"][0], sel)):
            refused["wait"] += 1
        p.step(u, sc.Ts)
    assert refused[kind] > 0, refused


@pytest.mark.parametrize("key, value", [("rlo", math.nan), ("rhi", math.inf), ("rlo", -math.inf)])
def test_a_kept_set_point_that_is_not_finite_is_refused(lib, key, value):
    """rlo, rhi (the set-points D25's excuse keeps) not finite: the block's validation names the
    array and the value, set_block refuses it (the target untouched), the step refuses it, and
    the core's set_state refuses the same state."""
    cfg = ControllerConfig.default(1, seed=0, delay_max=8)
    c, R, p = NativeController(lib, cfg), square(300, 100), plants.create("dead_time", delay=3.0)
    for k in range(300):
        p.step(c.step(R[k], p.y), 1.0)
    bad = _patch_array(c, c.block(), key, 0, value)
    target = NativeController(lib, cfg)
    before = target.block()
    msg = target.validate(bad)
    assert f"{key}[0] = " in msg and "finite" in msg, msg
    with pytest.raises(ValueError):
        target.set_block(bad)
    assert target.block() == before
    _array(c, key)[0] = value
    held = c.block()
    with pytest.raises(ValueError, match=key):
        c.step([1.0], [0.0])
    assert c.block() == held
    state = HyperstableController(cfg).get_state()
    state[key][0] = value
    with pytest.raises(ValueError, match=key):
        HyperstableController(cfg).set_state(state)


def test_two_channels_that_want_two_delays_equal_the_core(lib):
    """The two-delay loop of tests/test_supervisor.py: the C step from the core's state on every
    sample gives the core's u and whole state (the failed masks of both channels included)."""
    from supervisor_cases import TwoDeadTimes, two_channel_reference
    cfg = ControllerConfig.default(2, seed=0)
    py, c, plant, R = HyperstableController(cfg), NativeController(lib, cfg), TwoDeadTimes(), two_channel_reference(1800)
    modes = set()
    for k in range(len(R)):
        y = plant.y
        before = py.get_state()
        u = py.step(R[k], y)
        c.load_core_state(before)
        np.testing.assert_allclose(c.step(R[k], y), u, rtol=TOL, atol=TOL, err_msg=f"sample {k}")
        after, got = py.get_state(), _state(c)
        for key in STATE_KEYS:
            np.testing.assert_allclose(got[key], np.ravel(after[key]), rtol=TOL, atol=TOL, err_msg=f"{k}: {key}")
        modes.add(tuple(int(m) for m in after["mode"]))
        plant.step(u)
    assert (2, 0) in modes


def test_with_the_supervisor_off_its_mode_is_0_and_nothing_else_is_taken(lib):
    """delay_max = 0: a block or a core state with mode 7 is refused, by the validation and by
    set_state of both Python controllers; the output mode[i] is 0 with the supervisor off, whatever
    a caller writes into the block."""
    from controller_fmu.core.reference import ReferenceController
    cfg = ControllerConfig.default(1, seed=0, delay_max=0)
    c = NativeController(lib, cfg)
    c.step([1.0], [0.0])
    bad = _patch_array(c, c.block(), "mode", 0, 7.0)
    assert "mode (0 with delay_max = 0)" in NativeController(lib, cfg).validate(bad)
    _array(c, "mode")[0] = 7.0          # written into the block: the output stays 0
    c.step([1.0], [0.0])
    assert c.value("mode", 0) == 0
    for cls in (HyperstableController, ReferenceController):
        py = cls(cfg)
        state = json.loads(json.dumps(py.get_state()))
        state["mode"][0] = 7.0
        with pytest.raises(ValueError, match="mode"):
            py.set_state(state)


def test_the_delay_output_follows_the_state_written(lib):
    """hs_controller_value's delay is the state's dl (what a caller wrote through
    hs_controller_state_array), not a copy that waits for the next step."""
    c = NativeController(lib, ControllerConfig.default(1, seed=0, delay_max=8))
    c.step([1.0], [0.0])
    _array(c, "dl")[0] = 3.0
    assert c.value("delay", 0) == 3
