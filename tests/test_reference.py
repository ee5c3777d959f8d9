"""The reference implementation's controller (controller_fmu/core/reference/): its state, reset and
diagnostics.  Its numbers are checked against the fast steps in test_controller.py and
test_native_controller.py, its functions by hand in test_rls.py and test_gains.py."""
import json

import numpy as np
import pytest

from controller_fmu.core import DIAGNOSTIC_NAMES, ControllerConfig, HyperstableController
from controller_fmu.core.reference import ReferenceController
from controller_fmu.core.settings import STATE_VERSION


def _run(c, samples, seed):
    rng = np.random.default_rng(seed)
    return np.array([c.step(rng.uniform(-1, 1.5, c.config.n), rng.uniform(-2, 2, c.config.n))
                     for _ in range(samples)])


@pytest.mark.parametrize("kw", [dict(), dict(input_delay=3, hs_pole=0.3, u_min=-0.6, u_max=0.7)])
def test_state_json_roundtrip_continues_bit_identically(kw):
    a = ReferenceController(ControllerConfig.default(2, seed=3, **kw))
    _run(a, 40, seed=1)
    snap = json.loads(json.dumps(a.get_state()))
    assert snap["version"] == STATE_VERSION
    want = _run(a, 60, seed=2)
    b = ReferenceController(ControllerConfig.default(2, seed=3, **kw))
    b.set_state(snap)
    np.testing.assert_array_equal(_run(b, 60, seed=2), want)
    assert b.t == a.t == 100


def test_reset_returns_to_the_initial_state():
    c = ReferenceController(ControllerConfig.default(2, seed=6))
    initial = json.dumps(c.get_state())
    first = _run(c, 30, seed=0)
    c.reset()
    assert json.dumps(c.get_state()) == initial
    np.testing.assert_array_equal(_run(c, 30, seed=0), first)


def test_set_state_refuses_other_states_and_changes_nothing():
    c = ReferenceController()
    _run(c, 5, seed=0)
    before = json.dumps(c.get_state())
    old = dict(c.get_state(), version=STATE_VERSION - 1)
    with pytest.raises(ValueError, match=f"state version = {STATE_VERSION - 1}; allowed: {STATE_VERSION}"):
        c.set_state(old)
    with pytest.raises(ValueError, match="lacks theta"):       # the core's layout is not the reference's
        c.set_state(HyperstableController().get_state())
    assert json.dumps(c.get_state()) == before


def test_diagnostics_are_the_signals_of_the_settings_table():
    c = ReferenceController()
    _run(c, 3, seed=0)
    d = c.diagnostics()
    assert tuple(d) == DIAGNOSTIC_NAMES
    assert d["spr_ok"].dtype == bool and all(v.shape == (2,) for v in d.values())
