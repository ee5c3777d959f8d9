"""FMI 2.0 rules at the call level, one case a row, for both backends.

A row: the FMU kind, the call (a function of the instance that returns the
fmi2Status it got), the status the FMI standard names, a fragment of the
message that must be logged, and whether the instance must afterwards behave
exactly as an undisturbed twin (``state``: nothing changed).  Every instance is
stepped to k = 10 first, alike with its twin.
"""
from __future__ import annotations

import ctypes
import math
import time
from pathlib import Path

import pytest

from fmpy.fmi2 import fmi2CallbackFunctions

from fault_support import (DISCARD, DO_STEP_STATUS, ERROR, LAST_SUCCESSFUL_TIME, OK, PENDING_STATUS, TERMINATED,
                           Slave, assert_same_future, inputs_of)

K = 10            # steps done before the case
HUGE = 1e300


def _step(t, h):
    return lambda s: s.call("doStep", t, h)


def _status(fn, kind, ctype):
    def call(s):
        value = ctype()
        st = getattr(s.s.dll, fn)(s.s.component, kind, ctypes.byref(value))
        call.value = value.value
        return st
    return call


def _huge_input(name):
    def call(s):
        s.set(name, HUGE)
        return s.call("doStep", float(K), 1.0)
    return call


def _nan_input(name):
    def call(s):
        s.set(name, math.nan)
        return s.call("doStep", float(K), 1.0)
    return call


