"""Python side of hyperstable's FMI export library (``hyperstable_export.c``).

The C library loads this file from the FMU's ``resources/`` (one module object
per resource folder, never entered in ``sys.modules``), calls :func:`instantiate`
and then the methods of :class:`Instance`.  Every method returns an int: the
fmi2Status, plus 16 when log messages are queued (the C side then calls
:meth:`Instance.take_log`).  Methods that hand back an object return
``(code, object)``.  No exception leaves this module: it becomes fmi2Error with
its message logged (no traceback).

Value arrays arrive as memoryviews over the importer's buffers: value references
as ``unsigned int``, Reals as ``double``, Integers and Booleans as ``int``.

Isolation: the FMU's code (the slave script, ``controller_fmu``, ``plants``,
``pythonfmu`` as shipped in ``resources/``) is imported privately by
:func:`load_code`: under the global import lock, the host's modules of those names
are set aside, the code is imported from ``resources/`` alone, its modules are
kept in a table keyed by the SHA-256 of the code, and the host's ``sys.modules``
and ``sys.path`` are put back exactly.  So an FMU runs only the code it ships,
two FMUs of different code versions in one process each run their own, and a
host that imported the project itself keeps its own copy, untouched.

FMI rules (as the Reference FMUs apply them): a call outside its phase
(instantiated, initialisation mode, stepping, terminated) is fmi2Error;
``doStep`` needs a finite ``h > 0`` covering at most :data:`MAX_SAMPLES` sample
periods, and ``currentCommunicationPoint`` equal to the end of the last completed
step (to within 1e-9 (|t| + Ts)); ``fmi2LastSuccessfulTime`` is that end.  A
refused call changes nothing (a discarded ``doStep`` neither: not the ``adapt``
switch, not the once-only warning flag).  Values are read only from initialisation
mode on and set only before ``fmi2Terminate``; a ``doStep`` that ends in fmi2Error
(a non-finite output) leaves the instance in the phase ``error``, where values may
be read, a state set, the instance reset or freed.  ``fmi2SetFMUstate`` builds a
complete twin of the instance from the state and swaps it in only when every part
(variables, parameters, clock, model, time) was accepted.  A serialised state is
framed by :func:`pack_state` (magic, version, size, SHA-256 over every byte): a
changed byte is refused before the JSON is read.
"""
from __future__ import annotations

import _imp
import hashlib
import hmac
import importlib
import json
import math
import os
import site
import struct
import sys

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
PENDING = 16
#: most sample periods (or integration sub-steps of at most Ts) one doStep may cover (as the
#: native FMUs' HS_MAX_INSTANTS)
MAX_SAMPLES = 10_000_000
STATE_FORMAT = "hyperstable-fmu-state-1"
#: phases of an instance and the calls they allow
INSTANTIATED, INIT, STEPPING, TERMINATED = "instantiated", "initialisation mode", "stepping", "terminated"
#: after an fmi2Error of doStep (a non-finite output): values may be read, a state set, the
#: instance reset or freed
FAILED = "error"
#: the phases an FMU state may hold (none is taken in FAILED)
_PHASES = (INSTANTIATED, INIT, STEPPING, TERMINATED)
#: the phases in which values may be read and set (as the native FMUs' MASK_Get, MASK_Set)
_GET_PHASES = (INIT, STEPPING, TERMINATED, FAILED)
_SET_PHASES = (INSTANTIATED, INIT, STEPPING)
#: the phase flags of the export library's fast path (FAST_GET, FAST_SET of hyperstable_export.c)
FAST_GET, FAST_SET = 1, 2
_SITE_DONE = False
#: code digest -> {module name: module} of the FMU code loaded from this folder
_CODE: dict = {}


# ------------------------------------------------------------ serialised FMU states
#: the frame of a serialised state: magic, version, payload size (little-endian), then the
#: payload (the state as JSON, UTF-8), then the SHA-256 of everything before it
STATE_MAGIC = b"HSPYST01"
STATE_VERSION = 1
_STATE_HEAD = struct.Struct("<8sIQ")
_DIGEST = 32


