"""The tuned-PI baseline: the discrete PI's gains found by a search on one seed.

A PI with hand-picked gains is a weak yardstick; issue 14 asks that the
hyperstable controller be compared against a PI *tuned* on each scenario.  The
search minimises the scenario's figure of merit (the worst channel's ratio to the
floor over the evaluation window for step-like references, its ``rms(e)`` for the
others and where the set-point is constant over the window, :func:`figure_key`; a run that diverges costs ``inf``) over one pair ``(kp, ki)`` shared by
every channel, in two stages:

1. a coarse grid, logarithmic in both gains: ``kp`` in ``10^[-2, 2]`` (9 values) and
   ``ki`` in ``10^[-3, 1.5]`` (10 values);
2. a local refinement from the best grid point: a compass search in
   ``(log10 kp, log10 ki)`` with a step of half a decade, halved whenever no
   neighbour improves, down to 1/32 of a decade, within a decade beyond the grid
   (:data:`BOX`).

The PI is :class:`controller_fmu.core.pi.DiscretePI` with the scenario's output
limits and conditional integration; the plant is stepped in process
(``backend="inprocess"``), or both run in the compiled loop of the native FMUs
(``backend="native"``, :mod:`scenarios.studies.native_loop`; the C PI and plants equal the
Python ones operation for operation).

:func:`pi_baseline` is the one PI baseline of ``simulate --controller pi``,
``compare`` and ``compare --all`` (and of sweeps through the latter): the tuned PI
(``source = "tuned"``, the default), or the gains of the scenario file's
``[baseline]`` table when asked for (``source = "scenario"``, ``--pi scenario``).
A scenario whose plant is a user's FMU cannot be tuned in process: it needs its
``[baseline]`` table, and says so. A tuning is kept in the cache
(``<cache>/pi/<key>.json``, the key a hash of the scenario's settings and of the
code the cost depends on), so that a second ``compare`` does not search again.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

import plants
from controller_fmu.cache import cached_file
from controller_fmu.core import ControllerConfig
from controller_fmu.core.pi import DiscretePI
from controller_fmu.native.build import NativeBuildError, host_library
from plants.base import PlantError

from ..analysis.metrics import channel_metrics
from ..scenario.spec import Scenario
from .native_loop import simulate_native

__all__ = ["TunedPI", "simulate", "make_plant", "output_limits", "figure_key", "pi_cost", "tune_pi", "KP_GRID",
           "KI_GRID", "PI_SOURCES", "cached_tune_pi", "pi_baseline"]

#: Where the PI baseline's gains come from: tuned on the scenario, or its ``[baseline]`` table.
PI_SOURCES = ("tuned", "scenario")

#: The coarse grid of stage 1.
KP_GRID = tuple(10.0 ** np.linspace(-2.0, 2.0, 9))
KI_GRID = tuple(10.0 ** np.linspace(-3.0, 1.5, 10))
#: The box of the search, ``log10`` of ``(kp_low, kp_high, ki_low, ki_high)``: a decade beyond the grid.
BOX = (-3.0, 3.0, -4.0, 2.5)
#: Initial and final step of the compass search, in decades.
STEP_START, STEP_END = 0.5, 1.0 / 32.0


@dataclass(frozen=True)
class TunedPI:
    """The result of :func:`tune_pi`: the gains, their cost and how many runs it took."""

    kp: float
    ki: float
    cost: float
    runs: int


def make_plant(sc: Scenario, seed: int):
    """The scenario's plant; a plant with a ``seed`` parameter (measurement noise) gets ``seed``."""
    cls = plants.get(sc.plant)
    params = dict(sc.plant_params)
    if "seed" in {f for f in cls.Params.__dataclass_fields__}:
        params["seed"] = float(seed)
    return cls(**params)


def output_limits(sc: Scenario) -> tuple:
    """``(u_min, u_max)`` of the scenario's controller settings (lists per channel)."""
    cfg = ControllerConfig.preset(sc.preset, sc.n, **sc.overrides)
    return list(cfg.u_min), list(cfg.u_max)


