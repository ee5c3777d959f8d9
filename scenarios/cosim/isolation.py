"""A foreign FMU in a child process of its own: the proxy the master calls, and the child's loop.

A plant FMU the user brings may crash (a signal), call ``exit()``, overflow its
stack, loop for ever or sleep in any FMI call.  In process, each of these takes
the master down or hangs it.  :class:`IsolatedSlave` has the method set of the
slaves of :mod:`scenarios.cosim.slaves` (FMI 2.0 and FMI 3.0 alike); it forwards the
calls to a child process (``python -m scenarios.cosim.isolation_child``) that opens
the slave there (:func:`scenarios.cosim.slaves.open_slave`, which loads the FMU's
library) and makes them, and turns whatever goes wrong there into a
:class:`ChildFailure`: one line naming the FMU, the FMI call, the simulation
time and the cause.

Protocol.  Parent and child talk over two pipes (``pass_fds``; the child's own
stdout and stderr stay the FMU's).  A message is a pickled ``(seq, ops)``, each
op a method name and its arguments; the reply is the last op's result, or the
index of the op that raised and what it raised, plus the FMU's log messages.
Calls whose result the master does not use (``set_real``, ``do_step``) are
*deferred*: they are sent with the next call that returns something
(``get_real``), so that one sample of a Gauss-Seidel or Jacobi loop is
one round trip however many sub-steps the plant takes.  A deferred call that
fails is reported under its own name and time (:attr:`ChildCallError.call`).

Time limit.  The child writes, into a small memory-mapped file shared with the
parent, the batch and the op it is executing and when it started it.  The
parent waits for the reply with ``poll``; an op that has run longer than
``timeout`` seconds, or a child that died (end of file on the pipe), ends the
child's whole process group (``SIGKILL``) and the proxy raises.  The same slot
says which call a crashed child was in.  A child whose parent died ends itself
(a watchdog thread polls ``getppid``).

Both FMI versions.  The child opens the slave of :mod:`scenarios.cosim.slaves`
(``FMU2Slave`` or ``FMU3Slave``; when the library does not open it says why:
not a loadable library, or the FMI functions it lacks); the messages name each
version's FMI functions (:meth:`IsolatedSlave.function`).

POSIX only (``pass_fds``, ``poll`` on pipes, process groups).
"""
from __future__ import annotations

import mmap
import os
import select
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fmpy import read_model_description
from fmpy.fmi1 import FMICallException

from .isolation_child import SLOT, read_message, write_message
from .slaves import Slave2, Slave3, StepEnded
from .variables import is_fmi3

__all__ = ["IsolatedSlave", "ChildFailure", "ChildCallError", "ChildRaised", "STARTUP_LIMIT", "SUPPORTED",
           "DEFAULT_ISOLATION", "DEFAULT_TIMEOUT"]

#: Seconds the child may take to start (a Python interpreter and fmpy), apart from any FMI call.
STARTUP_LIMIT = 60.0
#: Seconds the child may take to pick up a message before a call starts (on top of the call's limit).
PICKUP_GRACE = 10.0
#: Process isolation needs POSIX pipes, ``poll`` and process groups.
SUPPORTED = os.name == "posix"
#: ``[plant] isolation`` by default: a child process where the platform allows it (POSIX).
DEFAULT_ISOLATION = "process" if SUPPORTED else "none"
#: ``[plant] timeout`` by default: seconds one FMI call of an isolated FMU may take.
DEFAULT_TIMEOUT = 60.0
#: Methods whose result the master ignores: sent with the next call that returns one.
DEFERRED = frozenset({"set_real", "do_step"})
#: The generic call (:meth:`scenarios.cosim.slaves._Slave.function`) behind each method, for messages.
_GENERIC = {"instantiate": "Instantiate", "enter_initialization": "EnterInitializationMode",
            "set_start": "SetStart", "exit_initialization": "ExitInitializationMode", "get_real": "GetReal",
            "set_real": "SetReal", "get_boolean": "GetBoolean", "get_integer": "GetInteger", "do_step": "DoStep",
            "terminate": "Terminate",
            "free": "FreeInstance", "ref": "GetVariableNames", "scalars": "GetVariableNames"}


class ChildFailure(RuntimeError):
    """The child process crashed, exited, timed out or could not start: the message is one line.

    Attributes
    ----------
    call : str
        The FMI call in progress (``fmi2DoStep``; ``loading`` before the library was loaded).
    time : float
        Simulation time of that call.
    """

    def __init__(self, msg: str, call: str = "", time_: float = 0.0):
        super().__init__(msg)
        self.call, self.time = call, time_


class ChildRaised(Exception):
    """A call in the child raised (not a status): the exception's type and message, its call and time."""

    def __init__(self, msg: str, call: str, time_: float):
        super().__init__(msg)
        self.call, self.time = call, time_


