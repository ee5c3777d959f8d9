"""The in-process closed loop: controller and plant stepped in one process.

At sample ``k``: ``y = plant.y``, ``u = controller.step(r[k], y)``, record, then
``plant.step(u)``: the input applied over ``[k, k+1)`` shows at ``k + 1`` (eq. 2).
This is the discrete loop that the Gauss-Seidel co-simulation reproduces.
"""
from __future__ import annotations

import contextlib
import csv
import itertools
import shutil
import tempfile
import weakref
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from controller_fmu.core import DIAGNOSTIC_NAMES
from plants.base import PlantError

from .files import atomic_write, publish

__all__ = ["ResultTable", "CSVTable", "run_loop", "envelope", "DIAGNOSTIC_NAMES"]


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
        """Write as CSV (floats with 17 significant digits, which round-trip), atomically."""
        path = Path(path)
        with atomic_write(path, newline="") as fh:
            w = csv.writer(fh)
            w.writerow(self.names)
            data = np.column_stack([self.columns[k] for k in self.names])
            for row in data:
                w.writerow([repr(float(v)) for v in row])
        return path

    @classmethod
    def from_csv(cls, path, diverged: bool = False, message: str = "") -> "CSVTable":
        """Read a CSV written by :meth:`to_csv` (or streamed by the master), column by column on use.

        Returns
        -------
        CSVTable
            Holds the file open: what it reads is the file as it was when
            opened, even if the path is replaced afterwards.
        """
        return CSVTable(path, diverged, message)


class _LazyColumns(Mapping):
    """``{name: column}`` of a :class:`CSVTable`: columns read from its column store on access."""

    def __init__(self, table: "CSVTable"):
        self._table = table

    def __getitem__(self, name: str) -> np.ndarray:
        return self._table._column(name)

    def __iter__(self):
        return iter(self._table.header)

    def __len__(self) -> int:
        return len(self._table.header)

    def __contains__(self, name) -> bool:
        return name in self._table.header