def simulate(ctrl, plant, R: np.ndarray, Ts: float = 1.0) -> tuple:
    """The closed loop of :func:`scenarios.cosim.loop.run_loop` without the diagnostics.

    Returns
    -------
    r, y, u : ndarray, shape (rows, n)
        Up to the sample where the run stopped.
    diverged : bool
        The plant left its domain or its output passed ``1e12``.
    """
    samples, n = R.shape
    Y, U = np.zeros((samples, n)), np.zeros((samples, n))
    for k in range(samples):
        y = plant.y
        u = ctrl.step(R[k], y)
        Y[k], U[k] = y, u
        try:
            y_next = plant.step(u, Ts)
        except PlantError:
            return R[:k + 1], Y[:k + 1], U[:k + 1], True
        if not np.all(np.abs(y_next) < 1e12):
            return R[:k + 1], Y[:k + 1], U[:k + 1], True
    return R, Y, U, False


def figure_key(sc: Scenario) -> str:
    """``ratio`` (to the floor) for step-like references that step within the window, else ``rms``
    (a smooth reference, or a set-point constant over the window, where the floor is 0)."""
    first, end = sc.window
    r = sc.reference(0)[max(first - 1, 0):end]
    return "ratio" if sc.step_like and bool(np.all(np.any(np.diff(r, axis=0) != 0, axis=0))) else "rms"


def pi_cost(sc: Scenario, kp: float, ki: float, seed: int = 0, backend: str = "inprocess") -> float:
    """The figure of merit of the PI ``(kp, ki)`` on ``sc`` (see the module docstring), run on ``backend``."""
    lo, hi = output_limits(sc)
    plant = make_plant(sc, seed)
    if backend == "native":
        gains = {"kp": [kp] * sc.n, "ki": [ki] * sc.n, "u_min": lo, "u_max": hi}
        r, y, _, diverged = simulate_native(gains, sc.plant, asdict(plant.params), sc.reference(seed), sc.Ts)
    elif backend == "inprocess":
        ctrl = DiscretePI([kp] * sc.n, [ki] * sc.n, lo, hi)
        r, y, _, diverged = simulate(ctrl, plant, sc.reference(seed), sc.Ts)
    else:
        raise ValueError(f"backend = {backend!r}; allowed: inprocess, native")
    if diverged or not np.isfinite(y).all():
        return math.inf
    m = channel_metrics(r, y, sc.window)
    key = "ratio_to_floor" if figure_key(sc) == "ratio" else "rms_error"
    return max(c[key] for c in m)


def tune_pi(sc: Scenario, seed: int = 0, backend: str = "inprocess") -> TunedPI:
    """Tune the PI's ``(kp, ki)`` on ``sc`` with ``seed``: coarse log grid, then compass search, the
    runs on ``backend`` (``inprocess`` or ``native``, a registry plant: the same gains).

    Returns
    -------
    TunedPI
        The best gains found, their cost and the number of closed-loop runs.
    """
    cache: dict = {}

    def cost(lkp: float, lki: float) -> float:
        key = (round(lkp, 9), round(lki, 9))
        if key not in cache:
            cache[key] = pi_cost(sc, 10.0 ** lkp, 10.0 ** lki, seed, backend)
        return cache[key]

    grid = [(math.log10(kp), math.log10(ki)) for kp in KP_GRID for ki in KI_GRID]
    best = min(grid, key=lambda p: cost(*p))
    best_cost = cost(*best)
    step = STEP_START
    while step >= STEP_END - 1e-12:
        moved = False
        for dk, di in ((step, 0.0), (-step, 0.0), (0.0, step), (0.0, -step)):
            cand = (best[0] + dk, best[1] + di)
            if not (BOX[0] <= cand[0] <= BOX[1] and BOX[2] <= cand[1] <= BOX[3]):
                continue
            c = cost(*cand)
            if c < best_cost:
                best, best_cost, moved = cand, c, True
                break
        if not moved:
            step /= 2.0
    return TunedPI(10.0 ** best[0], 10.0 ** best[1], best_cost, len(cache))


