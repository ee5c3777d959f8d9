"""A co-simulation master on fmpy's ``FMU2Slave``.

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
(a plant FMU with a continuous-time model inside, see :mod:`scenarios.user_plant`):
its inputs are set once before the ``m`` steps and held over them (the
controller samples and holds), its outputs are read after the last one.

Every FMI call's status is checked; a status worse than warning stops the run
with :class:`MasterError` naming the FMU, the call, the time and the FMU's own
last log message.  Instances are always terminated and freed, and extracted
folders removed.  The recorder's rows are published before the instances are
terminated and freed, so that a failing teardown leaves the complete result
(``MasterError.complete``).

An FMU with ``isolation = "process"`` runs in a child process of its own
(:mod:`scenarios.isolation`), each call within ``timeout`` seconds: a crash,
an exit or a time-out there is a :class:`MasterError` whose message is the
one line of :class:`~scenarios.isolation.ChildFailure`, and the master lives on.
"""
from __future__ import annotations

import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

from .isolation import ChildFailure, IsolatedSlave
from .loop import ResultTable
from .recorder import MemoryRecorder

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
        (``fmi2Terminate``, ``fmi2FreeInstance``), after they were published.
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
        Enumeration, Boolean or String variables).
    substeps : int
        ``m >= 1``: ``fmi2DoStep`` calls of ``h / m`` per communication step ``h``.
    isolation : str
        ``none`` (in the master's process) or ``process`` (a child process of
        its own, :mod:`scenarios.isolation`).
    timeout : float
        With ``isolation = "process"``: seconds one FMI call may take.
    """

    name: str
    path: Path
    parameters: dict = field(default_factory=dict)
    substeps: int = 1
    isolation: str = "none"
    timeout: float = 60.0


@dataclass(frozen=True)
class Connection:
    """``src_fmu.src_var -> dst_fmu.dst_var`` (Real variables)."""

    src_fmu: str
    src_var: str
    dst_fmu: str
    dst_var: str


class _Instance:
    def __init__(self, spec: FMUSpec, workdir: Path):
        self.name = spec.name
        self.md = read_model_description(str(spec.path))
        self.dir = extract(str(spec.path), unzipdir=str(workdir / spec.name))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.log: list[tuple[int, str]] = []

        def logger(env, instance, status, category, message):
            self.log.append((status, message.decode("utf-8", "replace") if message else ""))
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        self.callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self.callbacks.freeMemory = defaultCallbacks.freeMemory
        kwargs = dict(guid=self.md.guid, unzipDirectory=self.dir,
                      modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=spec.name)
        if spec.isolation == "process":
            self.slave = IsolatedSlave("fmi2", kwargs, spec.timeout, f"{spec.name} FMU {Path(spec.path).stem!r}")
        else:
            self.slave = FMU2Slave(**kwargs)
        self.instantiated = False

    def vr(self, name: str) -> int:
        if name not in self.vars:
            raise ValueError(f"{self.name}: no variable {name!r}; it has "
                             f"{', '.join(list(self.vars)[:12])}, ...")
        return self.vars[name].valueReference

    def last_message(self) -> str:
        return self.log[-1][1] if self.log else "(no log message)"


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
    def _call(self, inst: _Instance, what: str, t: float, fn, *args):
        try:
            return fn(*args)
        except ChildFailure as exc:   # the isolated FMU's process ended: its one line says it all
            raise MasterError(str(exc), fatal=True) from None
        except FMICallException as exc:
            # a deferred call of an isolated FMU fails later, under its own name and time
            what, t = getattr(exc, "call", what), getattr(exc, "time", t)
            status = getattr(exc, "status", None)
            label = _STATUS[status] if isinstance(status, int) and 0 <= status < len(_STATUS) else str(status)
            raise MasterError(f"FMU {inst.name!r}: {what} at t = {t:g} returned {label}: "
                              f"{inst.last_message()}") from None
        except Exception as exc:  # instantiate raises a plain Exception
            what, t = getattr(exc, "call", what), getattr(exc, "time", t)
            raise MasterError(f"FMU {inst.name!r}: {what} at t = {t:g} failed ({exc}): "
                              f"{inst.last_message()}") from None

    def _set(self, inst: _Instance, t: float, values: dict) -> None:
        by_type: dict[str, tuple[list, list]] = {}
        for name, value in values.items():
            v = inst.vars.get(name)
            if v is None:
                raise MasterError(f"FMU {inst.name!r}: no variable {name!r} to set")
            vrs, vals = by_type.setdefault(v.type, ([], []))
            vrs.append(v.valueReference)
            vals.append(value)
        for typ, (vrs, vals) in by_type.items():
            fn = {"Real": inst.slave.setReal, "Integer": inst.slave.setInteger,
                  "Enumeration": inst.slave.setInteger, "Boolean": inst.slave.setBoolean,
                  "String": inst.slave.setString}.get(typ)
            if fn is None:
                raise MasterError(f"FMU {inst.name!r}: cannot set variables of type {typ}")
            conv = {"Real": float, "Integer": int, "Enumeration": int, "Boolean": bool,
                    "String": str}[typ]
            self._call(inst, f"fmi2Set{typ}({', '.join(k for k in values)})", t, fn, vrs,
                       [conv(x) for x in vals])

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
            Where the rows go (:mod:`scenarios.recorder`); default in memory.  A
            :class:`~scenarios.recorder.CSVRecorder` streams them to disk, so
            memory stays flat with ``steps``.

        Returns
        -------
        ResultTable
            ``time`` then the recorded variables named as in the FMU (the
            recorder's table: a :class:`~scenarios.loop.CSVTable` for a CSV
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
            rec_in = [n for n, v in rec.vars.items() if v.causality == "input" and v.type == "Real"]
            rec_out = [n for n, v in rec.vars.items() if v.causality == "output"]
            recorder.start(rec_in + rec_out)
            started = True
            rin_vr = [rec.vr(n) for n in rec_in]
            out_real = [rec.vr(n) for n in rec_out if rec.vars[n].type == "Real"]
            out_bool = [rec.vr(n) for n in rec_out if rec.vars[n].type == "Boolean"]
            bool_pos = [i for i, n in enumerate(rec_out) if rec.vars[n].type == "Boolean"]
            real_pos = [i for i, n in enumerate(rec_out) if rec.vars[n].type == "Real"]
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
            # {instance: (m, hs)}: m calls fmi2DoStep(t + j hs, hs), j = 0 .. m - 1, per step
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
                                cache[key] = self._call(src, "fmi2GetReal", t, src.slave.getReal, svrs)
                row_in = None
                for inst in order:
                    vrs, vals = [], []
                    for src, svrs, dvrs in links[inst.name]:
                        if self.mode == "jacobi":
                            got = cache[(src.name, tuple(svrs))]
                        else:
                            got = self._call(src, "fmi2GetReal", t, src.slave.getReal, svrs)
                        vrs += dvrs
                        vals += got
                    for dvr, series in ext[inst.name]:
                        vrs.append(dvr)
                        vals.append(float(series[k]))
                    if vrs:
                        self._call(inst, "fmi2SetReal", t, inst.slave.setReal, vrs, vals)
                    if inst is rec:   # the recorded inputs are those just set (else ask the FMU)
                        given = dict(zip(vrs, vals))
                        row_in = [given[v] for v in rin_vr] if all(v in given for v in rin_vr) else \
                            self._call(inst, "fmi2GetReal", t, inst.slave.getReal, rin_vr)
                    m, hs = stepping[inst.name]
                    if m == 1:
                        self._call(inst, "fmi2DoStep", t, inst.slave.doStep, t, h)
                    else:   # the inputs just set are held over the m sub-steps
                        for j in range(m):
                            tj = t + j * hs
                            self._call(inst, "fmi2DoStep", tj, inst.slave.doStep, tj, hs)
                    if inst is rec:
                        out = [0.0] * len(rec_out)
                        if out_real:
                            for i, v in zip(real_pos, self._call(inst, "fmi2GetReal", t, inst.slave.getReal, out_real)):
                                out[i] = v
                        if out_bool:
                            for i, v in zip(bool_pos, self._call(inst, "fmi2GetBoolean", t,
                                                                 inst.slave.getBoolean, out_bool)):
                                out[i] = float(v)
                        recorder.record([t, *row_in, *out])
                if progress is not None and ((k + 1) % every == 0 or k + 1 == steps):
                    progress(k + 1, steps)
            end = start_time + steps * h
            for inst in order:   # the last step's deferred calls of an isolated FMU, reported as theirs
                if hasattr(inst.slave, "flush"):
                    self._call(inst, "fmi2DoStep", end, inst.slave.flush)
            self.loop_seconds = time.perf_counter() - loop_start
            table = recorder.finish()   # the rows are on disk before any teardown call
            for inst in order:
                self._call(inst, "fmi2Terminate", end, inst.slave.terminate)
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
        if failure is not None:   # an isolated FMU failed in fmi2FreeInstance after a complete run
            raise MasterError(failure, partial=table, fatal=True, complete=True)
        return table

    def _setup(self, inst: _Instance, spec: FMUSpec, start_time: float) -> None:
        """Instantiate, set up and initialise one FMU; a failure here is fatal to the run."""
        try:
            self._call(inst, "fmi2Instantiate", start_time, inst.slave.instantiate,
                       False, inst.callbacks, self.logging_on)
            inst.instantiated = True
            self._call(inst, "fmi2SetupExperiment", start_time, inst.slave.setupExperiment, None, start_time)
            self._call(inst, "fmi2EnterInitializationMode", start_time, inst.slave.enterInitializationMode)
            if spec.parameters:
                self._set(inst, start_time, spec.parameters)
            self._call(inst, "fmi2ExitInitializationMode", start_time, inst.slave.exitInitializationMode)
        except MasterError as exc:
            exc.fatal = True
            raise

    def _free(self, insts) -> str | None:
        """Free every instance (and unload its library); the first failure of an isolated one, if any.

        An in-process FMU's ``fmi2FreeInstance`` returns nothing to check; an
        isolated FMU's process may crash or hang in it, which is reported (it
        must not mask an earlier error, so the caller raises it only after a
        run that went well otherwise).
        """
        failure = None
        for inst in insts:
            self.warnings += [m for s, m in inst.log if s == 1]
            try:
                if inst.instantiated:
                    inst.slave.freeInstance()      # frees the instance, then unloads the library
                else:
                    inst.slave.freeLibrary()
            except ChildFailure as exc:
                failure = failure or str(exc)
            except Exception:  # noqa: BLE001 - freeing must not mask the first error
                pass
        return failure