class CSVTable(ResultTable):
    """A result table backed by a CSV file, whose columns are read only when used.

    A long run's table (10^6 rows of ~27 columns are ~220 MB as floats) need
    never be in memory whole.  On the first access the CSV is parsed once, in
    blocks of :attr:`BLOCK_ROWS` rows, into an anonymous temporary column store
    (float64, column after column; gone when the table is closed); a column is
    then one read of ``8 rows`` bytes.  Columns read are kept in memory up to
    :attr:`CACHE_BYTES` in all, the oldest dropped first.

    Parameters
    ----------
    path : path
        A CSV file with a header row, ``time`` first.
    diverged, message
        As for :class:`ResultTable`.
    owned : bool
        The file is this table's own temporary file: removed when the table is
        garbage-collected (or at interpreter exit) unless :meth:`adopt` moved it.
    """

    BLOCK_ROWS = 5_000
    CACHE_BYTES = 64 * 2 ** 20

    def __init__(self, path, diverged: bool = False, message: str = "", owned: bool = False):
        self.path = Path(path)
        self._fh = open(self.path, "rb")    # pins the file: a later os.replace of the path changes nothing here
        self._store = None
        self._finalizer = weakref.finalize(self, _close, [self._fh], self.path if owned else None)
        first = self._fh.readline().decode("utf-8", "replace").strip()
        self.header = first.split(",") if first else []
        if not self.header or self.header[0] != "time":
            self.close()
            raise ValueError(f"{self.path}: not a result file (the first column of a result must be 'time')")
        self._rows = None
        self._cache: dict = {}
        self.columns = _LazyColumns(self)
        self.diverged = diverged
        self.message = message

    def __len__(self) -> int:
        if self._rows is None:
            self._fh.seek(0)
            count, last = 0, b"\n"
            for block in iter(lambda: self._fh.read(1 << 20), b""):
                count += block.count(b"\n")
                last = block[-1:]
            self._rows = max(0, count - 1 + (last != b"\n"))
        return self._rows

    def _build_store(self) -> None:
        """One pass over the CSV into the column store."""
        rows, width = len(self), len(self.header)
        store = tempfile.TemporaryFile(prefix="hyperstable_columns_")
        self._finalizer.peek()[2][0].append(store)
        self._fh.seek(0)
        self._fh.readline()
        done = 0
        while done < rows:
            lines = [line.decode() for line in itertools.islice(self._fh, self.BLOCK_ROWS)]
            if not lines:
                break
            block = np.loadtxt(lines, delimiter=",", ndmin=2, dtype=float)
            if block.shape[1] != width:
                raise ValueError(f"{self.path}: rows of {block.shape[1]} cells under a header of {width}")
            for j in range(width):
                store.seek((j * rows + done) * 8)
                store.write(np.ascontiguousarray(block[:, j]).tobytes())
            done += len(block)
        store.flush()
        self._store = store

    def _column(self, name: str) -> np.ndarray:
        if name in self._cache:
            return self._cache[name]
        if name not in self.header:
            raise KeyError(name)
        if self._store is None:
            self._build_store()
        rows = len(self)
        self._store.seek(self.header.index(name) * rows * 8)
        col = np.empty(rows, dtype=float)
        if self._store.readinto(memoryview(col).cast("B")) != col.nbytes:
            raise ValueError(f"{self.path}: the column store of {name!r} is short")
        budget = self.CACHE_BYTES - col.nbytes
        while self._cache and sum(c.nbytes for c in self._cache.values()) > budget:
            self._cache.pop(next(iter(self._cache)))
        if col.nbytes <= self.CACHE_BYTES:
            self._cache[name] = col
        return col

    def drop_cache(self) -> None:
        """Forget the columns kept in memory (they are read again from the column store on use)."""
        self._cache.clear()

    def load(self, names) -> None:
        """Make the columns ``names`` ready (the first call parses the file, once)."""
        for name in names:
            self._column(name)

    def adopt(self, path) -> Path:
        """Move this table's own temporary file to ``path`` (atomically) and keep it there."""
        path = publish(self.path, path)
        handles = self._finalizer.peek()[2][0]
        self._finalizer.detach()
        self._finalizer = weakref.finalize(self, _close, handles, None)
        self.path = Path(path)
        return self.path

    def copy_to(self, path) -> Path:
        """Write the file as it was opened to ``path`` (atomically)."""
        with atomic_write(path, "wb") as out:
            self._fh.seek(0)
            shutil.copyfileobj(self._fh, out, 1 << 20)
        return Path(path)

    @property
    def owned(self) -> bool:
        """The file is a temporary one that goes with this table."""
        info = self._finalizer.peek()
        return bool(info and info[2][1] is not None)

    def close(self) -> None:
        """Close the file and the column store (and remove the file if it is this table's own)."""
        self._finalizer()


def _close(handles: list, remove: Path | None) -> None:
    for fh in handles:
        fh.close()
    if remove is not None:
        with contextlib.suppress(OSError):
            remove.unlink()


def envelope(x: np.ndarray, y: np.ndarray, points: int = 4000) -> tuple:
    """At most ``points`` samples of the curve ``(x, y)`` that keep its minimum and maximum per block.

    For drawing a long record (a figure is a few thousand pixels wide): the
    rows are cut into ``points // 2`` blocks and each block is drawn by its
    lowest and its highest sample, in time order, so that no spike, limit
    or transient disappears.  Short records are returned as they are.
    """
    x, y = np.asarray(x), np.asarray(y)
    n = len(y)
    if n <= points or points < 2:
        return x, y
    bins = points // 2
    k = -(-n // bins)
    padded = np.concatenate([y, np.full(bins * k - n, y[-1])]).reshape(bins, k)
    base = np.arange(bins) * k
    pair = np.sort(np.stack([padded.argmin(axis=1), padded.argmax(axis=1)], axis=1), axis=1)
    idx = np.minimum((base[:, None] + pair).ravel(), n - 1)
    return x[idx], y[idx]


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
