"""Recording the rows of a co-simulation apart from stepping it (fmpy's ``Recorder`` idea).

The master (:mod:`scenarios.cosim.master`) calls, for one run::

    recorder.start(columns)        # the recorded variables, in column order (``time`` is added first)
    recorder.record(row)           # once per step: [t, value, value, ...]
    recorder.record_block(rows)    # or many rows at once: an array (rows, 1 + columns) (the native loop)
    table = recorder.finish()      # the result table (also after a failure: the rows so far)
    recorder.abort()               # instead of finish: drop everything (an exception other than a failed call)

:class:`MemoryRecorder` keeps the rows in a flat ``array('d')`` (8 bytes a
value).  :class:`CSVRecorder` streams them to a CSV file, so that memory stays
flat with the number of samples; the file is written beside its target and
renamed over it when the run ends (:mod:`scenarios.cosim.files`), and the table it
returns reads columns from the file only when they are used
(:class:`~scenarios.cosim.loop.CSVTable`).  The CSV format is
:meth:`ResultTable.to_csv`'s: ``time`` first, then the columns, floats as
``repr`` (17 significant digits, which round-trip), ``\\r\\n`` line ends.
"""
from __future__ import annotations

import contextlib
import csv
import os
import tempfile
from array import array
from pathlib import Path

import numpy as np

from .files import atomic_path
from .loop import CSVTable, ResultTable

__all__ = ["MemoryRecorder", "CSVRecorder", "temporary_recorder"]


class MemoryRecorder:
    """Rows kept in memory as one flat ``array('d')``."""

    def __init__(self):
        self.columns: list[str] = []
        self._data = array("d")

    def start(self, columns) -> None:
        self.columns = ["time", *columns]
        self._data = array("d")

    def record(self, row) -> None:
        self._data.extend(row)

    def record_block(self, rows) -> None:
        """Rows of an array ``(m, 1 + columns)``, copied in one go."""
        self._data.frombytes(np.ascontiguousarray(rows, dtype=float).tobytes())

    def finish(self) -> ResultTable:
        width = len(self.columns)
        data = np.frombuffer(self._data, dtype=float).reshape(-1, width) if width else np.zeros((0, 0))
        return ResultTable({name: data[:, j].copy() for j, name in enumerate(self.columns or ["time"])}
                           if width else {"time": np.zeros(0)})

    def abort(self) -> None:
        self._data = array("d")


class CSVRecorder:
    """Rows streamed to the CSV file ``path``, published atomically when the run ends.

    Parameters
    ----------
    path : path
        The result file.  Until :meth:`finish` the rows go to a temporary file
        in the same folder; ``path`` itself is replaced in one rename (a
        concurrent reader sees the previous file or the finished one).
    owned : bool
        The table :meth:`finish` returns removes the file when it is dropped
        (for a temporary result that nobody asked to keep).
    flush_every : int
        Rows between flushes of the file buffer.
    """

    def __init__(self, path, owned: bool = False, flush_every: int = 4096):
        self.path = Path(path)
        self.owned = owned
        self.flush_every = int(flush_every)
        self.columns: list[str] = []
        self._ctx = self._fh = self._writer = None
        self._count = 0

    def start(self, columns) -> None:
        self.abort()
        self.columns = ["time", *columns]
        self._ctx = atomic_path(self.path)
        tmp = self._ctx.__enter__()
        self._fh = open(tmp, "w", newline="")
        self._writer = csv.writer(self._fh)
        self._writer.writerow(self.columns)
        self._count = 0

    def record(self, row) -> None:
        self._writer.writerow([repr(float(v)) for v in row])
        self._count += 1
        if self._count % self.flush_every == 0:
            self._fh.flush()

    def record_block(self, rows) -> None:
        """Rows of an array ``(m, 1 + columns)``, written as :meth:`record` writes each."""
        rows = np.asarray(rows, dtype=float).tolist()
        self._fh.write("".join(",".join(map(repr, row)) + "\r\n" for row in rows))
        before, self._count = self._count, self._count + len(rows)
        if self._count // self.flush_every != before // self.flush_every:
            self._fh.flush()

    def finish(self) -> CSVTable:
        """Close the file, rename it over :attr:`path` and return its table."""
        if self._ctx is None:
            raise RuntimeError("CSVRecorder.finish before start")
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self._fh.close()
        ctx, self._ctx, self._fh = self._ctx, None, None
        ctx.__exit__(None, None, None)
        return CSVTable(self.path, owned=self.owned)

    def abort(self) -> None:
        """Drop the temporary file; :attr:`path` stays as it was."""
        if self._ctx is None:
            return
        self._fh.close()
        ctx, self._ctx, self._fh = self._ctx, None, None
        with contextlib.suppress(RuntimeError):
            ctx.__exit__(RuntimeError, RuntimeError("aborted"), None)


def temporary_recorder() -> CSVRecorder:
    """A :class:`CSVRecorder` into a new temporary file that goes with the table it returns."""
    fd, name = tempfile.mkstemp(prefix="hyperstable_result_", suffix=".csv")
    os.close(fd)
    os.unlink(name)
    return CSVRecorder(name, owned=True)
