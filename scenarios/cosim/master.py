"""A co-simulation master on fmpy's ``FMU2Slave`` and ``FMU3Slave``.

Fixed communication step ``h``, any number of FMUs and connections, two modes:

``gauss-seidel``
    FMUs step one after another in the given order; each FMU's inputs are set
    from the latest outputs, including those its predecessors produced in this
    same step.  Controller first on ``y(t)``, then the plant on ``u(t)``
    reproduces the discrete loop exactly.
``jacobi``
    Every FMU's inputs are set from the outputs at the start of the step, then
    all step.  For the paper loop this adds exactly one sample of delay: the
    plant receives ``u(t-1)`` at step ``t`` (documented and tested).

An FMU may take ``substeps = m`` steps of ``h / m`` per communication step
(a plant FMU with a continuous-time model inside, see :mod:`scenarios.cosim.user_plant`):
its inputs are set once before the ``m`` steps and held over them (the
controller samples and holds), its outputs are read after the last one.

FMI 2.0 and FMI 3.0 co-simulation FMUs mix freely: each instance is a slave of
:mod:`scenarios.cosim.slaves` (one method set for both versions), and a connection or
an input may name an element of an FMI 3.0 array (``u[2]``).

Every FMI call's status is checked; a status worse than warning stops the run
with :class:`MasterError` naming the FMU, the call, the time and the FMU's own
last log message.  Instances are always terminated and freed, and extracted
folders removed.  The recorder's rows are published before the instances are
terminated and freed, so that a failing teardown leaves the complete result
(``MasterError.complete``).

An FMU with ``isolation = "process"`` runs in a child process of its own
(:class:`scenarios.cosim.isolation.IsolatedSlave`, the same method set), each call
within ``timeout`` seconds: a crash, an exit or a time-out there is a
:class:`MasterError` whose message is the one line of
:class:`~scenarios.cosim.isolation.ChildFailure`, and the master lives on.
"""
from __future__ import annotations

import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from fmpy.fmi1 import FMICallException

from .isolation import DEFAULT_TIMEOUT, ChildFailure, IsolatedSlave
from .loop import ResultTable
from .recorder import MemoryRecorder
from .slaves import StepEnded, open_slave
from .variables import INT_TYPES

__all__ = ["FMUSpec", "Connection", "Master", "MasterError", "MODES", "ISOLATION"]

MODES = ("gauss-seidel", "jacobi")
#: Where an FMU's library runs: in the master's process, or in a child process of its own.
ISOLATION = ("none", "process")
_STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]


class MasterError(RuntimeError):
    """A co-simulation stopped on an FMI call that did not return OK/warning.

    Attributes
    ----------
    partial : ResultTable or None
        The rows recorded before the failure.
    fatal : bool
        Not an FMU refusing a step of the loop (a divergence) but a failure of
        the run itself: an isolated FMU's process crashed, exited or timed out,
        an FMU could not be instantiated or initialised, or teardown failed.
    complete : bool
        The rows cover every step: the failure came in teardown
        (``Terminate``, ``FreeInstance``), after they were published.
    """

    def __init__(self, msg: str, partial: ResultTable | None = None, fatal: bool = False,
                 complete: bool = False):
        super().__init__(msg)
        self.partial, self.fatal, self.complete = partial, fatal, complete


@dataclass
class FMUSpec:
    """One FMU of a co-simulation.

    Attributes
    ----------
    name : str
        Instance name.
    path : Path
        The ``.fmu`` file.
    parameters : dict
        ``{variable: value}`` set in initialisation mode (Real, Integer,
        Enumeration, Boolean or String variables; in an FMI 3.0 FMU any of its
        types, an array as a list of its elements or one element ``A[1]``).
    substeps : int
        ``m >= 1``: ``doStep`` calls of ``h / m`` per communication step ``h``.
    isolation : str
        ``none`` (in the master's process) or ``process`` (a child process of
        its own, :mod:`scenarios.cosim.isolation`).
    timeout : float
        With ``isolation = "process"``: seconds one FMI call may take.
    """

    name: str
    path: Path
    parameters: dict = field(default_factory=dict)
    substeps: int = 1
    isolation: str = "none"
    timeout: float = DEFAULT_TIMEOUT


@dataclass(frozen=True)
class Connection:
    """``src_fmu.src_var -> dst_fmu.dst_var`` (Real variables)."""

    src_fmu: str
    src_var: str
    dst_fmu: str
    dst_var: str


