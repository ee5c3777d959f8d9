"""One method set for an FMI 2.0 or FMI 3.0 co-simulation FMU, so that the master steps both alike.

:func:`open_slave` reads the model description, extracts the FMU and returns
a :class:`Slave2` (fmpy's ``FMU2Slave``) or a :class:`Slave3` (fmpy's
``FMU3Slave``).  Both have the same methods, each one FMI call or a fixed
short sequence of them:

``instantiate(logging_on)``, ``enter_initialization(start_time)``,
``set_start(values)``, ``exit_initialization()``
    set-up (FMI 2.0 ``fmi2SetupExperiment`` + ``fmi2EnterInitializationMode``;
    FMI 3.0 ``fmi3EnterInitializationMode(startTime)``);
``ref(name)``, ``scalars(causality)``
    the scalar a scenario or a connection names (an FMI 3.0 array element
    ``u[2]``, see :mod:`scenarios.cosim.variables`) as an ``int`` the getters and
    setters take: the value reference in FMI 2.0, an index of the slave's
    element table in FMI 3.0;
``get_real(refs)``, ``set_real(refs, values)``, ``get_boolean(refs)``, ``get_integer(refs)``,
``do_step(t, h)``
    the stepping calls (Booleans and integers read as floats);
``terminate()``, ``free()``, ``last_message()``, ``warnings()``
    tear-down and the FMU's log.

A call whose status is worse than warning raises fmpy's ``FMICallException``
(its ``function`` names the FMI function, its ``status`` the status); an FMI
3.0 ``fmi3DoStep`` that returns OK but asks to end the simulation
(``terminateSimulation``) or returned early raises :class:`StepEnded`.  All
arguments and results are plain lists, numbers and strings, so the same
methods can be forwarded to a slave in another process.

FMI 3.0 arrays: ``fmi3SetFloat64`` sets whole variables, so the slave keeps
the current value of every array input it has set (read once from the FMU)
and writes the whole array when some of its elements change; a getter reads
each array once per call and picks the elements asked for.
"""
from __future__ import annotations

from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi3 import FMU3Slave

from .variables import element_names, flatten, is_fmi3, resolve, shape, size

__all__ = ["open_slave", "Slave2", "Slave3", "StepEnded"]


class StepEnded(RuntimeError):
    """An ``fmi3DoStep`` that returned OK but did not complete the step as asked.

    Attributes
    ----------
    function : str
        ``fmi3DoStep``.
    """

    def __init__(self, message: str, function: str = "fmi3DoStep"):
        super().__init__(message)
        self.function = function


def open_slave(path, name: str, unzipdir):
    """The slave of the FMU at ``path``: :class:`Slave3` for FMI 3.0, else :class:`Slave2`.

    Parameters
    ----------
    path : path
        The ``.fmu`` file.
    name : str
        Instance name.
    unzipdir : path
        Folder to extract it into (the caller removes it).
    """
    md = read_model_description(str(path))
    return (Slave3 if is_fmi3(md) else Slave2)(md, path, name, unzipdir)


class _Slave:
    """What both versions share: the model description, the log, names to references."""

    #: the FMI function behind each generic call name (for messages)
    FUNCTIONS: dict = {}

    def __init__(self, md, path, name: str, unzipdir):
        self.name, self.md = name, md
        self.dir = extract(str(path), unzipdir=str(Path(unzipdir)))
        self.vars = {v.name: v for v in md.modelVariables}
        self.log: list[tuple[int, str]] = []
        self.instantiated = False

    def _logged(self, status, message) -> None:
        self.log.append((int(status), message.decode("utf-8", "replace") if message else ""))

    def function(self, what: str) -> str:
        """The FMI function of a generic call (``DoStep`` -> ``fmi3DoStep``); ``SetStart`` is several."""
        return "setting start values" if what == "SetStart" else self.FUNCTIONS.get(what, f"{self.PREFIX}{what}")

    def last_message(self) -> str:
        return self.log[-1][1] if self.log else "(no log message)"

    def warnings(self) -> list:
        return [m for s, m in self.log if s == 1]

    def free(self) -> None:
        """Free the instance (if any) and unload the library."""
        if self.instantiated:
            self.fmu.freeInstance()      # frees the instance, then unloads the library
        else:
            self.fmu.freeLibrary()
        self.instantiated = False

    def terminate(self):
        return self.fmu.terminate()

    def exit_initialization(self):
        return self.fmu.exitInitializationMode()

    def _unknown(self, name: str) -> ValueError:
        return ValueError(f"{self.name}: no variable {name!r}; it has {', '.join(list(self.vars)[:12])}, ...")


