"""The child process of :mod:`scenarios.cosim.isolation`: opening the slave, the framing, its loop.

``python -m scenarios.cosim.isolation_child RFD WFD SLOTFD PARENT_PID`` reads
batches of calls from ``RFD``, executes them on a slave of
:mod:`scenarios.cosim.slaves` (opened by the batch's ``create`` call,
:func:`open_checked`, which says why a library does not load or which FMI
functions it lacks), and writes each batch's answer, with the FMU's new log messages,
to ``WFD``.  Before each call it writes the batch, the call's index and
``CLOCK_MONOTONIC`` into the shared slot ``SLOTFD``, so that the parent can
time the call out and name it after a crash.  It ends at the end of ``RFD``,
or, through a watchdog thread, when its parent is gone.
"""
from __future__ import annotations

import ctypes
import inspect
import mmap
import os
import pickle
import signal
import struct
import sys
import threading
import time

from fmpy import platform, platform_tuple, read_model_description, sharedLibraryExtension
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

from scenarios.cosim.slaves import open_slave
from scenarios.cosim.variables import is_fmi3

__all__ = ["open_checked", "required_functions", "write_message", "read_message", "SLOT", "main"]

_HEADER = struct.Struct("<Q")
#: The shared slot: batch seq, op index, CLOCK_MONOTONIC at the op's start (-1: not started yet).
SLOT = struct.Struct("<3d")
_WATCHDOG_PERIOD = 0.5


# ------------------------------------------------------------------ opening the slave
def required_functions(cls, prefix: str) -> list[str]:
    """The FMI functions fmpy's slave class ``cls`` resolves when it loads a library (all must exist)."""
    return sorted(name for name, _ in inspect.getmembers(cls) if name.startswith(prefix))


def _library_problem(path: str, unzipdir: str) -> str | None:
    """Why the extracted FMU's library does not open: not loadable, or lacking FMI functions."""
    md = read_model_description(path)
    fmi3 = is_fmi3(md)
    rel = (f"binaries/{platform_tuple if fmi3 else platform}/{md.coSimulation.modelIdentifier}"
           f"{sharedLibraryExtension}")
    try:
        lib = ctypes.CDLL(os.path.join(unzipdir, *rel.split("/")))
    except OSError as exc:
        return f"{rel} is not a loadable library ({str(exc).split(': ')[-1]})"
    prefix = "fmi3" if fmi3 else "fmi2"
    missing = [f for f in required_functions(FMU3Slave if fmi3 else FMU2Slave, prefix) if not hasattr(lib, f)]
    if missing:
        shown = ", ".join(missing[:6]) + (f", ... ({len(missing)} in all)" if len(missing) > 6 else "")
        return f"{rel} lacks FMI {'3.0' if fmi3 else '2.0'} function(s) {shown}"
    return None


def open_checked(path: str, name: str, unzipdir: str):
    """Open the FMU's slave (:func:`scenarios.cosim.slaves.open_slave`); when its library does not open, say why
    (not a loadable library, or which FMI functions it lacks) rather than fmpy's message."""
    try:
        return open_slave(path, name, unzipdir)
    except Exception as exc:  # noqa: BLE001 - fmpy raises plain exceptions
        raise OSError(_library_problem(path, unzipdir) or " ".join(str(exc).split())) from None


# ------------------------------------------------------------------ framing
def write_message(fd: int, obj) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    data = _HEADER.pack(len(data)) + data
    while data:
        data = data[os.write(fd, data):]


def _read_exact(fd: int, n: int) -> bytes | None:
    chunks = []
    while n:
        chunk = os.read(fd, n)
        if not chunk:
            return None
        chunks.append(chunk)
        n -= len(chunk)
    return b"".join(chunks)


def read_message(fd: int):
    head = _read_exact(fd, _HEADER.size)
    if head is None:
        raise EOFError
    body = _read_exact(fd, _HEADER.unpack(head)[0])
    if body is None:
        raise EOFError
    return pickle.loads(body)


# ------------------------------------------------------------------ the child's side
def _watchdog(parent: int) -> None:
    """End this process group when the parent is gone (a killed master or Dask worker)."""
    while True:
        time.sleep(_WATCHDOG_PERIOD)
        if os.getppid() != parent:
            os.killpg(0, signal.SIGKILL)


def _serve(rfd: int, wfd: int, slot_fd: int) -> None:
    """Execute the parent's batches until the end of its pipe."""
    shm = mmap.mmap(slot_fd, SLOT.size)
    slot = memoryview(shm).cast("d")
    slot[0] = 0.0                        # started
    slave, sent = None, 0                # the slave and how much of its log the parent has
    while True:
        try:
            seq, ops = read_message(rfd)
        except EOFError:
            return
        result, outcome = None, None
        for i, (name, args) in enumerate(ops):
            slot[2] = time.monotonic()
            slot[1] = float(i)
            slot[0] = float(seq)
            try:
                if name == "create":
                    slave = open_checked(*args)
                else:
                    result = getattr(slave, name)(*args)
            except FMICallException as exc:
                outcome = ("status", (i, (exc.function, getattr(exc, "status", 3))))
            except Exception as exc:  # noqa: BLE001 - every failure goes back to the parent
                outcome = ("raise", (i, (type(exc).__name__, str(exc))))
            if outcome is not None:
                break
        reply = outcome or ("ok", result)
        log = slave.log[sent:] if slave is not None else []
        sent += len(log)
        write_message(wfd, (*reply, log))


def main(argv: list[str]) -> int:
    """``python -m scenarios.cosim.isolation_child RFD WFD SLOTFD PARENT_PID``: the child's entry point."""
    rfd, wfd, slot_fd, parent = (int(a) for a in argv)
    threading.Thread(target=_watchdog, args=(parent,), daemon=True, name="isolation-watchdog").start()
    _serve(rfd, wfd, slot_fd)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
