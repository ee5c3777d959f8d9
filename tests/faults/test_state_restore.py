"""Item 6: a crafted FMU state is refused as a whole (fmi2Error) and the instance is
exactly as before: it goes on like its undisturbed twin."""
from __future__ import annotations

import ctypes
import json

import pytest
from fmpy.fmi1 import FMICallException

from controller_fmu.fmu.hyperstable_fmi_bridge import pack_state, unpack_state
from fault_support import ERROR, OK, assert_same_future

K = 10


def _json_edit(fn):
    """An edit of the state's JSON, framed anew with a valid checksum: what a crafted state
    that passes the frame's check meets next (the validation of every field)."""
    def edit(blob: bytes) -> bytes:
        state = unpack_state(blob)
        fn(state)
        return pack_state(state)
    return edit


def _set(path, value):
    def fn(state):
        node = state
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value
    return fn


def _drop(path):
    def fn(state):
        node = state
        for key in path[:-1]:
            node = node[key]
        del node[path[-1]]
    return fn


BYTES = [
    ("truncated", lambda b: b[: len(b) // 2]),
    ("empty", lambda b: b""),
    ("garbage", lambda b: bytes((i * 37) % 256 for i in range(len(b)))),
    ("flipped_byte", lambda b: b[: len(b) // 2] + bytes([b[len(b) // 2] ^ 0x55]) + b[len(b) // 2 + 1:]),
]

JSON = [
    ("frozen_clock", _json_edit(_set(("runtime", "clock", "next_k"), 10 ** 12))),
    ("clock_start_moved", _json_edit(_set(("runtime", "clock", "t0"), 3.0))),
    ("clock_missing", _json_edit(_set(("runtime", "clock"), None))),
    ("parameter_out_of_range", _json_edit(_set(("runtime", "v", "forgetting"), [5.0]))),
    ("parameter_not_the_models", _json_edit(_set(("runtime", "v", "eta"), [0.01]))),
    ("parameter_nan", _json_edit(_set(("runtime", "v", "eta"), [float("nan")]))),
    ("variables_wrong_length", _json_edit(_set(("runtime", "v", "r"), [0.5]))),
    ("variables_group_missing", _json_edit(_drop(("runtime", "v", "y")))),
    ("model_key_missing", _json_edit(_drop(("runtime", "model", "W1h")))),
    ("model_weights_nan", _json_edit(lambda s: s["runtime"]["model"]["W1h"][0].__setitem__(0, float("nan")))),
    ("model_missing", _json_edit(_set(("runtime", "model"), None))),
    ("time_before_start", _json_edit(_set(("fmi", "time"), -5.0))),
    ("time_moved", _json_edit(_set(("fmi", "time"), 3.0))),
    ("phase_unknown", _json_edit(_set(("fmi", "phase"), "running"))),
    ("phase_contradicts", _json_edit(_set(("fmi", "phase"), "instantiated"))),
    ("other_fmu", _json_edit(_set(("guid",), "{00000000-0000-0000-0000-000000000000}"))),
    ("extra_key", _json_edit(_set(("extra",), 1))),
    ("not_initialised_but_model", _json_edit(_set(("runtime", "initialized"), False))),
]


def _restore(victim, blob: bytes) -> int:
    try:
        state = victim.s.deSerializeFMUstate(blob)
    except FMICallException as exc:
        return exc.status
    try:
        victim.s.setFMUstate(state)
        return OK
    except FMICallException as exc:
        return exc.status
    finally:
        victim.s.freeFMUstate(state)


def _case(backend, twins, edit, kind="controller"):
    victim, twin = twins(backend, kind, steps=K)
    blob = victim.state_bytes()
    before = len(victim.log)
    assert _restore(victim, edit(blob)) == ERROR
    new = [m for s, _, m in victim.log[before:] if s >= ERROR]
    assert new and not any("Traceback" in m for m in new), new
    assert_same_future(victim, twin, K)


@pytest.mark.parametrize("case", BYTES, ids=[c[0] for c in BYTES])
def test_damaged_state_bytes_are_refused(backend, twins, case):
    _case(backend, twins, case[1])


def _unframed(path, value):
    """The JSON edited in place, the frame (and its checksum) kept as it was."""
    def edit(blob: bytes) -> bytes:
        head, digest = blob[:20], blob[-32:]           # magic 8, version 4, size 8 | JSON | SHA-256
        state = json.loads(blob[20:-32])
        _set(path, value)(state)
        payload = json.dumps(state, separators=(",", ":")).encode()
        return head[:12] + len(payload).to_bytes(8, "little") + payload + digest
    return edit


@pytest.mark.parametrize("path, value", [(("fmi", "phase"), "terminated"), (("runtime", "v", "eta"), [0.2])],
                         ids=["phase_terminated", "model_value"])
def test_a_crafted_state_fails_the_checksum(twins, path, value):
    """A state whose JSON was edited (a terminated phase, another parameter value: both valid
    states) is refused by the SHA-256 of the frame, and nothing changes."""
    victim, twin = twins("python", "controller", steps=K)
    before = len(victim.log)
    assert _restore(victim, _unframed(path, value)(victim.state_bytes())) == ERROR
    assert any("checksum" in m for s, _, m in victim.log[before:] if s >= ERROR)
    assert_same_future(victim, twin, K)


@pytest.mark.parametrize("case", JSON, ids=[c[0] for c in JSON])
def test_crafted_state_is_refused_and_changes_nothing(twins, case):
    _case("python", twins, case[1])


@pytest.mark.parametrize("kind", ["plant", "pi"])
def test_crafted_plant_and_pi_states_are_refused(twins, kind):
    def edit(blob):
        state = unpack_state(blob)
        if kind == "plant":
            state["runtime"]["v"]["y"] = [123.0, 4.0]           # outputs the plant's state does not have
        else:
            state["runtime"]["model"] = [1.0]                    # an integral of the wrong length
        return pack_state(state)
    _case("python", twins, edit, kind)


def test_a_valid_state_still_restores(backend, twins):
    victim, twin = twins(backend, "controller", steps=K)
    blob = twin.state_bytes()
    from fault_support import drive
    drive(victim, K, K + 3, seed=9)                           # move on, then restore the twin's state
    assert _restore(victim, blob) == OK
    assert_same_future(victim, twin, K)


@pytest.mark.parametrize("offset, patch, message", [
    (0, b"XXXXXXXX\xff\xff\xff\xff", "not a hyperstable FMU state (bad magic)"),      # the magic and version
    (16, bytes(8), "the FMU state is damaged (its size field is 0 bytes"),              # total_size = 0
])
def test_a_state_object_damaged_in_memory_is_refused_by_the_native_fmu(twins, offset, patch, message):
    """The importer hands back a state object whose header was overwritten: its size field is not
    trusted without the magic (fmi2Error naming what is wrong, the instance unchanged)."""
    victim, twin = twins("native", "controller", steps=K)
    state = victim.s.getFMUstate()
    ctypes.memmove(state.value + offset, patch, len(patch))
    before = len(victim.log)
    size = ctypes.c_size_t()
    for call in (lambda: victim.s.setFMUstate(state),
                 lambda: victim.s.fmi2SerializedFMUstateSize(victim.s.component, state, ctypes.byref(size)),
                 lambda: victim.s.serializeFMUstate(state)):
        with pytest.raises(FMICallException) as exc:
            call()
        assert exc.value.status == ERROR
    new = [m for s, _, m in victim.log[before:] if s >= ERROR]
    assert len(new) >= 3 and all(message in m for m in new[1:]), new
    victim.s.freeFMUstate(state)
    assert_same_future(victim, twin, K)
