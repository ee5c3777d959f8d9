"""The in-process closed loop: controller and plant stepped in one process.

At sample ``k``: ``y = plant.y``, ``u = controller.step(r[k], y)``, record, then
``plant.step(u)``: the input applied over ``[k, k+1)`` shows at ``k + 1`` (eq. 2).
This is the discrete loop that the Gauss-Seidel co-simulation reproduces.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from controller_fmu.core import DIAGNOSTIC_NAMES
from plants.base import PlantError

__all__ = ["ResultTable", "run_loop", "DIAGNOSTIC_NAMES"]

#: Diagnostic signals per channel, in the order of the result columns.


class ResultTable:
    """Columns of equal length, ``time`` first, named as the FMU variables.

    Attributes
    ----------
    columns : dict[str, ndarray]
    diverged : bool
        The run stopped early (the plant left its domain or a signal blew up).
    message : str
        Why it stopped, or ``""``.
    """

    def __init__(self, columns: dict, diverged: bool = False, message: str = ""):
        if next(iter(columns), None) != "time":
            raise ValueError("the first column of a result must be 'time'")
        self.columns = {k: np.asarray(v, dtype=float) for k, v in columns.items()}
        self.diverged = diverged
        self.message = message

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __len__(self) -> int:
        return len(self.columns["time"])

    @property
    def names(self) -> list[str]:
        return list(self.columns)

    def channels(self, prefix: str) -> np.ndarray:
        """Stack ``prefix[1]``, ``prefix[2]``, ... as an array ``(rows, n)``."""
        cols = []
        i = 1
        while f"{prefix}[{i}]" in self.columns:
            cols.append(self.columns[f"{prefix}[{i}]"])
            i += 1
        if not cols:
            raise KeyError(prefix)
        return np.stack(cols, axis=1)

    def to_csv(self, path) -> Path:
        """Write as CSV (floats with 17 significant digits, which round-trip)."""
        path = Path(path)
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(self.names)
            data = np.column_stack([self.columns[k] for k in self.names])
            for row in data:
                w.writerow([repr(float(v)) for v in row])
        return path

    @classmethod
    def from_csv(cls, path) -> "ResultTable":
        """Read a CSV written by :meth:`to_csv`."""
        with Path(path).open(newline="") as fh:
            rows = list(csv.reader(fh))
        header, body = rows[0], rows[1:]
        data = np.array(body, dtype=float).reshape(len(body), len(header))
        return cls({h: data[:, j] for j, h in enumerate(header)})


def run_loop(controller, plant, reference, samples: int | None = None,
             Ts: float = 1.0, disturbance=None) -> ResultTable:
    """Run the closed loop for ``samples`` samples.

    Parameters
    ----------
    controller : HyperstableController
        Or anything with ``step(r, y)`` and ``diagnostics()``.
    plant : plants.Plant
    reference : ndarray, shape (samples, n)
    samples : int, optional
        Defaults to the length of ``reference``.
    Ts : float
        Sample period, for the ``time`` column and continuous plants.
    disturbance : ndarray, shape (samples, n), optional
        Added to the plant output before the controller sees it (a measured
        output disturbance).

    Returns
    -------
    ResultTable
        ``time``, ``r[i]``, ``y[i]``, ``u[i]`` and the diagnostics per channel;
        cut short with ``diverged = True`` if the plant raised :class:`PlantError`.
    """
    reference = np.asarray(reference, dtype=float)
    if reference.ndim == 1:
        reference = reference[:, None]
    samples = len(reference) if samples is None else int(samples)
    if samples > len(reference):
        raise ValueError(f"samples = {samples} exceeds the reference length {len(reference)}")
    n = reference.shape[1]
    diag_names = None
    rec = {k: np.zeros((samples, n)) for k in ("r", "y", "u", *DIAGNOSTIC_NAMES)}
    diverged, message, done = False, "", samples
    for k in range(samples):
        y = plant.y
        if disturbance is not None:
            y = y + disturbance[k]
        r = reference[k]
        u = controller.step(r, y)
        rec["r"][k], rec["y"][k], rec["u"][k] = r, y, u
        d = controller.diagnostics()
        if diag_names is None:
            diag_names = [name for name in DIAGNOSTIC_NAMES if name in d]
        for name in diag_names:
            rec[name][k] = d[name]
        try:
            y_next = plant.step(u, Ts)
        except PlantError as exc:
            diverged, message, done = True, str(exc), k + 1
            break
        if not np.all(np.abs(y_next) < 1e12):
            diverged, message, done = True, f"plant output blew up at sample {k + 1}: {y_next}", k + 1
            break
    cols = {"time": np.arange(done) * Ts}
    for name in ("r", "y", "u", *(diag_names or [])):
        for i in range(n):
            cols[f"{name}[{i + 1}]"] = rec[name][:done, i]
    return ResultTable(cols, diverged, message)