def pack_state(state: dict) -> bytes:
    """The bytes of ``state``: the frame above around its JSON (floats as ``repr``, so the
    text and the numbers are the same in any locale)."""
    payload = json.dumps(state, allow_nan=True, separators=(",", ":")).encode("utf-8")
    head = _STATE_HEAD.pack(STATE_MAGIC, STATE_VERSION, len(payload))
    return head + payload + hashlib.sha256(head + payload).digest()


def unpack_state(blob: bytes) -> dict:
    """The state :func:`pack_state` framed; ValueError naming what is wrong.

    Magic, version, the size and a SHA-256 over every byte before it are checked first:
    any change of a byte (a damaged or edited state, a crafted ``phase``) is refused before
    the JSON is read; the fields are validated after that (``Instance._twin``).
    """
    n = _STATE_HEAD.size
    if len(blob) < n + _DIGEST:
        raise ValueError(f"the FMU state has {len(blob)} bytes, fewer than its frame ({n + _DIGEST})")
    magic, version, size = _STATE_HEAD.unpack_from(blob)
    if magic != STATE_MAGIC:
        raise ValueError("not a hyperstable FMU state of the python backend (bad magic)")
    if version != STATE_VERSION:
        raise ValueError(f"FMU state version {version} is not supported (this FMU: {STATE_VERSION})")
    if size != len(blob) - n - _DIGEST:
        raise ValueError(f"the FMU state says {size} bytes of payload but has {len(blob) - n - _DIGEST} "
                         f"(truncated or padded)")
    if not hmac.compare_digest(hashlib.sha256(blob[:-_DIGEST]).digest(), blob[-_DIGEST:]):
        raise ValueError("the FMU state is damaged (checksum)")
    return json.loads(blob[n:-_DIGEST].decode("utf-8"))


def _add_site_dirs(resources: str) -> None:
    """Make the exporting interpreter's packages importable (a plain C host, whose
    Python this library started: the host has no sys.path of its own to keep)."""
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


def _top_names(resources: str) -> set:
    """The top-level modules and packages the FMU ships in ``resources``."""
    names = set()
    for entry in os.listdir(resources):
        full = os.path.join(resources, entry)
        if entry.endswith(".py"):
            names.add(entry[:-3])
        elif os.path.isfile(os.path.join(full, "__init__.py")):
            names.add(entry)
    return names


def code_digest(resources: str) -> str:
    """SHA-256 of every Python file the FMU ships (relative path and content)."""
    h = hashlib.sha256()
    for root, dirs, files in os.walk(resources):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        for f in sorted(files):
            if f.endswith(".py"):
                full = os.path.join(root, f)
                h.update(os.path.relpath(full, resources).encode() + b"\0")
                with open(full, "rb") as fh:
                    h.update(fh.read())
    return h.hexdigest()


def load_code(resources: str, module: str) -> dict:
    """The FMU's modules, imported from ``resources`` only (see the module docstring)."""
    digest = code_digest(resources)
    if digest in _CODE:
        return _CODE[digest]
    tops = _top_names(resources)

    def ours(name):
        return name.partition(".")[0] in tops
    _imp.acquire_lock()       # no other thread imports while the names are borrowed
    try:
        saved = {k: m for k, m in sys.modules.items() if ours(k)}
        saved_path = list(sys.path)
        had_cache = resources in sys.path_importer_cache
        for k in saved:
            del sys.modules[k]
        sys.path.insert(0, resources)
        importlib.invalidate_caches()
        try:
            importlib.import_module(module)
            loaded = {k: m for k, m in sys.modules.items() if ours(k)}
        finally:
            for k in [k for k in sys.modules if ours(k)]:
                del sys.modules[k]
            sys.modules.update(saved)
            sys.path[:] = saved_path
            if not had_cache:
                sys.path_importer_cache.pop(resources, None)
    finally:
        _imp.release_lock()
    _CODE[digest] = loaded
    return loaded