CASES = [
    # id, kind, call, status, message fragment, nothing changed
    ("huge_h", "controller", _step(K, HUGE), ERROR, "communicationStepSize", True),
    ("huge_h_plant", "plant", _step(K, HUGE), ERROR, "communicationStepSize", True),
    ("huge_h_continuous_plant", "tank", _step(K, HUGE), ERROR, "communicationStepSize", True),
    ("huge_h_pi", "pi", _step(K, HUGE), ERROR, "communicationStepSize", True),
    ("h_beyond_the_cap", "controller", _step(K, 1.5e7), ERROR, "10000000", True),   # 10^7 on both backends
    ("h_beyond_the_cap_plant", "plant", _step(K, 1.5e7), ERROR, "10000000", True),
    ("zero_h", "controller", _step(K, 0.0), ERROR, "communicationStepSize", True),
    ("negative_h", "controller", _step(K, -1.0), ERROR, "communicationStepSize", True),
    ("nan_h", "controller", _step(K, math.nan), ERROR, "communicationStepSize", True),
    ("inf_h", "plant", _step(K, math.inf), ERROR, "communicationStepSize", True),
    ("time_backwards", "controller", _step(K - 5, 1.0), ERROR, "currentCommunicationPoint", True),
    ("time_backwards_plant", "plant", _step(K - 1, 1.0), ERROR, "currentCommunicationPoint", True),
    ("nan_time", "controller", _step(math.nan, 1.0), ERROR, "currentCommunicationPoint", True),
    ("huge_input_controller", "controller", _huge_input("y[1]"), DISCARD, "y[1]", True),
    ("nan_input_controller", "controller", _nan_input("r[2]"), DISCARD, "r[2]", True),
    ("huge_input_plant", "plant", _huge_input("u[1]"), DISCARD, "u[1]", True),
    ("huge_input_tank", "tank", _huge_input("u[2]"), DISCARD, "u[2]", True),
    ("nan_input_plant", "plant", _nan_input("u[2]"), DISCARD, "u[2]", True),
    ("huge_input_pi", "pi", _huge_input("y[2]"), DISCARD, "y[2]", True),
    ("status_do_step", "controller", _status("fmi2GetStatus", DO_STEP_STATUS, ctypes.c_int), DISCARD, None, True),
    ("status_pending_string", "controller", _status("fmi2GetStringStatus", PENDING_STATUS, ctypes.c_char_p),
     DISCARD, None, True),
    ("status_integer", "controller", _status("fmi2GetIntegerStatus", DO_STEP_STATUS, ctypes.c_int), DISCARD,
     None, True),
    ("status_real_other", "controller", _status("fmi2GetRealStatus", DO_STEP_STATUS, ctypes.c_double), DISCARD,
     None, True),
    ("status_boolean_other", "controller", _status("fmi2GetBooleanStatus", DO_STEP_STATUS, ctypes.c_int),
     DISCARD, None, True),
    ("setup_after_init", "controller", lambda s: s.call("setupExperiment", None, 0.0, 0.0), ERROR, None, True),
    ("enter_init_after_init", "controller", lambda s: s.call("enterInitializationMode"), ERROR, None, True),
    ("exit_init_after_init", "controller", lambda s: s.call("exitInitializationMode"), ERROR, None, True),
    ("unknown_value_reference", "controller", lambda s: s.call("getReal", [100000]), ERROR, "100000", True),
    ("set_output", "controller", lambda s: s.call("setReal", [s.vr["u[1]"]], [1.0]), ERROR, "u[1]", True),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_refused_call(backend, twins, case):
    _, kind, call, want, fragment, unchanged = case
    victim, twin = twins(backend, kind, steps=K)
    before = len(victim.log)
    start = time.perf_counter()
    got = call(victim)
    assert time.perf_counter() - start < 5.0, "the call did not return promptly"
    assert got == want, (got, victim.messages())
    new = [m for _, _, m in victim.log[before:]]
    if fragment is not None:
        assert any(fragment in m for m in new), new
    assert not any("Traceback" in m for m in new)
    if want == DISCARD and fragment is not None:
        # fmi2LastSuccessfulTime: the end of the last step that completed
        t = ctypes.c_double()
        assert victim.s.dll.fmi2GetRealStatus(victim.s.component, LAST_SUCCESSFUL_TIME, ctypes.byref(t)) == OK
        assert t.value == float(K)
        # the master repeats the step with good inputs
        victim.set_many(inputs_of(victim), [0.5] * len(inputs_of(victim)))
    if unchanged:
        assert_same_future(victim, twin, K)


def _last_time(s):
    t = ctypes.c_double(-1.0)
    st = s.s.dll.fmi2GetRealStatus(s.s.component, LAST_SUCCESSFUL_TIME, ctypes.byref(t))
    return st, t.value


def _terminated(s):
    b = ctypes.c_int(7)
    st = s.s.dll.fmi2GetBooleanStatus(s.s.component, TERMINATED, ctypes.byref(b))
    return st, b.value


def test_last_successful_time_is_the_end_of_the_last_completed_step(backend, fault_fmus, tmp_path):
    s = Slave(fault_fmus(backend, "controller"), workdir=tmp_path).init(start=2.0)
    try:
        assert _last_time(s) == (OK, 2.0)                  # nothing ran yet: the start time
        s.set_many(["r[1]", "r[2]", "y[1]", "y[2]"], [0.5, 0.5, 0.0, 0.0])
        assert s.call("doStep", 2.0, 1.0) == OK
        assert _last_time(s) == (OK, 3.0)
        s.set("y[1]", math.inf)
        assert s.call("doStep", 3.0, 1.0) == DISCARD
        assert _last_time(s) == (OK, 3.0)                  # the refused step did not complete
        assert s.call("doStep", 3.0, -1.0) == ERROR
        assert _last_time(s) == (OK, 3.0)
    finally:
        s.free()


def test_terminated_status_is_answered_after_a_discard(backend, fault_fmus, tmp_path):
    s = Slave(fault_fmus(backend, "controller"), workdir=tmp_path).init()
    try:
        s.set_many(["r[1]", "r[2]", "y[1]", "y[2]"], [0.5, 0.5, math.nan, 0.0])
        assert s.call("doStep", 0.0, 1.0) == DISCARD
        assert _terminated(s) == (OK, 0)                   # fmusim / the Compliance Checker ask this
    finally:
        s.free()


def test_do_step_out_of_order_is_an_error(backend, fault_fmus, tmp_path):
    path = fault_fmus(backend, "controller")
    s = Slave(path, "fresh", workdir=tmp_path)
    try:
        assert s.call("doStep", 0.0, 1.0) == ERROR        # before initialisation
        assert any("dostep" in m.lower() for m in s.messages(ERROR))
        s.s.setupExperiment(startTime=0.0)
        s.s.enterInitializationMode()
        assert s.call("doStep", 0.0, 1.0) == ERROR        # in initialisation mode
        s.s.exitInitializationMode()
        assert s.call("doStep", 0.0, 1.0) == OK
        assert s.call("terminate") == OK
        before = s.get("u[1]", "u[2]")
        assert s.call("doStep", 1.0, 1.0) == ERROR        # after fmi2Terminate
        assert s.get("u[1]", "u[2]") == before
        assert s.call("reset") == OK                       # reset brings it back
        s.init()
        assert s.call("doStep", 0.0, 1.0) == OK
    finally:
        s.free()


@pytest.mark.parametrize("guid", ["", "{00000000-0000-0000-0000-000000000000}"], ids=["empty", "wrong"])
def test_guid_must_match(backend, fault_fmus, tmp_path, guid):
    s = Slave(fault_fmus(backend, "controller"), "g", guid=guid, workdir=tmp_path, instantiate=False)
    with pytest.raises(Exception):
        s.s.instantiate(callbacks=s.cb, loggingOn=True)
    assert any("GUID" in m for m in s.messages(ERROR)), s.log


@pytest.mark.parametrize("location", [None, b""], ids=["null", "empty"])
def test_missing_resource_location_fails_instantiate(backend, fault_fmus, tmp_path, monkeypatch, location):
    """A NULL or empty fmuResourceLocation fails with a message; never imports from the cwd."""
    path = fault_fmus(backend, "controller")
    s = Slave(path, "ok", workdir=tmp_path)           # a valid instance loads the library first
    try:
        trap = tmp_path / "cwd"
        trap.mkdir()
        for mod in ("hyperstable_fmi_bridge", "hyperstable_controller_slave", "controller_fmu", "pythonfmu"):
            (trap / f"{mod}.py").write_text("raise SystemExit('imported from the current directory')\n")
        monkeypatch.chdir(trap)
        fn = s.s.dll.fmi2Instantiate
        fn.restype = ctypes.c_void_p
        fn.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_void_p,
                       ctypes.c_int, ctypes.c_int]
        before = len(s.log)
        c = fn(b"nores", 1, s.md.guid.encode(), location, ctypes.cast(ctypes.pointer(s.cb), ctypes.c_void_p),
               0, 0)
        assert not c
        new = [m for _, _, m in s.log[before:]]
        assert any("fmuResourceLocation" in m for m in new), new
    finally:
        s.free()


