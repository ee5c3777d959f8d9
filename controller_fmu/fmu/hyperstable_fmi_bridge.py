"""Python side of hyperstable's FMI export library (``hyperstable_export.c``).

The C library calls :func:`instantiate` and then the methods of :class:`Instance`.
Every method returns an int: the fmi2Status, plus 16 when log messages are
queued (the C side then calls :meth:`Instance.take_log`).  Methods that hand back
an object return ``(code, object)``.  No exception leaves this module: it becomes
fmi2Error with its message logged (no traceback).

Value arrays arrive as memoryviews over the importer's buffers: value references
as ``unsigned int``, Reals as ``double``, Integers and Booleans as ``int``.
"""
from __future__ import annotations

import importlib
import json
import os
import site
import sys

from pythonfmu.variables import Boolean, Integer, Real

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
PENDING = 16
_SITE_DONE = False


def _add_site_dirs(resources: str) -> None:
    """Make the exporting interpreter's packages importable (plain C hosts)."""
    global _SITE_DONE
    if _SITE_DONE:
        return
    _SITE_DONE = True
    path = os.path.join(resources, "python_runtime.txt")
    try:
        with open(path) as fh:
            lines = fh.read().splitlines()
    except OSError:
        return
    for line in lines:
        if line.startswith("path="):
            d = line[5:]
            if d and d not in sys.path and os.path.isdir(d):
                site.addsitedir(d)


