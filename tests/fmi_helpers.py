"""A small fmpy driver for the FMU tests: one instance, its log and name lookups.

:class:`Instance` is the one driver; the fault suite and the native FMU tests subclass
it for their own helpers (state bytes, stepping with r and y, ...).
"""
from __future__ import annotations

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

__all__ = ["Instance", "FMICallException"]


class Instance:
    """One FMU instance in fmpy with its log (``(status, category, message)`` tuples).

    ``guid`` replaces the model description's (to test a wrong one); with
    ``instantiate=False`` the caller calls ``self.s.instantiate`` itself.
    """

    def __init__(self, path, name="inst", logging_on=True, unzipdir=None, guid=None, instantiate=True):
        self.md = read_model_description(str(path))
        self.dir = extract(str(path), unzipdir=unzipdir)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.var = {v.name: v for v in self.md.modelVariables}
        self.log = []

        def logger(env, inst, status, category, message):
            self.log.append((status, (category or b"").decode(), (message or b"").decode()))
        self.cb = fmi2CallbackFunctions()
        self.cb.logger = fmi2CallbackLoggerTYPE(logger)
        self.cb.allocateMemory = defaultCallbacks.allocateMemory
        self.cb.freeMemory = defaultCallbacks.freeMemory
        self.s = FMU2Slave(guid=self.md.guid if guid is None else guid, unzipDirectory=self.dir,
                           modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        if instantiate:
            self.s.instantiate(callbacks=self.cb, loggingOn=logging_on)

    def call(self, fn, *args) -> int:
        """``self.s.<fn>(*args)``, the fmi2Status instead of an exception."""
        try:
            getattr(self.s, fn)(*args)
            return 0
        except FMICallException as exc:
            return exc.status

    def init(self, params=None, start=0.0):
        self.s.setupExperiment(startTime=start)
        self.s.enterInitializationMode()
        for k, v in (params or {}).items():
            self.set(k, v)
        self.s.exitInitializationMode()
        return self

    def set(self, name, value):
        typ = self.var[name].type
        fn = {"Real": self.s.setReal, "Integer": self.s.setInteger, "Boolean": self.s.setBoolean}[typ]
        fn([self.vr[name]], [value])

    def set_many(self, names, values):
        self.s.setReal([self.vr[n] for n in names], [float(v) for v in values])

    def get(self, *names):
        return self.s.getReal([self.vr[n] for n in names])

    def messages(self, status=None) -> list:
        """The logged messages (of ``status`` only, when given)."""
        return [m for st, _, m in self.log if status is None or st == status]

    def state_bytes(self) -> bytes:
        """The instance's serialised FMU state."""
        st = self.s.getFMUstate()
        raw = bytes(self.s.serializeFMUstate(st))
        self.s.freeFMUstate(st)
        return raw

    def close(self):
        try:
            self.s.terminate()
        finally:
            self.s.freeInstance()
