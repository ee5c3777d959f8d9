"""A small fmpy driver for the FMU tests: one instance, its log and name lookups."""
from __future__ import annotations

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

__all__ = ["Instance", "FMICallException"]


class Instance:
    def __init__(self, path, name="inst", logging_on=True, unzipdir=None):
        self.md = read_model_description(str(path))
        self.dir = extract(str(path), unzipdir=unzipdir)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log = []

        def logger(env, inst, status, category, message):
            self.log.append((status, (category or b"").decode(), (message or b"").decode()))
        self.cb = fmi2CallbackFunctions()
        self.cb.logger = fmi2CallbackLoggerTYPE(logger)
        self.cb.allocateMemory = defaultCallbacks.allocateMemory
        self.cb.freeMemory = defaultCallbacks.freeMemory
        self.s = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                           modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.s.instantiate(callbacks=self.cb, loggingOn=logging_on)

    def init(self, params=None, start=0.0):
        self.s.setupExperiment(startTime=start)
        self.s.enterInitializationMode()
        for k, v in (params or {}).items():
            self.set(k, v)
        self.s.exitInitializationMode()
        return self

    def set(self, name, value):
        typ = next(v.type for v in self.md.modelVariables if v.name == name)
        fn = {"Real": self.s.setReal, "Integer": self.s.setInteger, "Boolean": self.s.setBoolean}[typ]
        fn([self.vr[name]], [value])

    def set_many(self, names, values):
        self.s.setReal([self.vr[n] for n in names], [float(v) for v in values])

    def get(self, *names):
        return self.s.getReal([self.vr[n] for n in names])

    def close(self):
        try:
            self.s.terminate()
        finally:
            self.s.freeInstance()