def test_a_discarded_step_changes_nothing_not_even_the_warning_flag(backend, twins):
    """A doStep refused with Discard (a NaN input) that also changed ``adapt`` and used
    h != Ts leaves the instance as it was: the once-only warning is still to come and the
    state equals the undisturbed twin's after the same next step."""
    victim, twin = twins(backend, "controller", steps=K)
    victim.set("adapt", False)
    victim.set("y[1]", math.nan)
    assert victim.call("doStep", float(K), 0.5) == DISCARD
    warned = {}
    for s in (victim, twin):
        s.set("adapt", True)
        s.set_many(inputs_of(s), [0.5] * len(inputs_of(s)))
        before = len(s.log)
        assert s.call("doStep", float(K), 0.5) == OK
        warned[s] = any("differs from the sample period" in m for _, _, m in s.log[before:])
    assert warned[victim] and warned[twin], warned
    assert victim.state_bytes() == twin.state_bytes()


def test_values_are_read_from_initialisation_on_and_set_until_terminate(backend, fault_fmus, tmp_path):
    s = Slave(fault_fmus(backend, "controller"), workdir=tmp_path)
    try:
        for name in ("u[1]", "r[1]", "eta"):                # a fast output, a fast input, a parameter
            before = len(s.log)
            assert s.call("getReal", [s.vr[name]]) == ERROR, name      # instantiated: no values yet
            assert any("fmi2GetReal" in m for _, _, m in s.log[before:]), s.log[before:]
        s.init()
        assert s.call("getReal", [s.vr["u[1]"]]) == OK
        assert s.call("terminate") == OK
        assert s.call("getReal", [s.vr["u[1]"], s.vr["eta"]]) == OK
        for name in ("r[1]", "y[2]"):
            assert s.call("setReal", [s.vr[name]], [0.5]) == ERROR, name   # terminated: nothing to set
    finally:
        s.free()


def test_null_memory_callbacks_fail_instantiate(backend, fault_fmus, tmp_path):
    """FMI 2.0 requires allocateMemory and freeMemory: without them fmi2Instantiate is NULL."""
    s = Slave(fault_fmus(backend, "controller"), "ok", workdir=tmp_path)    # loads the library
    try:
        fn = s.s.dll.fmi2Instantiate
        fn.restype = ctypes.c_void_p
        fn.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_void_p,
                       ctypes.c_int, ctypes.c_int]
        uri = (Path(s.dir) / "resources").as_uri().encode()
        for missing in ("allocateMemory", "freeMemory"):
            cb = fmi2CallbackFunctions()
            cb.logger = s.cb.logger
            if missing != "allocateMemory":
                cb.allocateMemory = s.cb.allocateMemory
            if missing != "freeMemory":
                cb.freeMemory = s.cb.freeMemory
            before = len(s.log)
            c = fn(b"nocb", 1, s.md.guid.encode(), uri, ctypes.cast(ctypes.pointer(cb), ctypes.c_void_p), 0, 1)
            assert not c, missing
            assert any("allocateMemory and freeMemory" in m for _, _, m in s.log[before:]), s.log[before:]
    finally:
        s.free()
