"""Every single-byte change of a real serialised FMU state is refused, on both backends.

Each byte of the state is flipped in turn (XOR 0x01, then XOR 0xFF) and handed to
``fmi2DeSerializeFMUstate`` (and, should that accept it, to ``fmi2SetFMUstate``): the count
of accepted states must be 0.  The instance handed the damaged states must be untouched: its
own state is the same bytes again every so often, and at the end it steps exactly as its
undisturbed twin.  The calls go through ctypes on the FMU's library (the same functions fmpy
calls, without its per-call overhead), one instance for all flips.
"""
from __future__ import annotations

import ctypes

import pytest

from fault_support import ERROR, OK, assert_same_future

K = 10
#: how often (in flips) the victim's own state is compared with the original
CHECK_EVERY = 97


def _deserialize(victim, blob: bytes) -> int:
    """fmi2DeSerializeFMUstate then fmi2SetFMUstate of ``blob``; the first status that is not OK."""
    dll, c = victim.s.dll, victim.s.component
    state = ctypes.c_void_p()
    buf = (ctypes.c_char * len(blob)).from_buffer_copy(blob)
    st = dll.fmi2DeSerializeFMUstate(c, buf, ctypes.c_size_t(len(blob)), ctypes.byref(state))
    if st != OK:
        return st
    try:
        return dll.fmi2SetFMUstate(c, state)
    finally:
        dll.fmi2FreeFMUstate(c, ctypes.byref(state))


@pytest.mark.parametrize("kind", ["controller", "plant"])
def test_every_single_byte_change_of_a_state_is_refused(backend, twins, kind):
    victim, twin = twins(backend, kind, steps=K)
    blob = victim.state_bytes()
    assert _deserialize(victim, blob) == OK                 # the real state itself is accepted
    accepted, refused, flips = [], 0, 0
    for i in range(len(blob)):
        for mask in (0x01, 0xFF):
            damaged = blob[:i] + bytes([blob[i] ^ mask]) + blob[i + 1:]
            st = _deserialize(victim, damaged)
            if st == OK:
                accepted.append((i, mask))
            else:
                assert st == ERROR, (i, mask, st)
                refused += 1
            flips += 1
            if flips % CHECK_EVERY == 0:
                assert victim.state_bytes() == blob, f"the instance changed after flip {flips} (byte {i})"
    assert accepted == [], f"{len(accepted)} of {flips} single-byte changes accepted, e.g. {accepted[:5]}"
    assert refused == 2 * len(blob)
    errors = [m for s, _, m in victim.log if s >= ERROR]
    assert len(errors) >= refused and not any("Traceback" in m for m in errors)
    assert victim.state_bytes() == blob
    assert_same_future(victim, twin, K)