class ChildCallError(FMICallException):
    """An FMI call in the child returned a status worse than warning: fmpy's exception, with its call and time."""

    def __init__(self, function: str, status: int, call: str, time_: float):
        super().__init__(function, status)
        self.status, self.call, self.time = status, call, time_


# ------------------------------------------------------------------ the parent's side
def _describe_exit(code: int) -> tuple[str, str]:
    """``(verb, cause)`` of a child's return code: ``crashed``/``signal 11, segmentation fault``."""
    if code < 0:
        try:
            name = (signal.strsignal(-code) or signal.Signals(-code).name).lower()
        except (ValueError, AttributeError):
            name = "unknown signal"
        return ("aborted" if -code == signal.SIGABRT else "crashed"), f"signal {-code}, {name}"
    return "exited", f"exit status {code}"


class IsolatedSlave:
    """A slave of :mod:`scenarios.cosim.slaves` in a child process: the same methods, forwarded.

    Parameters
    ----------
    path : path
        The ``.fmu`` file (FMI 2.0 or 3.0).
    name : str
        Instance name.
    unzipdir : path
        Folder the child extracts it into (the caller removes it).
    timeout : float
        Seconds one FMI call may take in the child.
    label : str
        How messages name the FMU (``plant FMU 'Tank2'``).

    Notes
    -----
    The child is started by :meth:`instantiate` (which first opens the slave
    there, so a library that cannot load is reported as ``loading``); every
    failure afterwards leaves the proxy closed, and later calls raise the same
    :class:`ChildFailure`.  ``ref`` and ``scalars`` are forwarded too (FMI 3.0
    slaves number array elements as they are asked for).
    """

    def __init__(self, path, name: str, unzipdir, timeout: float, label: str):
        if not timeout > 0:
            raise ValueError(f"timeout = {timeout!r}; allowed: > 0 seconds")
        self.path, self.name, self.unzipdir = str(path), name, str(unzipdir)
        self.timeout, self.label = float(timeout), label
        self.md = read_model_description(self.path)
        self._kind = Slave3 if is_fmi3(self.md) else Slave2   # for the names of its FMI functions
        self.proc = None
        self.failure: ChildFailure | None = None
        self.log: list[tuple[int, str]] = []
        self._pending: list = []
        self._seq = 0
        self._time = 0.0
        self._busy = False

    # ---------------------------------------------------------- lifecycle
    def _start(self) -> None:
        self._shm_file = tempfile.TemporaryFile(prefix="hyperstable_isolation_")
        self._shm_file.write(SLOT.pack(-1.0, -1.0, 0.0))
        self._shm_file.flush()
        self._shm = mmap.mmap(self._shm_file.fileno(), SLOT.size)
        to_child_r, self._to_child = os.pipe()
        self._from_child, from_child_w = os.pipe()
        root = str(Path(__file__).resolve().parents[2])   # the folder that holds the scenarios package
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p))
        fds = (to_child_r, from_child_w, self._shm_file.fileno())
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "scenarios.cosim.isolation_child", *map(str, fds), str(os.getpid())],
                pass_fds=fds, stdin=subprocess.DEVNULL, env=env, start_new_session=True, close_fds=True)
        finally:
            os.close(to_child_r)
            os.close(from_child_w)
        self._poller = select.poll()          # not select(): a worker may hold more than FD_SETSIZE files
        self._poller.register(self._from_child, select.POLLIN)
        self._started = time.monotonic()

    def _kill(self) -> None:
        """End the child's process group and reap the child; close the pipes and the slot."""
        if self.proc is not None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:   # pragma: no cover - SIGKILL is not refused
                pass
        for name in ("_to_child", "_from_child"):
            fd = getattr(self, name, None)
            if fd is not None:
                os.close(fd)
                setattr(self, name, None)
        shm = getattr(self, "_shm", None)
        if shm is not None:
            shm.close()
            self._shm_file.close()
            self._shm = None

    def close(self) -> None:
        """End the child, whatever it is doing (no FMI call is made)."""
        self._kill()
        self._pending = []

    # ---------------------------------------------------------- calls
    def function(self, what: str) -> str:
        """The FMI function of a generic call (``DoStep`` -> ``fmi2DoStep``), as the slave would name it."""
        return "setting start values" if what == "SetStart" else \
            self._kind.FUNCTIONS.get(what, f"{self._kind.PREFIX}{what}")

    def last_message(self) -> str:
        return self.log[-1][1] if self.log else "(no log message)"

    def warnings(self) -> list:
        return [m for s, m in self.log if s == 1]

    def _name(self, method: str) -> str:
        return "loading" if method == "create" else self.function(_GENERIC.get(method, method))

    def _fail(self, verb: str, cause: str, op, text: str | None = None) -> ChildFailure:
        """Close the proxy for good with the one-line message of what ended it."""
        call, t = (self._name(op[0]), op[2]) if op is not None else ("start-up", self._time)
        where = ("while starting its process" if op is None else "while loading its library"
                 if call == "loading" else f"in {call} at t = {t:g}")
        self.failure = ChildFailure(text or f"{self.label} {verb} {where} ({cause})", call, t)
        self._kill()
        return self.failure

    def _slot(self) -> tuple[float, float, float]:
        return SLOT.unpack_from(self._shm, 0)

    def _deadline(self, seq: int, sent: float) -> tuple[float, int | None]:
        """When the child is over its time and which op it is in (None: not started on this batch)."""
        s, i, start = self._slot()
        if s < 0:
            return self._started + STARTUP_LIMIT, None
        if s != seq:
            return sent + self.timeout + PICKUP_GRACE, None
        return start + self.timeout, int(i)

    def _exchange(self, ops: list):
        """Send ``ops``, wait for the reply within the limits, return the last op's result."""
        if self.failure is not None:
            raise self.failure
        self._seq += 1
        seq = self._seq
        self._busy = True
        try:
            write_message(self._to_child, (seq, [(name, args) for name, args, _t in ops]))
        except OSError:
            pass                      # the child is gone: the read below sees the end of the file
        sent = time.monotonic()
        while True:
            deadline, index = self._deadline(seq, sent)
            wait = deadline - time.monotonic()
            ready = self._poller.poll(max(0, min(int(wait * 1000) + 1, 1000))) if wait > 0 else []
            if ready:
                break
            code = self.proc.poll()
            if code is not None:
                raise self._fail(*_describe_exit(code), ops[index] if index is not None else None)
            if time.monotonic() >= self._deadline(seq, sent)[0]:
                op = ops[index] if index is not None else None
                what = "took longer than" if op is not None else "did not start within"
                limit = self.timeout if op is not None else STARTUP_LIMIT
                raise self._fail("timed out", f"{what} {limit:g} s; its process was killed", op)
        try:
            reply = read_message(self._from_child)
        except EOFError:
            index = self._deadline(seq, sent)[1]
            try:
                code = self.proc.wait(timeout=self.timeout + PICKUP_GRACE)
            except subprocess.TimeoutExpired:
                code = None
            verb, cause = _describe_exit(code) if code is not None else ("crashed", "closed its pipe")
            raise self._fail(verb, cause, ops[index] if index is not None else None) from None
        self._busy = False
        return self._answer(reply, ops)

    def _answer(self, reply, ops):
        kind, payload, logs = reply
        self.log += logs
        if kind == "ok":
            return payload
        index, detail = payload
        name, _args, t = ops[index]
        if kind == "status":
            function, status = detail
            raise ChildCallError(function, status, self._name(name), t)
        if name == "create":
            raise self._fail("", "", ops[index], f"{self.label}: {detail[1]}")
        raise _raised(detail, self._name(name), t)

    def _op(self, name: str, args: tuple, flush: bool):
        t = self._time
        if name == "do_step":
            t = float(args[0])
            self._time = t + float(args[1])
        elif name == "enter_initialization":
            self._time = t = float(args[0])
        self._pending.append((name, args, t))
        if not flush:
            return None
        ops, self._pending = self._pending, []
        return self._exchange(ops)

    def flush(self) -> None:
        """Send the deferred calls now (and raise what they raised)."""
        if self._pending:
            ops, self._pending = self._pending, []
            self._exchange(ops)

    def instantiate(self, logging_on: bool = False) -> None:
        """Start the child, open the slave there and instantiate it."""
        if self.proc is None:
            self._start()
            self._op("create", (self.path, self.name, self.unzipdir), False)
        self._op("instantiate", (logging_on,), True)

    def free(self) -> None:
        """Free the instance and unload the library in the child, then end the child (calls still
        deferred are dropped: the run they belonged to has ended)."""
        self._pending = []
        try:
            if self.failure is None and not self._busy and self.proc is not None:
                self._op("free", (), True)
        finally:
            self._kill()

    def __getattr__(self, name: str):
        if name.startswith("_") or name not in _GENERIC:
            raise AttributeError(name)

        def call(*args):
            return self._op(name, args, name not in DEFERRED)
        call.__name__ = name
        return call

    def __del__(self):   # pragma: no cover - the master frees explicitly; this is the last resort
        try:
            self._kill()
        except Exception:  # noqa: BLE001
            pass


def _raised(detail, call: str, t: float) -> Exception:
    """The exception of a call that raised in the child: a ``StepEnded`` or ``ValueError`` as such (the
    master and the scenario checks know them), anything else a :class:`ChildRaised`; with ``call``, ``time``."""
    typ, message = detail
    exc = StepEnded(message) if typ == "StepEnded" else ValueError(message) if typ == "ValueError" else \
        ChildRaised(message if typ == "Exception" else f"{typ}: {message}", call, t)
    exc.call, exc.time = call, t
    return exc
