"""Running a sweep on Dask: one task per run, rows written as runs finish.

:func:`execute_run` is the task, run inside a Dask worker: it is
``run_scenario(scenario, controller, seed, backend)`` -- the code path of
``hyperstable simulate`` -- on a thread of its own, so that a run longer than
its timeout becomes a ``failed`` row instead of holding the sweep.  Whatever a
run raises becomes a ``failed`` row with the exception's message, and so does a
run whose plant FMU crashed, exited or hung in its child process
(``ScenarioRun.error``: the worker is unharmed); a run that diverges is a
``diverged`` row.

:func:`run_sweep` submits the missing runs to a ``distributed.Client`` and
writes each row (see :mod:`scenarios.studies.sweep_results`) as its task completes.  A
worker that dies has its tasks rescheduled on the other workers by the
scheduler (up to its ``allowed-failures``, 3 by default, after which the run is
a ``failed`` row naming the lost workers); tasks are also submitted with
``retries`` for errors outside the run itself.  After a timeout the driver asks
the worker's nanny to restart the worker, which ends the runaway thread.
"""
from __future__ import annotations

import logging
import os
import shutil
import sys
import tempfile
import threading
import time
import traceback
from contextlib import contextmanager
from dataclasses import dataclass

from ..scenario.runner import run_scenario
from .sweep_results import RowStore, failed_row, row_from_metrics
from .sweep_spec import RunSpec, SweepSpec

__all__ = ["execute_run", "run_sweep", "pending", "dask_client", "Progress", "SweepOutcome", "TASK_RETRIES"]

#: Retries of a task whose execution raised outside the run (the run's own errors are rows).
TASK_RETRIES = 2
_STUCK = "_timed_out"


def _worker_address() -> str:
    try:
        from distributed import get_worker
        return get_worker().address
    except (ImportError, ValueError):
        return ""


def _where(exc: BaseException) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    return f" (at {os.path.basename(tb[-1].filename)}:{tb[-1].lineno})" if tb else ""


def execute_run(run: RunSpec) -> dict:
    """Run one run of a sweep and return its row (the Dask task).

    Parameters
    ----------
    run : RunSpec

    Returns
    -------
    dict
        The row: the run's key columns, ``status``, ``message``, ``wall_s``,
        ``worker`` and the metrics of ``metrics.json``, one column per channel.
    """
    box: dict = {}

    def target() -> None:
        try:
            box["result"] = run_scenario(run.scenario, run.controller, run.seed, run.backend)
        except BaseException as exc:  # noqa: BLE001 - every failure of a run is a row
            box["error"] = exc

    start = time.perf_counter()
    thread = threading.Thread(target=target, name=f"hyperstable-run-{run.run_id}", daemon=True)
    thread.start()
    thread.join(run.timeout)
    wall = time.perf_counter() - start
    worker = _worker_address()
    if thread.is_alive():
        row = failed_row(run.key_columns(), f"timed out after {run.timeout:g} s (the sweep's timeout)",
                         wall, worker)
        row[_STUCK] = True
        return row
    if "error" in box:
        exc = box["error"]
        return failed_row(run.key_columns(), f"{type(exc).__name__}: {exc}{_where(exc)}", wall, worker)
    result = box["result"]
    if result.error:   # the plant's process crashed, exited or hung (the worker lives on) or teardown failed
        return failed_row(run.key_columns(), result.error, wall, worker)
    return row_from_metrics(run.key_columns(), result.metrics, wall, worker)


class Progress:
    """Runs done, running and failed: a tqdm bar when tqdm is installed, else a line.

    On a terminal the line is redrawn in place; elsewhere it is printed at each
    tenth of the sweep.
    """

    def __init__(self, total: int, done: int, stream=None):
        self.total, self.done, self.failed, self.running = total, done, 0, 0
        self.stream = stream or sys.stderr
        self.tty = getattr(self.stream, "isatty", lambda: False)()
        self._last_tenth = -1
        try:
            from tqdm import tqdm
            self.bar = tqdm(total=total, initial=done, file=self.stream, unit="run", dynamic_ncols=True)
        except ImportError:
            self.bar = None
        self.show()

    def update(self, status: str | None, running: int) -> None:
        if status is not None:
            self.done += 1
            self.failed += status != "ok"
            if self.bar is not None:
                self.bar.update(1)
        self.running = running
        self.show()

    def text(self) -> str:
        return f"sweep: {self.done}/{self.total} done, {self.running} running, {self.failed} failed or diverged"

    def show(self) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(f"running {self.running}, failed {self.failed}")
            return
        if self.tty:
            self.stream.write("\r" + self.text())
        else:
            tenth = 10 * self.done // max(self.total, 1)
            if tenth == self._last_tenth:
                return
            self._last_tenth = tenth
            self.stream.write(self.text() + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        elif self.tty:
            self.stream.write("\n")
            self.stream.flush()


@contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None):
    """A ``distributed.Client``: on ``scheduler``, or on a local cluster closed at the end.

    Parameters
    ----------
    workers : int, optional
        Worker processes of the local cluster (one thread each, on 127.0.0.1
        only, no dashboard); default ``os.cpu_count()``.  The scheduler's HTTP
        server, which distributed starts even without a dashboard (dask/distributed
        issues 7207, 8136; at port 8787, so a second cluster warned that the port
        was in use), is bound to a free port of 127.0.0.1; the cluster's scratch
        space (distributed's ``temporary-directory``) is a temporary folder removed
        with the cluster (the default, ``<tmp>/dask-scratch-space``, was left behind).
    scheduler : str, optional
        Address of a running scheduler (``tcp://host:port``); ``workers`` is
        then ignored.
    """
    from distributed import Client, LocalCluster
    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise OSError(f"--scheduler {scheduler}: cannot connect: {exc}") from None
        try:
            yield client
        finally:
            client.close()
        return
    n = workers or os.cpu_count() or 1
    if n < 1:
        raise ValueError(f"--workers {n}: allowed: >= 1")
    import dask
    scratch = tempfile.mkdtemp(prefix="hyperstable-dask-")
    try:
        with dask.config.set({"temporary-directory": scratch}):
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address="127.0.0.1:0", scheduler_kwargs={"dashboard": False},
                                   local_directory=scratch, silence_logs=logging.ERROR)
        try:
            client = Client(cluster)
            try:
                yield client
            finally:
                client.close()
        finally:
            cluster.close()
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


