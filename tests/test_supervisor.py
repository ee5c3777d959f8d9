"""The supervisor (D25) in the Python core and the reference: the fast step equal to the reference
in closed loops where it acts (every mode and transition), the dead-time and inverse-response
plants released, a supervisor that never fires leaving every number as without it, and its
state carried through get_state / set_state."""
import json

import numpy as np
import pytest

import plants
from controller_fmu.core import ControllerConfig, HyperstableController
from controller_fmu.core.reference import ReferenceController
from controller_fmu.core.reference.supervise import FLIP_WINDOW, conservative_gain, flip_recent, flipped
from scenarios import paper_reference
from supervisor_cases import CASES, FOLLOWED, closed_loop, continue_alike, square


@pytest.mark.parametrize("case", list(CASES))
def test_the_core_equals_the_reference_where_the_supervisor_acts(case):
    plant, params, samples, period, delay_max, want = CASES[case]
    cfg = ControllerConfig.default(1, seed=0, delay_max=delay_max)
    fast, ref = HyperstableController(cfg), ReferenceController(cfg)
    R = square(samples, period)
    Uf, ef = closed_loop(fast, plant, params, R)
    Ur, er = closed_loop(ref, plant, params, R)
    np.testing.assert_allclose(Uf, Ur, rtol=1e-8, atol=1e-9)
    assert ef == er
    assert [e[1:] for e in ef] == want, ef
    df, dr = fast.diagnostics(), ref.diagnostics()
    for key in dr:
        np.testing.assert_allclose(df[key].astype(float), dr[key].astype(float), rtol=1e-8, atol=1e-9, err_msg=key)


@pytest.mark.parametrize("plant, params, period, limit, ratio", [
    ("dead_time", dict(delay=2.0), 100, 0.02, 0.5), ("dead_time", dict(delay=3.0), 100, 0.02, 0.5),
    ("dead_time", dict(delay=5.0), 100, 0.02, 0.5), ("inverse_response", {}, 150, 0.05, 0.7)])
def test_the_dead_time_and_inverse_response_plants_are_released(plant, params, period, limit, ratio):
    """Without the supervisor these plants sit at the limits most of the evaluation window (the
    limit cycle of issue 21); with it the share is at most ``limit`` and the rms error at most
    ``ratio`` times the one without."""
    R = square(3000, period)

    def run(delay_max):
        U, _ = closed_loop(HyperstableController(ControllerConfig.default(1, seed=1, delay_max=delay_max)), plant,
                     params, R)
        p, Y = plants.create(plant, **params), []
        for u in U:                       # the plant's output again, from the same inputs
            Y.append(float(p.y[0]))
            p.step(u, 1.0)
        window = slice(1500, 3000)
        at_limits = np.mean(np.abs(U[window, 0]) >= 5.0)
        return at_limits, np.sqrt(np.mean((R[window, 0] - np.array(Y)[window]) ** 2))
    off_lim, off_err = run(0)
    on_lim, on_err = run(8)
    assert off_lim > 0.5
    assert on_lim <= limit and on_err < ratio * off_err, (on_lim, on_err, off_err)


def test_the_conservative_law_holds_the_plant_off_its_limits_when_no_delay_fits():
    """A bank of delay 1 only on a dead time of 3: the limit cycle, the conservative law, mode 2 for
    good; from then on ``u`` never touches a limit and ``y`` follows the set-points' mean (with the
    bank's model of the wrong delay the gain is the floor 0.005: a safe state to wait in, not a
    tracking controller)."""
    R = square(3000, 100)
    c = HyperstableController(ControllerConfig.default(1, seed=0, delay_max=1))
    p, U, Y = plants.create("dead_time", delay=3.0), [], []
    for k in range(len(R)):
        Y.append(float(p.y[0]))
        U.append(float(c.step(R[k], p.y)[0]))
        p.step(U[-1:], 1.0)
    assert c.supervision()["mode"][0] == 2.0
    U, Y = np.array(U[1500:]), np.array(Y[1500:])
    assert np.max(np.abs(U)) < 5.0
    assert abs(np.mean(Y) - np.mean(R[1500:, 0])) < 0.05


