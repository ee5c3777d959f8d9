"""Checking what a controller is given: signals and state dicts (shared by both controllers)."""
from __future__ import annotations

import math

import numpy as np

__all__ = ["checked_state", "checked_values", "in_range", "stamped_state"]


def in_range(vals: list, name: str, lim: float) -> list:
    """``vals`` if every value is finite and within ``[-lim, lim]``.

    Raises
    ------
    ValueError
        Naming the first bad channel (``name[i]``, 1-based), its value and the range.
    """
    # a NaN or inf makes the sum non-finite; then max/min are safe to compare
    if not (math.isfinite(sum(vals)) and max(vals) <= lim and min(vals) >= -lim):
        for i, x in enumerate(vals):
            if not -lim <= x <= lim:     # NaN fails the comparison too
                raise ValueError(f"{name}[{i + 1}] = {x!r} is not allowed; allowed: finite "
                                 f"values in [-{lim:g}, {lim:g}] (input_max)")
    return vals


def checked_values(value, name: str, n: int, lim: float) -> list:
    """``value`` (any array-like of ``n`` numbers) as a new list of floats, checked by
    :func:`in_range`; ``ValueError`` for a wrong length too."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"{name} has shape {arr.shape}; allowed: ({n},), one value per channel")
    return in_range(arr.tolist(), name, lim)


def stamped_state(arrays: dict, controller, version: int) -> dict:
    """A controller's state as :func:`checked_state` reads it: ``arrays`` (key -> list) plus
    what every state records, its ``version``, the controller's ``t``, ``adapt``, the state of
    its generator ``rng`` and its settings ``config``."""
    return {**arrays, "version": version, "t": controller.t, "adapt": bool(controller.adapt),
            "rng": controller._rng.bit_generator.state, "config": controller.config.to_dict()}


def checked_state(state, config, version: int, shapes: dict) -> tuple:
    """Validate ``state`` (from ``get_state()``) against ``config`` and ``shapes``.

    Returns
    -------
    arrays : dict
        ``{key: ndarray}`` for every key of ``shapes``.
    t : int
    adapt : bool
    rng : numpy.random.Generator

    Raises
    ------
    ValueError
        If the state is not one of this controller's (version, settings, missing
        keys, shapes, non-finite values).  Nothing has been changed then.
    """
    if not isinstance(state, dict):
        raise ValueError(f"state must be a dict from get_state(), got {type(state).__name__}")
    if state.get("version") != version:
        raise ValueError(f"state version = {state.get('version')!r}; allowed: {version}")
    if state.get("config") != config.to_dict():
        raise ValueError("state was taken from a controller with other settings (config differs)")
    missing = [k for k in (*shapes, "t", "adapt", "rng") if k not in state]
    if missing:
        raise ValueError(f"state lacks {', '.join(missing)}")
    arrays = {}
    for key, shape in shapes.items():
        try:
            arr = np.array(state[key], dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"state[{key!r}] is not numeric") from None
        if arr.size == 0 and 0 in shape:
            arr = arr.reshape(shape)      # an empty history comes back from JSON as []
        if arr.shape != shape:
            raise ValueError(f"state[{key!r}] has shape {arr.shape}; allowed: {shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"state[{key!r}] holds non-finite values")
        arrays[key] = arr
    t = state["t"]
    if isinstance(t, bool) or not isinstance(t, int) or t < 0:
        raise ValueError(f"state['t'] = {t!r}; allowed: a whole number >= 0")
    rng = np.random.default_rng()
    try:
        rng.bit_generator.state = state["rng"]
    except (TypeError, ValueError, KeyError) as exc:
        raise ValueError(f"state['rng'] is not a generator state: {exc}") from None
    return arrays, t, bool(state["adapt"]), rng