class _Instance:
    """One FMU of a run: its slave (:func:`scenarios.cosim.slaves.open_slave`) under its instance name."""

    def __init__(self, spec: FMUSpec, workdir: Path):
        self.name = spec.name
        if spec.isolation == "process":
            self.slave = IsolatedSlave(spec.path, spec.name, workdir / spec.name, spec.timeout,
                                       f"{spec.name} FMU {Path(spec.path).stem!r}")
        else:
            self.slave = open_slave(spec.path, spec.name, workdir / spec.name)

    def vr(self, name: str) -> int:
        return self.slave.ref(name)

    def last_message(self) -> str:
        return self.slave.last_message()


class Master:
    """Fixed-step co-simulation of connected FMUs.

    Parameters
    ----------
    fmus : list of FMUSpec
        In stepping order (Gauss-Seidel order).
    connections : list of Connection
    step_size : float
        Communication step ``h``.
    mode : str
        ``gauss-seidel`` or ``jacobi``.
    logging_on : bool
        Instantiate with ``loggingOn`` (warnings and infos reach the log too).
    """

    def __init__(self, fmus, connections, step_size: float, mode: str = "gauss-seidel",
                 logging_on: bool = False):
        if mode not in MODES:
            raise ValueError(f"mode = {mode!r}; allowed: {', '.join(MODES)}")
        if not step_size > 0:
            raise ValueError(f"step_size = {step_size!r}; allowed: > 0")
        for f in fmus:
            if f.isolation not in ISOLATION:
                raise ValueError(f"FMU {f.name!r}: isolation = {f.isolation!r}; allowed: {', '.join(ISOLATION)}")
            if isinstance(f.substeps, bool) or not isinstance(f.substeps, int) or f.substeps < 1:
                raise ValueError(f"FMU {f.name!r}: substeps = {f.substeps!r}; allowed: a whole number >= 1")
        names = [f.name for f in fmus]
        if len(set(names)) != len(names):
            raise ValueError(f"FMU instance names must be unique: {names}")
        for c in connections:
            for fmu in (c.src_fmu, c.dst_fmu):
                if fmu not in names:
                    raise ValueError(f"connection {c}: no FMU named {fmu!r}")
        self.fmus, self.connections = list(fmus), list(connections)
        self.step_size, self.mode, self.logging_on = float(step_size), mode, logging_on
        self.warnings: list[str] = []
        #: seconds spent in the stepping loop of the last run (no set-up, no tear-down)
        self.loop_seconds = 0.0

    # ------------------------------------------------------------------ calls
    def _call(self, inst: _Instance, what: str, t: float, fn, *args, detail: str = ""):
        """``fn(*args)``; a failure is a :class:`MasterError` naming the FMI function (``what`` is its
        generic name, ``DoStep``; the slave names the version's function; ``detail`` follows the name of a
        function that returned a bad status), ``t`` and the FMU's message."""
        try:
            return fn(*args)
        except ChildFailure as exc:   # the isolated FMU's process ended: its one line says it all
            raise MasterError(str(exc), fatal=True) from None
        except FMICallException as exc:
            t = getattr(exc, "time", t)   # a deferred call of an isolated FMU fails later, at its own time
            status = getattr(exc, "status", None)
            label = _STATUS[status] if isinstance(status, int) and 0 <= status < len(_STATUS) else str(status)
            raise MasterError(f"FMU {inst.name!r}: {exc.function}{detail} at t = {t:g} returned {label}: "
                              f"{inst.last_message()}") from None
        except StepEnded as exc:
            t = getattr(exc, "time", t)
            raise MasterError(f"FMU {inst.name!r}: {exc.function} at t = {t:g} {exc}: "
                              f"{inst.last_message()}") from None
        except Exception as exc:  # instantiate raises a plain Exception
            # an isolated FMU's call names its FMI function and time itself (a deferred call fails later)
            function, t = getattr(exc, "call", None) or inst.slave.function(what), getattr(exc, "time", t)
            raise MasterError(f"FMU {inst.name!r}: {function} at t = {t:g} failed "
                              f"({exc}): {inst.last_message()}") from None

    # -------------------------------------------------------------------- run
    def run(self, steps: int, inputs: dict | None = None, record: str | None = None,
            start_time: float = 0.0, progress=None, recorder=None) -> ResultTable:
        """Run ``steps`` communication steps.

        Parameters
        ----------
        steps : int
        inputs : dict, optional
            ``{(fmu, var): array of length steps}``: external inputs set before
            each step (e.g. the reference ``r[i]`` of the controller).
        record : str, optional
            Instance whose variables are recorded, one row per step: its inputs
            as set for the step and its outputs after its ``doStep`` (for the
            controller: ``r(t)``, ``y(t)``, ``u(t)`` and the diagnostics).
            Default: the first FMU.
        start_time : float
        progress : callable, optional
            ``progress(done, steps)``, called about a hundred times.
        recorder : MemoryRecorder or CSVRecorder, optional
            Where the rows go (:mod:`scenarios.cosim.recorder`); default in memory.  A
            :class:`~scenarios.cosim.recorder.CSVRecorder` streams them to disk, so
            memory stays flat with ``steps``.

        Returns
        -------
        ResultTable
            ``time`` then the recorded variables named as in the FMU (the
            recorder's table: a :class:`~scenarios.cosim.loop.CSVTable` for a CSV
            recorder).

        Raises
        ------
        MasterError
            On any FMI call that fails; ``partial`` holds the rows so far (the
            recorder's table, finished).  Any other exception aborts the
            recorder (a CSV recorder leaves its target as it was).
        """
        if not isinstance(steps, int) or isinstance(steps, bool) or steps < 0:
            raise ValueError(f"steps = {steps!r}; allowed: a whole number >= 0")
        inputs = inputs or {}
        h = self.step_size
        insts: dict[str, _Instance] = {}
        rec_name = record or self.fmus[0].name
        recorder = MemoryRecorder() if recorder is None else recorder
        started = False
        table = failure = None
        workdir = Path(tempfile.mkdtemp(prefix="hyperstable_master_"))
        try:
            for spec in self.fmus:
                inst = _Instance(spec, workdir)
                insts[spec.name] = inst
                self._setup(inst, spec, start_time)
            rec = insts[rec_name]
            # the recorded scalars (an FMI 3.0 array as its elements u[1], u[2], ...)
            rec_in = [n for n, typ in rec.slave.scalars("input") if typ == "Real"]
            outs = rec.slave.scalars("output")
            rec_out = [n for n, _ in outs]
            recorder.start(rec_in + rec_out)
            started = True
            rin_vr = [rec.vr(n) for n in rec_in]
            out_real = [rec.vr(n) for n, typ in outs if typ == "Real"]
            out_bool = [rec.vr(n) for n, typ in outs if typ == "Boolean"]
            bool_pos = [i for i, (_, typ) in enumerate(outs) if typ == "Boolean"]
            # the integer outputs (the controller's mode and delay; enumerations; FMI 3.0's Int8 .. UInt64)
            out_int = [rec.vr(n) for n, typ in outs if typ in INT_TYPES]
            int_pos = [i for i, (_, typ) in enumerate(outs) if typ in INT_TYPES]
            real_pos = [i for i, (_, typ) in enumerate(outs) if typ == "Real"]
            # connections grouped by destination, then by source (one getReal per source)
            links = {name: {} for name in insts}
            for c in self.connections:
                src = insts[c.src_fmu]
                svrs, dvrs = links[c.dst_fmu].setdefault(src.name, (src, [], []))[1:]
                svrs.append(src.vr(c.src_var))
                dvrs.append(insts[c.dst_fmu].vr(c.dst_var))
            links = {name: list(groups.values()) for name, groups in links.items()}
            ext = {name: [] for name in insts}
            for (fmu, var), values in inputs.items():
                if fmu not in insts:
                    raise ValueError(f"input for unknown FMU {fmu!r}")
                values = np.asarray(values, dtype=float)
                if len(values) < steps:
                    raise ValueError(f"input {fmu}.{var} has {len(values)} values for {steps} steps")
                ext[fmu].append((insts[fmu].vr(var), values))
            order = [insts[s.name] for s in self.fmus]
            # {instance: (m, hs)}: m calls doStep(t + j hs, hs), j = 0 .. m - 1, per step
            stepping = {s.name: (s.substeps, h / s.substeps) for s in self.fmus}
            every = max(1, steps // 100)
            loop_start = time.perf_counter()
            for k in range(steps):
                t = start_time + k * h
                cache = {}
                if self.mode == "jacobi":   # every input from the outputs at the step's start
                    for inst in order:
                        for src, svrs, _dvrs in links[inst.name]:
                            key = (src.name, tuple(svrs))
                            if key not in cache:
                                cache[key] = self._call(src, "GetReal", t, src.slave.get_real, svrs)
                row_in = None
                for inst in order:
                    vrs, vals = [], []
                    for src, svrs, dvrs in links[inst.name]:
                        if self.mode == "jacobi":
                            got = cache[(src.name, tuple(svrs))]
                        else:
                            got = self._call(src, "GetReal", t, src.slave.get_real, svrs)
                        vrs += dvrs
                        vals += got
                    for dvr, series in ext[inst.name]:
                        vrs.append(dvr)
                        vals.append(float(series[k]))
                    if vrs:
                        self._call(inst, "SetReal", t, inst.slave.set_real, vrs, vals)
                    if inst is rec:   # the recorded inputs are those just set (else ask the FMU)
                        given = dict(zip(vrs, vals))
                        row_in = [given[v] for v in rin_vr] if all(v in given for v in rin_vr) else \
                            self._call(inst, "GetReal", t, inst.slave.get_real, rin_vr)
                    m, hs = stepping[inst.name]
                    if m == 1:
                        self._call(inst, "DoStep", t, inst.slave.do_step, t, h)
                    else:   # the inputs just set are held over the m sub-steps
                        for j in range(m):
                            tj = t + j * hs
                            self._call(inst, "DoStep", tj, inst.slave.do_step, tj, hs)
                    if inst is rec:
                        out = [0.0] * len(rec_out)
                        if out_real:
                            for i, v in zip(real_pos, self._call(inst, "GetReal", t, inst.slave.get_real, out_real)):
                                out[i] = v
                        if out_bool:
                            for i, v in zip(bool_pos, self._call(inst, "GetBoolean", t,
                                                                 inst.slave.get_boolean, out_bool)):
                                out[i] = float(v)
                        if out_int:
                            for i, v in zip(int_pos, self._call(inst, "GetInteger", t,
                                                                inst.slave.get_integer, out_int)):
                                out[i] = v
                        recorder.record([t, *row_in, *out])
                if progress is not None and ((k + 1) % every == 0 or k + 1 == steps):
                    progress(k + 1, steps)
            end = start_time + steps * h
            for inst in order:   # the last step's deferred calls of an isolated FMU, reported as theirs
                if hasattr(inst.slave, "flush"):
                    self._call(inst, "DoStep", end, inst.slave.flush)
            self.loop_seconds = time.perf_counter() - loop_start
            table = recorder.finish()   # the rows are on disk before any teardown call
            for inst in order:
                self._call(inst, "Terminate", end, inst.slave.terminate)
        except MasterError as exc:
            if table is None:
                if not started:
                    recorder.start([])
                exc.partial = recorder.finish()
            else:
                exc.partial, exc.fatal, exc.complete = table, True, True
            raise
        except BaseException:
            if table is None:
                recorder.abort()
            raise
        finally:
            failure = self._free(insts.values())
            insts.clear()
            shutil.rmtree(workdir, ignore_errors=True)
        if failure is not None:   # an isolated FMU failed in freeing after a complete run
            raise MasterError(failure, partial=table, fatal=True, complete=True)
        return table

    def _setup(self, inst: _Instance, spec: FMUSpec, start_time: float) -> None:
        """Instantiate, set up and initialise one FMU; a failure here is fatal to the run."""
        try:
            self._call(inst, "Instantiate", start_time, inst.slave.instantiate, self.logging_on)
            self._call(inst, "EnterInitializationMode", start_time, inst.slave.enter_initialization, start_time)
            if spec.parameters:
                self._call(inst, "SetStart", start_time, inst.slave.set_start, spec.parameters,
                           detail=f"({', '.join(spec.parameters)})")
            self._call(inst, "ExitInitializationMode", start_time, inst.slave.exit_initialization)
        except MasterError as exc:
            exc.fatal = True
            raise

    def _free(self, insts) -> str | None:
        """Free every instance (and unload its library); the first failure of an isolated one, if any.

        An in-process FMU's ``FreeInstance`` returns nothing to check; an
        isolated FMU's process may crash or hang in it, which is reported (it
        must not mask an earlier error, so the caller raises it only after a
        run that went well otherwise).
        """
        failure = None
        for inst in insts:
            try:
                self.warnings += inst.slave.warnings()
                inst.slave.free()                   # the instance if any, then the library
            except ChildFailure as exc:
                failure = failure or str(exc)
            except Exception:  # noqa: BLE001 - freeing must not mask the first error
                pass
        return failure