def test_under_a_jacobi_loop_it_finds_the_extra_sample():
    """The paper plant handed ``u(t-1)`` (what a Jacobi master does, D2): told ``input_delay = 1``
    the controller ends in the limit cycle; with the supervisor it switches to 2 on every channel
    and tracks as well as told 2 (within 5 %)."""
    R = paper_reference(3000) * 0.8

    def rms(**kw):
        c = HyperstableController(ControllerConfig.default(2, seed=4, **kw))
        p, u_prev, E = plants.create("paper"), np.zeros(2), []
        for k in range(len(R)):
            E.append(R[k] - p.y)
            u = c.step(R[k], p.y)
            p.step(u_prev, 1.0)
            u_prev = u
        return np.sqrt(np.mean(np.array(E[1500:]) ** 2, axis=0)), c.supervision()
    told, _ = rms(input_delay=2)
    wrong, _ = rms(input_delay=1, delay_max=0)
    found, sup = rms(input_delay=1, delay_max=8)
    assert list(sup["delay"]) == [2.0, 2.0] and list(sup["mode"]) == [0.0, 0.0]
    assert np.all(found < 1.05 * told) and np.all(wrong > 10 * told), (found, told, wrong)


def test_a_supervisor_that_never_fires_changes_no_number():
    """On the paper plant (inside the model) the supervisor stays in mode 0 with the told delay;
    the deeper histories it needs change nothing: u bit for bit as with it off."""
    R = paper_reference(1500) * 0.8
    out = {}
    for delay_max in (0, 8):
        c = HyperstableController(ControllerConfig.default(2, seed=4, delay_max=delay_max))
        p = plants.create("paper")
        U = []
        for k in range(len(R)):
            U.append(c.step(R[k], p.y))
            p.step(U[-1], 1.0)
            assert list(c.supervision()["mode"]) == [0.0, 0.0] or delay_max == 0
        out[delay_max] = np.array(U)
        assert list(c.supervision()["delay"]) == [1.0, 1.0]
    assert np.array_equal(out[0], out[8])


@pytest.mark.parametrize("cls", [HyperstableController, ReferenceController])
@pytest.mark.parametrize("stop", [400, 550])     # after the delay switch; in the conservative mode
def test_the_supervisors_state_round_trips_and_continues_bit_identically(cls, stop):
    plant, params, samples, period = "dead_time", dict(delay=3.0), 1200, 100
    delay_max = 8 if stop == 400 else 1
    cfg = ControllerConfig.default(1, seed=0, delay_max=delay_max)
    a, p = cls(cfg), plants.create(plant, **params)
    R = square(samples, period)
    for k in range(stop):
        p.step(a.step(R[k], p.y), 1.0)
    mode, delay = a.supervision()["mode"][0], a.supervision()["delay"][0]
    assert (mode, delay) == ((0.0, 3.0) if stop == 400 else (1.0, 1.0))
    snap, plant_state = json.loads(json.dumps(a.get_state())), p.get_state()
    b = cls(cfg)
    b.set_state(snap)
    q = plants.create(plant, **params)
    q.set_state(plant_state)
    continue_alike(a, b, p, q, R, stop)