def instantiate(resources: str, instance_name: str, guid: str, logging_on: int, started: int = 0):
    """Create the slave; returns ``(code, Instance or None, log tuple)``."""
    try:
        if not os.path.isabs(resources) or not os.path.isfile(os.path.join(resources, "hyperstable_fmu.json")):
            return ERROR, None, ((ERROR, "logStatusError",
                                  f"fmi2Instantiate: fmuResourceLocation {resources!r} is not this FMU's "
                                  f"resources folder (no hyperstable_fmu.json there)"),)
        with open(os.path.join(resources, "hyperstable_fmu.json")) as fh:
            settings = json.load(fh)
        if guid != settings["guid"]:
            return ERROR, None, ((ERROR, "logStatusError",
                                  f"fmi2Instantiate: GUID {guid!r} does not match this FMU's "
                                  f"{settings['guid']!r} (modelDescription.xml of another FMU?)"),)
        if started:
            _add_site_dirs(resources)
        code = load_code(resources, settings["module"])
        inst = Instance(resources, instance_name, settings, logging_on, code)
        return OK, inst, inst.take_log()
    except BaseException as exc:  # noqa: BLE001 - nothing may escape to C
        return ERROR, None, ((ERROR, "logStatusError", f"fmi2Instantiate: {_message(exc)}"),)