@dataclass
class SweepOutcome:
    """What a call of :func:`run_sweep` did: every row of the sweep and the ids it ran."""

    rows: list
    ran: list
    runs_path: object


def _running(client, remaining: int) -> int:
    try:
        return min(remaining, sum(client.nthreads().values()))
    except Exception:  # noqa: BLE001 - a progress figure only
        return 0


def run_sweep(spec: SweepSpec, out, client, retry_failed: bool = False, progress: bool = True,
              rebuild_every: float = 1.0) -> SweepOutcome:
    """Run the runs of ``spec`` that ``out`` has no row for, on ``client``.

    Parameters
    ----------
    spec : SweepSpec
    out : path
        Results folder (created); see :mod:`scenarios.studies.sweep_results`.
    client : distributed.Client or None
        None only when every run has its row already.
    retry_failed : bool
        Also run again the runs whose row is ``failed`` (timeouts, errors).
    progress : bool
        Show runs done, running and failed on stderr.
    rebuild_every : float
        Seconds between rewrites of ``runs.parquet`` while runs finish (the row
        files are written at once; ``runs.parquet`` is written again at the end).

    Returns
    -------
    SweepOutcome
    """
    from distributed import as_completed
    store = RowStore(out)
    runs = spec.runs()
    rows = store.load(r.run_id for r in runs)
    todo = _missing(runs, rows, retry_failed)
    if todo and client is None:
        raise ValueError(f"{len(todo)} run(s) to do and no Dask client")
    grid_columns = spec.grid_columns

    def rebuild():
        return store.rebuild([rows[r.run_id] for r in runs if r.run_id in rows], grid_columns)

    bar = Progress(len(runs), len(runs) - len(todo)) if progress else None
    ran = []
    futures, futs = {}, []
    last = time.monotonic()
    try:
        for r in todo:
            fut = client.submit(execute_run, r, key=f"hyperstable-run-{r.run_id}", pure=False,
                                retries=TASK_RETRIES)
            futures[fut.key] = r
            futs.append(fut)
        remaining = len(todo)
        if bar:
            bar.update(None, _running(client, remaining))
        completed = as_completed(futs) if futs else []
        futs.clear()   # as_completed holds them; each is released once its row is written
        for fut in completed:
            r = futures[fut.key]
            if fut.status in ("lost", "pending"):
                # its result was lost with a worker (restarted or dead) before we read it: the
                # scheduler computes it again, so wait for it once more
                completed.add(fut)
                continue
            if fut.status == "finished":
                row = fut.result()
            elif fut.status == "cancelled":
                row = failed_row(r.key_columns(), "cancelled (the scheduler lost the task)")
            else:
                exc = fut.exception()
                row = failed_row(r.key_columns(), f"{type(exc).__name__}: {exc}")
            fut.release()
            stuck = row.pop(_STUCK, False)
            store.write(row)
            rows[r.run_id] = row
            ran.append(r.run_id)
            remaining -= 1
            if stuck and row.get("worker"):
                _restart(client, row["worker"])
            if bar:
                bar.update(row["status"], _running(client, remaining))
            if time.monotonic() - last >= rebuild_every:
                rebuild()
                last = time.monotonic()
    finally:
        if bar:
            bar.close()
        path = rebuild()
    return SweepOutcome([rows[r.run_id] for r in runs if r.run_id in rows], ran, path)


def _missing(runs, rows: dict, retry_failed: bool) -> list:
    return [r for r in runs if r.run_id not in rows or (retry_failed and rows[r.run_id]["status"] == "failed")]


def pending(spec: SweepSpec, out, retry_failed: bool = False) -> list:
    """The runs of ``spec`` that ``out`` has no row for (and the failed ones, with ``retry_failed``)."""
    runs = spec.runs()
    return _missing(runs, RowStore(out).load(r.run_id for r in runs), retry_failed)


def _restart(client, address: str) -> None:
    """End a timed-out run's thread by restarting its worker through its nanny.

    A worker without a nanny is left alone (the scheduler would remove it for
    good): its runaway thread keeps one of its threads busy until the run ends.
    """
    log = logging.getLogger(__name__)
    try:
        info = client.scheduler_info().get("workers", {}).get(address, {})
        if not info.get("nanny"):
            log.warning("worker %s has no nanny: a timed-out run goes on in its background until it ends", address)
            return
        client.restart_workers([address], raise_for_error=False)
    except Exception as exc:  # noqa: BLE001 - the row is written; the worker only stays busy
        log.warning("could not restart worker %s after a timeout: %s", address, exc)