def test_the_evidence_and_the_conservative_gain():
    """A sample flips when u reached both limits within the last FLIP_WINDOW samples (one-sided
    saturation never does) and the set-point did not make the reversal; the gain follows the
    bank's model and its bounds."""
    lo, hi = np.array([-5.0]), np.array([5.0])

    def shares(seq, refs=None, e=1.0, excuse=0.5, smooth=0.0):
        flo, fhi, rlo, rhi, hits = np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1), []
        for k, u in enumerate(seq):
            r = np.array([0.0 if refs is None else refs[k]])
            flo, fhi, rlo, rhi = flip_recent(np.array([u]), flo, fhi, rlo, rhi, r, lo, hi)
            hits.append(bool(flipped(flo, fhi, rlo, rhi, r, np.array([e]), excuse, np.array([smooth]))[0]))
        return hits
    assert FLIP_WINDOW == 8
    # u_max then u_min: flips while both lie within the last 8 samples
    assert shares([5.0, -5.0] + [0.0] * 8) == [False] + [True] * 7 + [False] * 2
    assert shares([5.0] + [0.0] * 6 + [-5.0] + [0.0] * 3) == [False] * 7 + [True] + [False] * 3
    # u_min 8 samples after u_max is too late; saturation on one side never flips
    assert not any(shares([5.0] + [0.0] * 7 + [-5.0])) and not any(shares([5.0] * 30 + [0.0] * 5 + [5.0] * 30))
    # u follows a set-point that stepped down by 1 between the two limits: excused while the step
    # exceeds excuse |e| (0.5 x 1.0), not when the error is larger, never with excuse = inf
    refs = [1.0, 0.0] + [0.0] * 8
    assert not any(shares([5.0, -5.0] + [0.0] * 8, refs))
    assert shares([5.0, -5.0] + [0.0] * 8, refs, e=2.5) == [False] + [True] * 7 + [False] * 2
    assert shares([5.0, -5.0] + [0.0] * 8, refs, excuse=np.inf) == [False] + [True] * 7 + [False] * 2
    # on a smooth set-point (D19's c at or above STEP_LIKE) nothing is excused
    assert shares([5.0, -5.0] + [0.0] * 8, refs, smooth=0.5) == [False] + [True] * 7 + [False] * 2
    assert not any(shares([5.0, -5.0] + [0.0] * 8, refs, smooth=0.49))
    # a step the other way (up while u went down) excuses nothing
    assert shares([5.0, -5.0] + [0.0] * 8, [0.0, 1.0] + [1.0] * 8) == [False] + [True] * 7 + [False] * 2
    # g = 0.3 / 0.3 = 1, T = 1 / 0.3, k = 3: ki = 1 / (10/3 + 6)
    ki = conservative_gain(np.array([0.7, 0.7, 0.7, 0.7]), np.array([0.3, -0.3, 30.0, 1e-6]), np.array([3, 3, 1, 3]),
                           np.ones(4))
    np.testing.assert_allclose(ki, [1.0 / (10.0 / 3.0 + 6.0), 0.005, 0.005, 0.5], rtol=1e-12)


def test_a_delay_to_switch_to_stands_out():
    """The bank's profiles measured at the switches D25 made before this rule (J of delays 1..8,
    relative to the delay in use): a dead time's one clear minimum stands out; a loop ringing at
    period 2 (every other delay fits), a spoilt model in use with the others level (a drifting
    gain) and a trend to the longest delays (a 0.97 resonance under a sine) do not."""
    from controller_fmu.core.reference.supervise import stands_out
    dead_time3 = [1.0, 0.624, 0.1139, 1.1178, 1.0061, 0.7558, 1.0514, 3.5725]
    three_lags = [1.0, 0.5859, 0.2287, 0.1036, 0.1684, 0.4582, 0.975, 0.9504]
    ringing = [1.0, 0.1023, 1.1484, 0.1803, 1.0667, 0.2895, 0.8777, 0.5695]
    level = [1.0, 0.0965, 0.1014, 0.1128, 0.1054, 0.1051, 0.1023, 0.1014]
    trend = [1.0, 1.2182, 1.2374, 0.8536, 0.4049, 0.1351, 0.0287, 0.0269]
    assert stands_out(dead_time3, 3, 8) and stands_out(three_lags, 4, 8)
    assert not stands_out(ringing, 2, 8) and not stands_out(level, 2, 8) and not stands_out(trend, 7, 8)
    # the neighbour rule alone: a minimum whose neighbour is nearly as good is not a delay
    assert not stands_out([1.0, 0.5, 0.12, 0.15, 1.0, 1.0, 1.0, 1.0], 3, 8)


def test_the_banks_size_bounds_every_delay_the_settings_allow():
    """The bank's arrays hold BANK_SIZE models, and the C code indexes them by delays up to
    max(input_delay, delay_max): the settings' ranges, the arrays' shapes and the constant agree
    (the failed mask is a 32-bit word)."""
    from controller_fmu.core.settings import CONSTANTS, SETTINGS, STATE
    size = CONSTANTS["BANK_SIZE"]
    highs = {s.name: s.high for s in SETTINGS if s.name in ("input_delay", "delay_max")}
    assert highs == {"input_delay": size, "delay_max": size} and size < 32
    shapes = {a.key: a.shape for a in STATE if a.key in ("sth", "sP", "sJ")}
    assert shapes == {"sth": (str(3 * size), "n"), "sP": (str(6 * size), "n"), "sJ": (str(size), "n")}


