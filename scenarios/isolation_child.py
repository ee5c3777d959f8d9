"""The child process of :mod:`scenarios.isolation`: the kinds of slave it builds, the framing, its loop.

``python -m scenarios.isolation_child RFD WFD SLOTFD PARENT_PID`` reads
batches of calls from ``RFD``, executes them on the slave (built by
``KINDS[kind][0]`` and instantiated with ``KINDS[kind][1]``, which supplies
this process's own logging callbacks), and writes each batch's answer to
``WFD``.  Before each call it writes the batch, the call's index and
``CLOCK_MONOTONIC`` into the shared slot ``SLOTFD``, so that the parent can
time the call out and name it after a crash.  It ends at the end of ``RFD``,
or, through a watchdog thread, when its parent is gone.

Another kind of slave (FMI 3.0's ``FMU3Slave``) is one more entry of
:data:`KINDS`: ``create(**kwargs) -> slave`` and ``instantiate(slave, logger,
*args)``; every other call is forwarded by name.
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

from fmpy import platform, sharedLibraryExtension
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

__all__ = ["KINDS", "fmi2_functions", "write_message", "read_message", "SLOT", "main"]

_HEADER = struct.Struct("<Q")
#: The shared slot: batch seq, op index, CLOCK_MONOTONIC at the op's start (-1: not started yet).
SLOT = struct.Struct("<3d")
_WATCHDOG_PERIOD = 0.5


# ------------------------------------------------------------------ kinds of slave (used in the child)
def fmi2_functions() -> list[str]:
    """The FMI 2.0 functions fmpy's ``FMU2Slave`` resolves when it loads a library (all must exist)."""
    return sorted(name for name, _ in inspect.getmembers(FMU2Slave) if name.startswith("fmi2"))


def _fmi2_create(guid, unzipDirectory, modelIdentifier, instanceName):
    """Load the FMU's library, check that it exports every function, and return fmpy's ``FMU2Slave``."""
    rel = f"binaries/{platform}/{modelIdentifier}{sharedLibraryExtension}"
    try:
        lib = ctypes.CDLL(os.path.join(unzipDirectory, *rel.split("/")))
    except OSError as exc:
        raise OSError(f"{rel} is not a loadable library ({str(exc).split(': ')[-1]})") from None
    missing = [name for name in fmi2_functions() if not hasattr(lib, name)]
    if missing:
        shown = ", ".join(missing[:6]) + (f", ... ({len(missing)} in all)" if len(missing) > 6 else "")
        raise OSError(f"{rel} lacks FMI 2.0 function(s) {shown}")
    return FMU2Slave(guid=guid, unzipDirectory=unzipDirectory, modelIdentifier=modelIdentifier,
                     instanceName=instanceName)


def _fmi2_instantiate(slave, logger, visible=False, logging_on=False):
    """``FMU2Slave.instantiate`` with the child's callbacks: ``logger(status, category, message)``."""
    def log(env, instance, status, category, message):
        logger(int(status), (category or b"").decode("utf-8", "replace"),
               (message or b"").decode("utf-8", "replace"))
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(log)
    cb.allocateMemory, cb.freeMemory = defaultCallbacks.allocateMemory, defaultCallbacks.freeMemory
    slave._isolation_callbacks = cb          # kept alive as long as the instance
    slave.instantiate(visible, cb, logging_on)


#: ``kind: (create(**kwargs) -> slave, instantiate(slave, logger, *args))``: how the child builds a slave.
KINDS = {"fmi2": (_fmi2_create, _fmi2_instantiate)}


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
    slave, kind = None, None
    logs: list = []

    def logger(status, category, message):
        logs.append((status, category, message))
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
                    kind = KINDS[args[0]]
                    slave = kind[0](**args[1])
                elif name == "instantiate":
                    result = kind[1](slave, logger, *args)
                else:
                    result = getattr(slave, name)(*args)
            except FMICallException as exc:
                outcome = ("status", (i, (exc.function, getattr(exc, "status", 3))))
            except Exception as exc:  # noqa: BLE001 - every failure goes back to the parent
                plain = name == "create" or type(exc) is Exception
                outcome = ("raise", (i, str(exc) if plain else f"{type(exc).__name__}: {exc}"))
            if outcome is not None:
                break
        reply = outcome or ("ok", result)
        write_message(wfd, (*reply, logs[:]))
        logs.clear()


def main(argv: list[str]) -> int:
    """``python -m scenarios.isolation_child RFD WFD SLOTFD PARENT_PID``: the child's entry point."""
    rfd, wfd, slot_fd, parent = (int(a) for a in argv)
    threading.Thread(target=_watchdog, args=(parent,), daemon=True, name="isolation-watchdog").start()
    _serve(rfd, wfd, slot_fd)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