class Instance:
    """One FMU instance: the slave, the dispatch tables of its variables and its FMI phase."""

    def __init__(self, resources: str, instance_name: str, settings: dict, logging_on: int, code: dict):
        self.resources, self.instance_name = resources, instance_name
        self.settings, self.logging_on, self.code = settings, logging_on, code
        variables = code["pythonfmu.variables"]
        self._kinds = ((variables.Real, "Real"), (variables.Integer, "Integer"), (variables.Boolean, "Boolean"))
        self._errors: list = []
        self._fast = None
        self.phase, self.start, self.time = INSTANTIATED, 0.0, 0.0
        self._install(self._new_slave())

    # ------------------------------------------------------------ fast path
    def fast_table(self) -> tuple:
        """``(kinds,)``: per value reference 1 fast input, 2 fast output, 0 via Python."""
        runtime = getattr(self.slave, "runtime", None)
        return (runtime.fast_kinds() if runtime is not None else b"",)

    def attach(self, view) -> int:
        """Take the export library's array of fast values (doubles, by value reference),
        whose last slot holds the phase flags of the fast path (:attr:`phase`)."""
        self._fast = view.cast("d")
        self.phase = self.phase            # write the flags
        self._attach()
        return OK

    @property
    def phase(self) -> str:
        """The FMI phase; setting it also tells the export library's fast path whether a
        get (``_GET_PHASES``) or a set (``_SET_PHASES``) is allowed now."""
        return self._phase

    @phase.setter
    def phase(self, value: str) -> None:
        self._phase = value
        if self._fast is not None:
            self._fast[len(self._fast) - 1] = float((FAST_GET if value in _GET_PHASES else 0)
                                                    | (FAST_SET if value in _SET_PHASES else 0))

    def _attach(self) -> None:
        runtime = getattr(self.slave, "runtime", None)
        if self._fast is not None and runtime is not None:
            runtime.attach(self._fast)
            self._tables()

    def _new_slave(self):
        cls = getattr(self.code[self.settings["module"]], self.settings["class"])
        return cls(instance_name=self.instance_name, resources=self.resources, visible=False)

    def _install(self, slave) -> None:
        self.slave = slave
        self.queue = slave.log_queue
        self._tables()
        # the slave's do_step only delegates to its runtime: call that directly
        runtime = getattr(slave, "runtime", None)
        self._do_step = getattr(runtime, "step", None) or slave.do_step

    def _tables(self) -> None:
        n = len(self.slave.vars)
        self.getters = {"Real": [None] * n, "Integer": [None] * n, "Boolean": [None] * n}
        self.setters = {"Real": [None] * n, "Integer": [None] * n, "Boolean": [None] * n}
        for vr, var in self.slave.vars.items():
            kind = next((k for t, k in self._kinds if isinstance(var, t)), None)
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

    def _refuse(self, msg: str) -> int:
        self._errors.append((ERROR, "logStatusError", msg))
        return ERROR | PENDING

    def _out_of_phase(self, fn: str, *allowed: str) -> int | None:
        if self.phase in allowed:
            return None
        return self._refuse(f"{fn} is not allowed in phase '{self.phase}' (allowed in: {', '.join(allowed)})")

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

    def _call_slave(self, fn: str, phase: str, call) -> tuple[int, bool]:
        """``call()`` of the slave for the FMI function ``fn``, allowed only in ``phase``.

        Returns the status and whether the slave returned (False: refused out of
        phase, or it raised; the error is queued and the status is fmi2Error).
        """
        refused = self._out_of_phase(fn, phase)
        if refused is not None:
            return refused, False
        try:
            return self._status(call()), True
        except BaseException as exc:  # noqa: BLE001
            return self._fail(fn, exc), False

    def setup_experiment(self, start: float, stop_defined: int, stop: float) -> int:
        if self.phase == INSTANTIATED and not math.isfinite(start):
            return self._refuse(f"fmi2SetupExperiment: startTime = {start!r}; allowed: a finite time")
        status, _ = self._call_slave("fmi2SetupExperiment", INSTANTIATED,
                                     lambda: self.slave.setup_experiment(start, stop if stop_defined else None, None))
        if status & 15 <= WARNING:
            self.start = self.time = float(start)
        return status

    def enter_initialization_mode(self) -> int:
        status, _ = self._call_slave("fmi2EnterInitializationMode", INSTANTIATED,
                                     lambda: self.slave.enter_initialization_mode())
        if status & 15 <= WARNING:
            self.phase = INIT
        return status

    def exit_initialization_mode(self) -> int:
        status, _ = self._call_slave("fmi2ExitInitializationMode", INIT, lambda: self.slave.exit_initialization_mode())
        if status & 15 <= WARNING:       # a refused parameter leaves it in initialisation mode
            self.phase, self.time = STEPPING, self.start
        return status

    def terminate(self) -> int:
        status, returned = self._call_slave("fmi2Terminate", STEPPING, lambda: self.slave.terminate())
        if returned:
            self.phase = TERMINATED
        return status

    def reset(self) -> int:
        try:
            self._install(self._new_slave())   # fmi2Reset re-runs __init__, as in pythonfmu
            self._attach()
            self.phase, self.start, self.time = INSTANTIATED, 0.0, 0.0
            return self._code(OK)
        except BaseException as exc:  # noqa: BLE001
            return self._fail("fmi2Reset", exc)

    def last_successful_time(self):
        return self._code(OK), float(self.time)

    def _Ts(self) -> float | None:
        clock = getattr(getattr(self.slave, "runtime", None), "clock", None)
        return getattr(clock, "Ts", None)

    def do_step(self, t: float, h: float) -> int:
        if self.phase != STEPPING:
            return self._refuse(f"fmi2DoStep at t = {t!r} is not allowed in phase '{self.phase}' (only after "
                                f"fmi2ExitInitializationMode and before fmi2Terminate)")
        if not (h > 0 and math.isfinite(h)):
            return self._refuse(f"fmi2DoStep: communicationStepSize = {h!r}; allowed: a finite step > 0")
        Ts = self._Ts()
        if Ts is not None and not h / Ts <= MAX_SAMPLES:
            return self._refuse(f"fmi2DoStep: communicationStepSize = {h!r} covers more than {MAX_SAMPLES} sample "
                                f"periods of Ts = {Ts!r} s; at most that many per call")
        if not (math.isfinite(t) and abs(t - self.time) <= 1e-9 * (abs(self.time) + (Ts or 1.0))):
            return self._refuse(f"fmi2DoStep: currentCommunicationPoint = {t!r}, expected {self.time!r} (the end "
                                f"of the last completed step)")
        try:
            ok = self._do_step(t, h)
        except BaseException as exc:  # noqa: BLE001
            return self._fail(f"fmi2DoStep at t = {t!r}", exc)
        status = (OK if ok else DISCARD) if isinstance(ok, bool) else int(ok)
        if status <= WARNING:
            self.time = t + h
        elif status >= ERROR:
            self.phase = FAILED
        return status | PENDING if (self.queue or self._errors) else status

    # ---------------------------------------------------------------- values
    def _bad_reference(self, kind: str, vrs, table) -> ValueError:
        for vr in vrs.cast("I"):
            if vr >= len(table) or table[vr] is None:
                what = self.names[vr] if vr < len(self.names) else f"valueReference {vr}"
                return ValueError(f"{what} is not a {'settable ' if table is self.setters[kind] else ''}"
                                  f"{kind} variable of this FMU")
        return None

    def _get(self, kind: str, vrs, out, fmt: str, conv) -> int:
        refused = self._out_of_phase(f"fmi2Get{kind}", *_GET_PHASES)
        if refused is not None:           # before initialisation there are no values yet
            return refused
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
        refused = self._out_of_phase(f"fmi2Set{kind}", *_SET_PHASES)
        if refused is not None:
            return refused
        setters = self.setters[kind]
        bad = self._bad_reference(kind, vrs, setters)
        if bad is not None:                 # checked first: a refused call sets nothing
            return self._fail(f"fmi2Set{kind}", bad)
        try:
            if conv is None:
                for vr, value in zip(vrs.cast("I"), values.cast(fmt)):
                    setters[vr](value)
            else:
                for vr, value in zip(vrs.cast("I"), values.cast(fmt)):
                    setters[vr](conv(value))
        except BaseException as exc:  # noqa: BLE001
            return self._fail(f"fmi2Set{kind}", exc)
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

    # ----------------------------------------------------------------- state
    def get_fmu_state(self):
        refused = self._out_of_phase("fmi2GetFMUstate", *_PHASES)
        if refused is not None:
            return refused, None
        try:
            state = {"format": STATE_FORMAT, "guid": self.settings["guid"],
                     "fmi": {"phase": self.phase, "start": self.start, "time": self.time},
                     "runtime": self.slave._get_fmu_state()}
            return self._code(OK), json.loads(json.dumps(state))      # a copy that shares nothing
        except BaseException as exc:  # noqa: BLE001
            return self._fail("fmi2GetFMUstate", exc), None

    def _twin(self, state):
        """A new slave with ``state`` applied completely, and the FMI part; raises ValueError."""
        if not isinstance(state, dict) or set(state) != {"format", "guid", "fmi", "runtime"}:
            raise ValueError("not an FMU state of this FMU (keys format, guid, fmi, runtime expected)")
        if state["format"] != STATE_FORMAT:
            raise ValueError(f"state format {state['format']!r}; this FMU reads {STATE_FORMAT!r}")
        if state["guid"] != self.settings["guid"]:
            raise ValueError(f"the state is of the FMU {state['guid']!r}, not of this one")
        fmi = state["fmi"]
        if not isinstance(fmi, dict) or set(fmi) != {"phase", "start", "time"} or fmi["phase"] not in _PHASES:
            raise ValueError(f"fmi part {fmi!r}: phase one of {', '.join(_PHASES)}, start and time expected")
        start, now = fmi["start"], fmi["time"]
        for name, v in (("start", start), ("time", now)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"fmi.{name} = {v!r}; allowed: a finite time")
        if now < start:
            raise ValueError(f"fmi.time = {now!r} is before the start time {start!r}")
        twin = self._new_slave()
        runtime = twin.runtime
        runtime.setup_experiment(float(start))
        runtime.set_state(state["runtime"], float(now))
        if (fmi["phase"] in (STEPPING, TERMINATED)) != bool(runtime.initialized):
            raise ValueError(f"phase {fmi['phase']!r} and initialized = {runtime.initialized!r} disagree")
        twin.log_queue.clear()
        return twin, (fmi["phase"], float(start), float(now))

    def set_fmu_state(self, state) -> int:
        try:
            twin, (phase, start, now) = self._twin(state)
        except BaseException as exc:  # noqa: BLE001
            return self._refuse(f"fmi2SetFMUstate: the state is refused, nothing changed: {_message(exc)}")
        try:
            self._install(twin)
            self._attach()
            twin.runtime.publish()
        except BaseException as exc:  # noqa: BLE001
            return self._fail("fmi2SetFMUstate", exc)
        self.phase, self.start, self.time = phase, start, now
        return self._code(OK)

    def serialize_fmu_state(self, state):
        try:
            return self._code(OK), pack_state(state)
        except BaseException as exc:  # noqa: BLE001
            return self._fail("fmi2SerializeFMUstate", exc), None

    def deserialize_fmu_state(self, view):
        try:
            state = unpack_state(bytes(view))
            self._twin(state)             # checked completely now; nothing of this instance changes
            return self._code(OK), state
        except BaseException as exc:  # noqa: BLE001
            return self._refuse(f"fmi2DeSerializeFMUstate: the state is refused: {_message(exc)}"), None