class Slave2(_Slave):
    """An FMI 2.0 co-simulation FMU: the getters, setters and ``do_step`` are fmpy's own (no layer)."""

    PREFIX = "fmi2"
    FUNCTIONS = {"GetReal": "fmi2GetReal", "SetReal": "fmi2SetReal", "GetBoolean": "fmi2GetBoolean",
                 "GetInteger": "fmi2GetInteger"}

    def __init__(self, md, path, name: str, unzipdir):
        super().__init__(md, path, name, unzipdir)
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(
            lambda env, instance, status, category, message: self._logged(status, message))
        self.callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self.callbacks.freeMemory = defaultCallbacks.freeMemory
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.dir,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        # value references are the refs: the stepping calls go straight to fmpy
        self.get_real, self.set_real = self.fmu.getReal, self.fmu.setReal
        self.do_step = self.fmu.doStep

    def get_boolean(self, refs) -> list:
        return [float(b) for b in self.fmu.getBoolean(refs)]

    def get_integer(self, refs) -> list:
        return [float(i) for i in self.fmu.getInteger(refs)]

    def ref(self, name: str) -> int:
        if name not in self.vars:
            raise self._unknown(name)
        return self.vars[name].valueReference

    def scalars(self, causality: str) -> list:
        """``(name, type)`` of the variables of ``causality``, in model-description order."""
        return [(v.name, v.type) for v in self.md.modelVariables if v.causality == causality]

    def instantiate(self, logging_on: bool = False) -> None:
        self.fmu.instantiate(False, self.callbacks, logging_on)
        self.instantiated = True

    def enter_initialization(self, start_time: float) -> None:
        self.fmu.setupExperiment(None, start_time)
        self.fmu.enterInitializationMode()

    def set_start(self, values: dict) -> None:
        """Set ``{name: value}`` (any type), one call per type."""
        setters = {"Real": (self.fmu.setReal, float), "Integer": (self.fmu.setInteger, int),
                   "Enumeration": (self.fmu.setInteger, int), "Boolean": (self.fmu.setBoolean, bool),
                   "String": (self.fmu.setString, str)}
        by_type: dict = {}
        for name, value in values.items():
            v = self.vars.get(name)
            if v is None:
                raise ValueError(f"no variable {name!r} to set")
            if v.type not in setters:
                raise ValueError(f"cannot set {name!r} of type {v.type}")
            vrs, vals = by_type.setdefault(v.type, ([], []))
            vrs.append(v.valueReference)
            vals.append(setters[v.type][1](value))
        for typ, (vrs, vals) in by_type.items():
            setters[typ][0](vrs, vals)


#: fmpy's FMU3Slave getter/setter suffix and Python type per FMI 3.0 type (Enumeration is an Int64)
_FMI3 = {"Float64": ("Float64", float), "Float32": ("Float32", float), "Boolean": ("Boolean", bool),
         "String": ("String", str), "Enumeration": ("Int64", int),
         **{t: (t, int) for t in ("Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64")}}