def _tuning_key(sc: Scenario, seed: int) -> str:
    """A hash of what a tuning depends on: the scenario's settings (not its name, description or
    path; a CSV reference by its content) and the code of the search, the PI and the plants."""
    refs = [(r.kind, sorted(r.params.items())) for r in sc.references]
    data = [sc.Ts, sc.samples, list(sc.window), sc.master, sc.plant, sorted(sc.plant_params.items()), sc.preset,
            sorted(sc.overrides.items()), refs, seed, hashlib.sha256(sc.reference(seed).tobytes()).hexdigest()]
    h = hashlib.sha256(json.dumps(data, default=str).encode())
    here = Path(__file__).resolve()
    for code in [here, here.parents[2] / "controller_fmu" / "core" / "pi.py",
                 *sorted((here.parents[2] / "plants").glob("*.py"))]:
        h.update(code.read_bytes())
    return h.hexdigest()[:32]


def _tuning_backend() -> str:
    """``native`` where the host library is there (or can be built), else ``inprocess``."""
    try:
        return "native" if host_library() is not None else "inprocess"
    except NativeBuildError:
        return "inprocess"


def cached_tune_pi(sc: Scenario, seed: int = 0) -> TunedPI:
    """:func:`tune_pi`, kept in the cache: a scenario tuned once is not searched again.

    The search runs in the compiled loop (``backend="native"``, ~100x faster, the same
    gains) where this machine has the host library, else in process."""
    def build(folder: Path) -> Path:
        t = tune_pi(sc, seed, _tuning_backend())
        out = folder / "tuned.json"
        out.write_text(json.dumps({"kp": t.kp, "ki": t.ki, "cost": t.cost, "runs": t.runs}) + "\n")
        return out

    data = json.loads(cached_file(Path("pi") / f"{_tuning_key(sc, seed)}.json", build).read_text())
    return TunedPI(data["kp"], data["ki"], data["cost"], data["runs"])


def pi_baseline(sc: Scenario, source: str = "tuned") -> tuple[Scenario, dict]:
    """The scenario with the PI baseline's gains in ``baseline``, and what they are.

    Parameters
    ----------
    sc : Scenario
    source : str
        ``tuned`` (:func:`cached_tune_pi` on seed 0, one ``(kp, ki)`` for every channel) or
        ``scenario`` (the file's ``[baseline]`` table). A plant FMU is not tuned here: its
        ``[baseline]`` is used, whichever the source.

    Returns
    -------
    Scenario
        ``sc`` with ``baseline = {"kp": [...], "ki": [...]}``.
    dict
        ``source`` (``tuned`` or ``scenario``), ``tuned`` (bool), ``gains`` and, when tuned,
        ``cost`` and ``runs``: what ``compare.json`` records.

    Raises
    ------
    ValueError
        One line: an unknown source, or a scenario without the ``[baseline]`` it needs.
    """
    if source not in PI_SOURCES:
        raise ValueError(f"pi = {source!r} is unknown; allowed: {', '.join(PI_SOURCES)}")
    if source == "scenario" or sc.plant_fmu is not None:
        if not sc.baseline:
            why = ("its plant is an FMU, on which the PI is not tuned here" if sc.plant_fmu is not None
                   else "--pi scenario asks for it")
            raise ValueError(f"scenario {sc.name!r} has no [baseline] table (kp, ki: one per channel), and "
                             f"{why}; add one to {sc.path or 'the scenario file'}")
        return sc, {"source": "scenario", "tuned": False, "gains": dict(sc.baseline)}
    t = cached_tune_pi(sc)
    gains = {"kp": [t.kp] * sc.n, "ki": [t.ki] * sc.n}
    return replace(sc, baseline=gains), {"source": "tuned", "tuned": True, "gains": gains, "cost": t.cost,
                                         "runs": t.runs}
