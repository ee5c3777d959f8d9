"""The closed loops where the supervisor (D25) acts, shared by tests/test_supervisor.py (the
Python core against the reference) and tests/test_native_supervisor.py (the C step against the
core): every mode and every transition."""
import numpy as np

import plants


def square(samples, period, high=1.0, low=-0.5):
    """The zoo's square-wave set-points (scenarios/zoo/*.toml), one channel."""
    return np.where((np.arange(samples) // (period // 2)) % 2 == 0, high, low)[:, None]


def closed_loop(ctrl, plant, params, R):
    """``ctrl`` on ``plants.create(plant, **params)`` for the rows of ``R``; returns ``u`` per
    sample and the supervisor's ``(sample, mode, delay)`` at each change of either."""
    p = plants.create(plant, **params)
    U, events = np.zeros((len(R), ctrl.config.n)), []
    last = (0.0, float(ctrl.config.input_delay))
    for k in range(len(R)):
        U[k] = ctrl.step(R[k], p.y)
        p.step(U[k], 1.0)
        s = ctrl.supervision()
        now = (float(s["mode"][0]), float(s["delay"][0]))
        if now != last:
            events.append((k, *now))
            last = now
    return U, events


#: (plant, parameters, samples, period, delay_max, the transitions expected in this order:
#: (mode, delay) after each change).  Measured once; the test asserts their kinds and order.
CASES = {
    # evidence (2): another delay explains the data far better -- a warm switch to the plant's 3
    "delay switch": ("dead_time", dict(delay=3.0), 1200, 100, 8, [(0.0, 3.0)]),
    # evidence (1) on the inverse response: the conservative law, then back with the bank's delay
    "conservative and return": ("inverse_response", {}, 1500, 150, 8, [(1.0, 1.0), (0.0, 3.0)]),
    # a bank of delay 1 only: conservative, and for good once the bank settles on the delay that failed
    "conservative for good": ("dead_time", dict(delay=3.0), 1200, 100, 1, [(1.0, 1.0), (2.0, 1.0)]),
    # a bank of delays 1 and 2 on a 0.97 resonance: it waits in mode 1 while the bank settles on 2,
    # one of its two longest, until the loop is too still for it to learn more -- then for good
    "for good at the bank's edge": ("resonant", dict(rho=0.97), 2000, 200, 2, [(1.0, 1.0), (2.0, 1.0)]),
    # a bank of delays 1 and 2 on a dead time of 2: the conservative law, then back with delay 2,
    # one of the bank's two longest, because it stands out
    "return to the bank's edge": ("dead_time", dict(delay=2.0), 1400, 100, 2, [(1.0, 1.0), (0.0, 2.0)]),
}

#: A set-point that itself asks for both limits (a square of period 16 between -2 and 2 on a plant
#: inside the paper's class): u follows it from limit to limit, which is no limit cycle (plant,
#: parameters, samples, period, amplitude).
FOLLOWED = ("real_poles", {}, 1500, 16, 2.0)


def continue_alike(a, b, p, q, R, start: int, samples: int = 200) -> None:
    """Controllers ``a`` and ``b`` (``b`` restored from ``a``'s state), each on its own copy of the
    plant (``p``, ``q``), over ``R[start:start + samples]``: the same ``u`` bit for bit."""
    for k in range(start, start + samples):
        ua, ub = a.step(R[k], p.y), b.step(R[k], q.y)
        assert np.array_equal(ua, ub), k
        p.step(ua, 1.0)
        q.step(ub, 1.0)


class TwoDeadTimes:
    """Two channels with their own first-order plants whose inputs act 3 and 2 samples late: no
    one delay in use fits both (the case where each channel switching the shared delay to its
    own would take it to and fro every sample)."""

    def __init__(self):
        self.p = [plants.create("dead_time", delay=3.0), plants.create("dead_time", delay=2.0)]

    @property
    def y(self):
        return np.array([self.p[0].y[0], self.p[1].y[0]])

    def step(self, u, dt=1.0):
        self.p[0].step(u[:1], dt)
        self.p[1].step(u[1:], dt)


def two_channel_reference(samples: int) -> np.ndarray:
    r = square(samples, 100)[:, 0]
    return np.stack([r, np.roll(r, 37)], axis=1)