class Slave3(_Slave):
    """An FMI 3.0 co-simulation FMU (fmpy's ``FMU3Slave``), array elements as scalars.

    ``refs`` index :attr:`elements`, ``(variable, flat index)`` per scalar the
    master asked for by name.  A getter or setter call groups its refs by
    variable (:meth:`_plan`, cached per list of refs).
    """

    PREFIX = "fmi3"
    FUNCTIONS = {"Instantiate": "fmi3InstantiateCoSimulation", "GetReal": "fmi3GetFloat64",
                 "SetReal": "fmi3SetFloat64", "GetBoolean": "fmi3GetBoolean", "GetInteger": "fmi3GetInt32"}

    def __init__(self, md, path, name: str, unzipdir):
        super().__init__(md, path, name, unzipdir)
        self.fmu = FMU3Slave(guid=md.guid, unzipDirectory=self.dir,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.elements: list = []          # ref -> (variable, flat index)
        self._refs: dict = {}             # (name of variable, flat index) -> ref
        self._plans: dict = {}
        self._values: dict = {}           # value reference -> the whole input array as last set (read from
                                          # the FMU, start values included, before the first set_real)

    # -------------------------------------------------------------- names
    def ref(self, name: str) -> int:
        got = resolve(self.vars, name)
        if got is None:
            raise self._unknown(name)
        v, index = got
        if index is None:
            if shape(v):
                raise ValueError(f"{self.name}: {name!r} is an array of {size(v)} elements; "
                                 f"name one of them ({name}[1], ...)")
            index = 0
        key = (v.name, index)
        if key not in self._refs:
            self._refs[key] = len(self.elements)
            self.elements.append((v, index))
        return self._refs[key]

    def scalars(self, causality: str) -> list:
        """``(name, type)`` of every scalar (array elements expanded) of ``causality``; Float64 is Real."""
        return [(n, "Real" if v.type == "Float64" else v.type) for v in self.md.modelVariables
                if v.causality == causality for n in element_names(v)]

    # ---------------------------------------------------------- set-up
    def instantiate(self, logging_on: bool = False) -> None:
        self.fmu.instantiate(visible=False, loggingOn=logging_on, eventModeUsed=False, earlyReturnAllowed=False,
                             logMessage=lambda env, status, category, message: self._logged(status, message))
        self.instantiated = True

    def enter_initialization(self, start_time: float) -> None:
        self.fmu.enterInitializationMode(startTime=start_time)

    def set_start(self, values: dict) -> None:
        """Set ``{name: value}``: a whole variable (an array takes its elements row-major, nested
        lists flattened) or one element (the array's other elements are read first)."""
        whole: dict = {}
        for name, value in values.items():
            got = resolve(self.vars, name)
            if got is None:
                raise ValueError(f"no variable {name!r} to set")
            v, index = got
            if v.type not in _FMI3:
                raise ValueError(f"cannot set {name!r} of type {v.type}")
            conv = _FMI3[v.type][1]
            if index is None:
                whole[v.valueReference] = (v, [conv(x) for x in flatten(value)])
            else:
                current = whole.get(v.valueReference, (v, None))[1] or self._read(v)
                current[index] = conv(value)
                whole[v.valueReference] = (v, current)
        for v, vals in whole.values():
            getattr(self.fmu, "set" + _FMI3[v.type][0])([v.valueReference], vals)

    def _read(self, v) -> list:
        return list(getattr(self.fmu, "get" + _FMI3[v.type][0])([v.valueReference], nValues=size(v)))

    # ---------------------------------------------------------- stepping
    def _plan(self, refs) -> tuple:
        """``(vrs, variables, offsets, n)`` for a call on ``refs``: the variables once each, in order of
        first appearance, and per ref its position in their concatenated values."""
        key = tuple(refs)
        plan = self._plans.get(key)
        if plan is None:
            vrs, variables, base, offsets, n = [], [], {}, [], 0
            for r in refs:
                v, index = self.elements[r]
                if v.valueReference not in base:
                    base[v.valueReference] = n
                    vrs.append(v.valueReference)
                    variables.append(v)
                    n += size(v)
                offsets.append(base[v.valueReference] + index)
            plan = self._plans[key] = (vrs, variables, offsets, n)
        return plan

    def get_real(self, refs) -> list:
        vrs, _, offsets, n = self._plan(refs)
        values = self.fmu.getFloat64(vrs, nValues=n)
        return [values[i] for i in offsets]

    def get_boolean(self, refs) -> list:
        vrs, _, offsets, n = self._plan(refs)
        values = self.fmu.getBoolean(vrs, nValues=n)
        return [float(values[i]) for i in offsets]

    def get_integer(self, refs) -> list:
        """The integer scalars ``refs`` (any of FMI 3.0's integer types, one call per variable)."""
        _, variables, offsets, _ = self._plan(refs)
        values = [x for v in variables for x in self._read(v)]
        return [float(values[i]) for i in offsets]

    def set_real(self, refs, values) -> None:
        vrs, variables, offsets, n = self._plan(refs)
        flat = []
        for v in variables:   # the arrays as last set; elements not given here keep their values
            if v.valueReference not in self._values:
                self._values[v.valueReference] = self._read(v) if shape(v) else [0.0]
            flat += self._values[v.valueReference]
        for i, x in zip(offsets, values):
            flat[i] = x
        self.fmu.setFloat64(vrs, flat)
        at = 0
        for v in variables:   # remember them only once the FMU accepted them
            self._values[v.valueReference] = flat[at:at + size(v)]
            at += size(v)

    def do_step(self, t: float, h: float) -> None:
        """``fmi3DoStep(t, h)``; :class:`StepEnded` if the FMU asks to end or returned early."""
        _event, terminate, early, last = self.fmu.doStep(t, h)
        if terminate:
            raise StepEnded(f"asked to end the simulation (terminateSimulation, last successful time {last:g})")
        if early:
            raise StepEnded(f"returned early at {last:g} (earlyReturn, which was not allowed)")