def test_two_channels_that_want_two_delays_do_not_switch_to_and_fro():
    """One delay in use for all channels: the delay the loop leaves is failed for every channel,
    so channel 2 taking the loop to its delay 2 does not let channel 1 take it back to 3 (which
    made the delay switch every sample, a_hat, b_hat and the evidence reset each time, the
    fail-safe never reached).  Channel 1 is released by the conservative law (for good: its
    delay failed), channel 2 tracks; each change is logged, the mode-2 one too."""
    from supervisor_cases import TwoDeadTimes, two_channel_reference
    R, plant = two_channel_reference(3500), TwoDeadTimes()
    c, lines, U = HyperstableController(ControllerConfig.default(2, seed=0)), [], []
    for k in range(len(R)):
        before = c.supervision_counts()
        U.append(c.step(R[k], plant.y))
        plant.step(U[-1])
        lines += c.supervision_changes(before)
    assert len(lines) <= 6, lines
    assert list(c.supervision()["mode"]) == [2, 0] and list(c.supervision()["delay"]) == [2, 2]
    # the mode-2 line names the delay channel 1's bank settled on (3, failed when channel 2 left
    # it), not the delay in use (2)
    assert any("channel 1" in m and "settled on delay 3, which failed" in m and "mode 2" in m for m in lines), lines
    U = np.array(U[2500:])
    assert np.all(np.mean(np.abs(U) >= 5.0, axis=0) <= 0.01)


def test_a_set_point_that_asks_for_both_limits_is_not_a_limit_cycle():
    """u follows a fast square set-point from limit to limit: both limits are reached within the
    flip window on most samples, but the set-point made every reversal (D24's excuse), so the
    supervisor never acts: u bit for bit as with it off.  Without the excuse it takes the plant
    for one outside the model."""
    plant, params, samples, period, amp = FOLLOWED
    R = square(samples, period, high=amp, low=-amp)
    runs = {}
    for dm, excuse in ((8, 0.5), (0, 0.5), (8, np.inf)):
        c = HyperstableController(ControllerConfig.default(1, seed=0, delay_max=dm, reversal_excuse=excuse))
        U, events = closed_loop(c, plant, params, R)
        runs[dm, excuse] = (U, events)
    U, events = runs[8, 0.5]
    both = np.mean([(np.abs(U[k - 7:k + 1, 0] - 5.0) < 1e-9).any() and (np.abs(U[k - 7:k + 1, 0] + 5.0) < 1e-9).any()
                    for k in range(300, samples)])
    assert both > 0.7, both
    assert events == [] and np.array_equal(U, runs[0, 0.5][0])
    assert runs[8, np.inf][1][0][1] == 1.0, runs[8, np.inf][1]

def test_a_limit_cycle_under_a_sine_set_point_is_not_excused():
    """A dead time of 3 with a bank of delays 1 and 2 under a sine of amplitude 3: u cycles
    between its limits with every reversal towards where the sine is going, so D24's test alone
    would excuse a third of them and hold the share below the line.  A smooth set-point excuses
    nothing: the supervisor releases the plant (off it, 44 % of the second half at the limits)."""
    samples = 3000
    R = 3.0 * np.sin(2 * np.pi * np.arange(samples) / 100.0)[:, None]
    share = {}
    for dm in (2, 0):
        c = HyperstableController(ControllerConfig.default(1, seed=0, delay_max=dm))
        U, events = closed_loop(c, "dead_time", dict(delay=3.0), R)
        share[dm] = float(np.mean(np.abs(U[samples // 2:, 0]) >= 5.0 - 1e-9))
        if dm:
            assert [e[1] for e in events][:1] == [1.0], events
    assert share[0] > 0.3 and share[2] < 0.05, share