def _message(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


def instantiate(resources: str, instance_name: str, guid: str, logging_on: int):
    """Create the slave; returns ``(code, Instance or None, log tuple)``."""
    try:
        _add_site_dirs(resources)
        if resources not in sys.path:
            sys.path.insert(0, resources)
        with open(os.path.join(resources, "hyperstable_fmu.json")) as fh:
            settings = json.load(fh)
        if guid and guid != settings["guid"]:
            return ERROR, None, ((ERROR, "logStatusError",
                                  f"GUID {guid!r} given to fmi2Instantiate does not match this FMU's "
                                  f"{settings['guid']!r} (modelDescription.xml of another FMU?)"),)
        inst = Instance(resources, instance_name, settings, logging_on)
        return OK, inst, inst.take_log()
    except BaseException as exc:  # noqa: BLE001 - nothing may escape to C
        return ERROR, None, ((ERROR, "logStatusError", f"fmi2Instantiate: {_message(exc)}"),)


class Instance:
    """One FMU instance: the slave and the dispatch tables of its variables."""

    def __init__(self, resources: str, instance_name: str, settings: dict, logging_on: int):
        self.resources, self.instance_name = resources, instance_name
        self.settings, self.logging_on = settings, logging_on
        self._errors: list = []
        self._fast = None
        self._make_slave()

    # ------------------------------------------------------------ fast path
    def fast_table(self) -> tuple:
        """``(kinds,)``: per value reference 1 fast input, 2 fast output, 0 via Python."""
        runtime = getattr(self.slave, "runtime", None)
        return (runtime.fast_kinds() if runtime is not None else b"",)

    def attach(self, view) -> int:
        """Take the export library's array of fast values (doubles, by value reference)."""
        self._fast = view.cast("d")
        self._attach()
        return OK

    def _attach(self) -> None:
        runtime = getattr(self.slave, "runtime", None)
        if self._fast is not None and runtime is not None:
            runtime.attach(self._fast)
            self._tables()

    def _make_slave(self) -> None:
        module = importlib.import_module(self.settings["module"])
        cls = getattr(module, self.settings["class"])
        self.slave = cls(instance_name=self.instance_name, resources=self.resources, visible=False)
        self.queue = self.slave.log_queue
        self._tables()
        # the slave's do_step only delegates to its runtime: call that directly
        runtime = getattr(self.slave, "runtime", None)
        self._do_step = getattr(runtime, "step", None) or self.slave.do_step

    def _tables(self) -> None:
        n = len(self.slave.vars)
        self.getters = {"Real": [None] * n, "Integer": [None] * n, "Boolean": [None] * n}
        self.setters = {"Real": [None] * n, "Integer": [None] * n, "Boolean": [None] * n}
        for vr, var in self.slave.vars.items():
            kind = "Real" if isinstance(var, Real) else "Integer" if isinstance(var, Integer) \
                else "Boolean" if isinstance(var, Boolean) else None
            if kind:
                self.getters[kind][vr] = var.getter
                self.setters[kind][vr] = var.setter
        self.names = [v.name for v in self.slave.vars.values()]

    # ---------------------------------------------------------------- logging
    def _code(self, status: int) -> int:
        return status | PENDING if (self.queue or self._errors) else status

    def _fail(self, what: str, exc: BaseException) -> int:
        self._errors.append((ERROR, "logStatusError", f"{what}: {_message(exc)}"))
        return ERROR | PENDING

    def take_log(self) -> tuple:
        out = tuple((int(m.status), m.category or "logAll", str(m.msg)) for m in self.queue)
        out += tuple(self._errors)
        self.queue.clear()
        self._errors.clear()
        return out

    # -------------------------------------------------------------- lifecycle
    def free(self) -> int:
        return OK

    def set_debug_logging(self, on: int) -> int:
        self.logging_on = on
        return OK

    def _status(self, result, default: int = OK) -> int:
        if result is None:
            return self._code(default)
        return self._code(int(result))

    def setup_experiment(self, start: float, stop_defined: int, stop: float) -> int:
        try:
            return self._status(self.slave.setup_experiment(start, stop if stop_defined else None, None))
        except BaseException as exc:  # noqa: BLE001
            return self._fail("fmi2SetupExperiment", exc)

    def enter_initialization_mode(self) -> int:
        try:
            return self._status(self.slave.enter_initialization_mode())
        except BaseException as exc:  # noqa: BLE001
            return self._fail("fmi2EnterInitializationMode", exc)

    def exit_initialization_mode(self) -> int:
        try:
            return self._status(self.slave.exit_initialization_mode())
        except BaseException as exc:  # noqa: BLE001
            return self._fail("fmi2ExitInitializationMode", exc)

    def terminate(self) -> int:
        try:
            return self._status(self.slave.terminate())
        except BaseException as exc:  # noqa: BLE001
            return self._fail("fmi2Terminate", exc)

    def reset(self) -> int:
        try:
            self._make_slave()   # fmi2Reset re-runs __init__, as in pythonfmu
            self._attach()
            return self._code(OK)
        except BaseException as exc:  # noqa: BLE001
            return self._fail("fmi2Reset", exc)

    def do_step(self, t: float, h: float) -> int:
        try:
            ok = self._do_step(t, h)
        except BaseException as exc:  # noqa: BLE001
            return self._fail(f"fmi2DoStep at t = {t!r}", exc)
        status = (OK if ok else DISCARD) if isinstance(ok, bool) else int(ok)
        return status | PENDING if self.queue else status

    # ---------------------------------------------------------------- values
    def _bad_reference(self, kind: str, vrs, table) -> ValueError:
        for vr in vrs.cast("I"):
            if vr >= len(table) or table[vr] is None:
                what = self.names[vr] if vr < len(self.names) else f"valueReference {vr}"
                return ValueError(f"{what} is not a {'settable ' if table is self.setters[kind] else ''}"
                                  f"{kind} variable of this FMU")
        return None

    def _get(self, kind: str, vrs, out, fmt: str, conv) -> int:
        getters = self.getters[kind]
        out = out.cast(fmt)
        try:
            j = 0
            if conv is None:
                for vr in vrs.cast("I"):
                    out[j] = getters[vr]()
                    j += 1
            else:
                for vr in vrs.cast("I"):
                    out[j] = conv(getters[vr]())
                    j += 1
        except BaseException as exc:  # noqa: BLE001 - an unknown reference is a TypeError/IndexError
            return self._fail(f"fmi2Get{kind}", self._bad_reference(kind, vrs, getters) or exc)
        return PENDING if self.queue else OK

    def _set(self, kind: str, vrs, values, fmt: str, conv) -> int:
        setters = self.setters[kind]
        try:
            if conv is None:
                for vr, value in zip(vrs.cast("I"), values.cast(fmt)):
                    setters[vr](value)
            else:
                for vr, value in zip(vrs.cast("I"), values.cast(fmt)):
                    setters[vr](conv(value))
        except BaseException as exc:  # noqa: BLE001
            return self._fail(f"fmi2Set{kind}", self._bad_reference(kind, vrs, setters) or exc)
        return PENDING if self.queue else OK

    # Real values arrive and leave as Python floats already: no conversion
    def get_real(self, vrs, out) -> int:
        return self._get("Real", vrs, out, "d", None)

    def get_integer(self, vrs, out) -> int:
        return self._get("Integer", vrs, out, "i", int)

    def get_boolean(self, vrs, out) -> int:
        return self._get("Boolean", vrs, out, "i", lambda b: 1 if b else 0)

    def set_real(self, vrs, values) -> int:
        return self._set("Real", vrs, values, "d", None)

    def set_integer(self, vrs, values) -> int:
        return self._set("Integer", vrs, values, "i", int)

    def set_boolean(self, vrs, values) -> int:
        return self._set("Boolean", vrs, values, "i", bool)

    def get_string(self, vrs):
        self._errors.append((ERROR, "logStatusError", "fmi2GetString: this FMU has no String variables"))
        return ERROR | PENDING, None

    # ----------------------------------------------------------------- state
    def get_fmu_state(self):
        try:
            return self._code(OK), self.slave._get_fmu_state()
        except BaseException as exc:  # noqa: BLE001
            return self._fail("fmi2GetFMUstate", exc), None

    def set_fmu_state(self, state) -> int:
        try:
            self.slave._set_fmu_state(json.loads(json.dumps(state)))
            return self._code(OK)
        except BaseException as exc:  # noqa: BLE001
            return self._fail("fmi2SetFMUstate", exc)

    def serialize_fmu_state(self, state):
        try:
            return self._code(OK), json.dumps(state).encode("utf-8")
        except BaseException as exc:  # noqa: BLE001
            return self._fail("fmi2SerializeFMUstate", exc), None

    def deserialize_fmu_state(self, view):
        try:
            return self._code(OK), json.loads(bytes(view).decode("utf-8"))
        except BaseException as exc:  # noqa: BLE001
            return self._fail("fmi2DeSerializeFMUstate", exc), None
