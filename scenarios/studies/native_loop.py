"""The studies' closed loop (:func:`scenarios.studies.pi_tuning.simulate`) on the compiled loop.

:func:`simulate_native` returns what ``simulate`` returns -- ``r``, ``y``, ``u``
up to where the run stopped and whether it diverged -- from
:class:`controller_fmu.native.loop.NativeLoop`: the native FMUs' C controller
(or PI) and C plant in one loop, Gauss-Seidel (the discrete loop), the numbers
of the FMU co-simulation.  The tuning of the PI and the zoo
(:mod:`scenarios.studies.pi_tuning`, :mod:`scenarios.studies.zoo`) run on it.
"""
from __future__ import annotations

import numpy as np

from controller_fmu.native.loop import NativeLoop

__all__ = ["Y_LIMIT", "simulate_native"]

#: A plant output beyond this ends a run as diverged (as ``simulate`` does).
Y_LIMIT = 1e12


def simulate_native(controller, plant: str, params: dict, R: np.ndarray, Ts: float = 1.0) -> tuple:
    """``simulate``'s rows and ``diverged``, from the compiled loop.

    Parameters
    ----------
    controller : ControllerConfig or dict
        As :class:`~controller_fmu.native.loop.NativeLoop` takes it (the PI as
        ``{"kp", "ki", "u_min", "u_max"}`` lists).
    plant, params, Ts
        The registry plant, every parameter of it (field order) and the sample period.
    R : array (samples, n)
        The reference.

    Returns
    -------
    r, y, u : ndarray, shape (rows, n)
        Up to the sample where the run stopped: a plant refusing its step (it
        left its domain, an input not finite) or an output beyond
        :data:`Y_LIMIT` ends it after the sample that led there, the controller
        refusing its input (``simulate`` raises there) before that sample; both
        as diverged.
    diverged : bool
    """
    loop = NativeLoop(controller, plant, params, Ts)
    blocks = []
    stop = loop.run(R, lambda rows: blocks.append(rows.copy()))
    rows = np.concatenate(blocks) if blocks else np.zeros((0, loop.width))
    n, at = loop.n, 1 + loop.columns.index("u[1]")
    r, y, u = rows[:, 1:1 + n], rows[:, 1 + n:1 + 2 * n], rows[:, at:at + n]
    # y of row k + 1 is the plant's output after step k; after the last row, the plant's output now
    y_next = np.vstack([y[1:], loop.plant_output()[None, :]]) if stop is None else y[1:]
    beyond = np.flatnonzero(~np.all(np.abs(y_next) < Y_LIMIT, axis=1))
    if beyond.size:
        k = int(beyond[0]) + 1
        return r[:k], y[:k], u[:k], True
    return r, y, u, stop is not None
