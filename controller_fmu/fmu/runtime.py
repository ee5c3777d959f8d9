"""What runs inside the FMUs: variable storage, the sample clock and the adapters.

Each FMU's slave script (``hyperstable_*_slave.py``) is a thin ``Fmi2Slave``
subclass that builds one runtime (this module's :class:`Runtime`, specialised per
kind in ``runtime_controller``, ``runtime_plant``, ``runtime_pi`` and
``runtime_signals``) and delegates every call to it.  A runtime registers the
variables of its interface table, which the export wrote into the settings file
(so that an FMU needs neither :mod:`controller_fmu.interface` nor the code of
other kinds), builds its core at ``exit_initialization_mode`` from the parameters the importer
set, and in ``do_step`` executes the sample instants that fall in the step.

Sampled-data semantics (FMI 2.0 cannot declare a sample time):

* the controller executes every instant ``t0 + k Ts`` in ``[t, t + h)`` with the
  inputs of that step and holds ``u`` in between;
* a discrete plant takes its transition ``y(k) -> y(k+1)`` at the instants
  ``t0 + (k+1) Ts`` in ``(t, t + h]``, with the input held over the sample;
* a continuous plant integrates over ``[t, t + h]`` in sub-steps of at most ``Ts``;
* a warning is logged once when ``h`` is not ``Ts``.

Failure handling: a bad input makes ``do_step`` return False (fmi2Discard) with
a logged message naming the variable and its value, and changes nothing; a bad
parameter makes ``exit_initialization_mode`` return ``Fmi2Status.error`` with a
message naming the parameter and its range.  Nothing raises out of a runtime
except a setter refusing a fixed parameter after initialisation (the export
library turns that into fmi2Error with the message).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from pythonfmu import Boolean, Fmi2Causality, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Initial, Fmi2Status

from controller_fmu.variables import Var, ts_error

SETTINGS_FILE = "hyperstable_fmu.json"

_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean}
_CONV = {"Real": float, "Integer": int, "Boolean": bool}


def load_settings(resources) -> dict:
    """The export settings written beside the slave script."""
    return json.loads((Path(resources) / SETTINGS_FILE).read_text())


class SampleClock:
    """Which sample instants ``t0 + k Ts`` fall into a communication step.

    Parameters
    ----------
    Ts : float
        Sample period.
    right_closed : bool
        Count instants in ``(t, t + h]`` (plants) instead of ``[t, t + h)``.
    """

    def __init__(self, Ts: float, right_closed: bool = False):
        self.Ts, self.right_closed = float(Ts), right_closed
        self.t0, self.next_k, self.warned = 0.0, 0, False
        self._tol = 1e-9

    def instants(self, t: float, h: float) -> tuple[int, int]:
        """``(count, next_k after the step)``; nothing changes until :meth:`commit`."""
        t0, Ts, tol, next_k = self.t0, self.Ts, self._tol, self.next_k
        if self.right_closed:
            first = math.floor((t - t0) / Ts + tol) + 1
            end = math.floor((t + h - t0) / Ts + tol) + 1
        else:
            first = math.ceil((t - t0) / Ts - tol)
            end = math.ceil((t + h - t0) / Ts - tol)
        if first < next_k:
            first = next_k
        return (end - first if end > first else 0), (end if end > next_k else next_k)

    def off_period(self, h: float) -> bool:
        return abs(h - self.Ts) > 1e-9 * self.Ts

    def get_state(self) -> dict:
        return {"t0": self.t0, "next_k": self.next_k, "warned": self.warned}

    def set_state(self, s: dict) -> None:
        self.t0, self.next_k, self.warned = float(s["t0"]), int(s["next_k"]), bool(s["warned"])

    def expected_next_k(self, time: float) -> int:
        """``next_k`` after contiguous steps from ``t0`` up to ``time``."""
        if time <= self.t0:
            return 0
        probe = SampleClock(self.Ts, self.right_closed)
        probe.t0 = self.t0
        return probe.instants(self.t0, time - self.t0)[1]

    def checked(self, s, time: float | None) -> dict:
        """``s`` if it is a valid clock state at FMU time ``time`` (None: not checked)."""
        if not isinstance(s, dict) or set(s) != {"t0", "next_k", "warned"}:
            raise ValueError(f"clock {s!r}: keys t0, next_k, warned expected")
        t0, k, warned = s["t0"], s["next_k"], s["warned"]
        if isinstance(t0, bool) or not isinstance(t0, (int, float)) or t0 != self.t0:
            raise ValueError(f"clock.t0 = {t0!r}; the start time is {self.t0!r}")
        if isinstance(k, bool) or not isinstance(k, int) or k < 0:
            raise ValueError(f"clock.next_k = {k!r}; allowed: an integer >= 0")
        if not isinstance(warned, bool):
            raise ValueError(f"clock.warned = {warned!r}; allowed: true or false")
        if time is not None and k != self.expected_next_k(time):
            raise ValueError(f"clock.next_k = {k} does not match the time {time!r} (expected "
                             f"{self.expected_next_k(time)})")
        return s


class Runtime:
    """Variable store and registration shared by all FMU adapters.

    Every variable group (``key`` in the table) is a list of floats ``self.v[key]``
    with one entry per channel; getters and setters index into it (lists, not
    numpy arrays: a scalar write into a list costs a third of one into an array,
    and the core takes lists without conversion).
    """

    #: variable groups that the export library may store and read without Python
    #: (fast Real inputs and outputs; see :meth:`attach`)
    FAST_INPUTS: tuple = ()
    FAST_OUTPUTS: tuple = ()
    #: whether do_step advances the sample clock (so that clock and time must agree)
    CLOCKED = True
    #: the sample clock's instants: ``t0 + (k+1) Ts`` in ``(t, t + h]`` (plant, reference), else in ``[t, t + h)``
    RIGHT_CLOSED = False

    def setup(self, settings: dict) -> None:
        """Subclasses: read what the kind needs from the settings (before registration)."""

    def __init__(self, slave):
        self.slave = slave
        self.settings = load_settings(slave.resources)
        slave.modelName = self.settings["model_identifier"]
        slave.description = self.settings.get("description")
        self.initialized = False
        self._svs: dict = {}        # name -> (interface Var, registered pythonfmu variable)
        self.setup(self.settings)
        self.vars = [Var(**v) for v in self.settings["variables"]]
        sizes: dict[str, int] = {}
        for var in self.vars:
            sizes[var.key] = max(sizes.get(var.key, 1), var.channel + 1)
        self.v: dict[str, list] = {k: [0.0] * m for k, m in sizes.items()}
        for var in self.vars:
            self.v[var.key][max(var.channel, 0)] = float(var.start)
            self._register(var)
        self.t0 = 0.0
        self.buf = None

    def output_getter(self, var):
        """A getter for output ``var`` other than reading ``self.v`` (None: read ``self.v``)."""
        return None

    def _register(self, var) -> None:
        arr, i, conv = self.v[var.key], max(var.channel, 0), _CONV[var.type]
        kwargs = dict(causality=getattr(Fmi2Causality, var.causality),
                      variability=getattr(Fmi2Variability, var.variability),
                      description=var.description)
        if var.initial:
            kwargs["initial"] = getattr(Fmi2Initial, var.initial)
        getter = (lambda: arr[i]) if conv is float else (lambda: conv(arr[i]))
        if var.causality == "output":
            getter = self.output_getter(var) or getter
        if var.causality == "parameter":
            def setter(value, name=var.name):
                if self.initialized:
                    raise ValueError(f"{name} is a fixed parameter: it can only be set before "
                                     f"initialisation (exit_initialization_mode)")
                arr[i] = float(value)
        elif var.causality == "input":
            def setter(value):
                arr[i] = value
        else:
            setter = None
        sv = _TYPES[var.type](var.name, getter=getter, setter=setter, **kwargs)
        self.slave.register_variable(sv)
        self._svs[var.name] = (var, sv)

    # ------------------------------------------------------------ fast path
    def fast_kinds(self) -> bytes:
        """Per value reference: 1 a fast input, 2 a fast output, 0 through Python."""
        kinds = bytearray(len(self._svs))
        for var, sv in self._svs.values():
            if var.type == "Real" and var.causality == "input" and var.key in self.FAST_INPUTS:
                kinds[sv.value_reference] = 1
            elif var.type == "Real" and var.causality == "output" and var.key in self.FAST_OUTPUTS:
                kinds[sv.value_reference] = 2
        return bytes(kinds)

    def attach(self, buf) -> None:
        """Share the export library's array of fast values (a memoryview of doubles).

        The importer's ``fmi2SetReal`` of fast inputs writes into ``buf`` and its
        ``fmi2GetReal`` of fast inputs and outputs reads from it, without Python;
        :meth:`step` copies the inputs into ``self.v`` before the step and publishes
        the outputs after it.
        """
        kinds = self.fast_kinds()
        self.buf = buf
        self._fin, self._fout = [], []
        for var, sv in self._svs.values():
            vr = sv.value_reference
            if kinds[vr] == 1:
                lst, i = self.v[var.key], max(var.channel, 0)
                buf[vr] = float(lst[i])
                self._fin.append((lst, i, vr))
                sv.getter = lambda vr=vr: buf[vr]
                sv.setter = lambda value, vr=vr: buf.__setitem__(vr, value)
            elif kinds[vr] == 2:
                self._fout.append((sv.getter, vr))
        self.publish()

    def sync_inputs(self) -> None:
        if self.buf is not None:
            buf = self.buf
            for lst, i, vr in self._fin:
                lst[i] = buf[vr]

    def publish(self) -> None:
        if self.buf is not None:
            buf = self.buf
            for getter, vr in self._fout:
                buf[vr] = getter()

    def step(self, t: float, h: float):
        """``do_step`` with the fast inputs read before and the fast outputs published after."""
        self.sync_inputs()
        ok = self.do_step(t, h)
        self.publish()
        return ok

    # helpers for subclasses
    def log(self, msg: str, status: Fmi2Status) -> None:
        category = {Fmi2Status.warning: "logStatusWarning", Fmi2Status.discard: "logStatusDiscard",
                    Fmi2Status.error: "logStatusError"}.get(status, "logAll")
        self.slave.log(msg, status, category=category)

    def per_channel(self, key: str, kind=float) -> tuple:
        return tuple(kind(x) for x in self.v[key])

    def scalar(self, key: str, kind=float):
        return kind(self.v[key][0])

    def check_Ts(self) -> float | None:
        Ts = self.scalar("Ts")
        bad = ts_error(Ts)
        if bad:
            self.log(bad, Fmi2Status.error)
            return None
        return Ts

    def build_model(self) -> bool:
        """Build what the runtime runs from the parameters the importer set; False after
        logging a bad parameter (the runtime stays in initialisation mode)."""
        return True

    def exit_initialization_mode(self) -> Fmi2Status:
        """Check ``Ts``, :meth:`build_model`, then start the sample clock of period ``Ts``
        at the start time (:class:`SampleClock`, right-closed where :attr:`RIGHT_CLOSED`)."""
        Ts = self.check_Ts()
        if Ts is None or not self.build_model():
            return Fmi2Status.error
        self.clock = SampleClock(Ts, right_closed=self.RIGHT_CLOSED)
        self.clock.t0 = self.t0
        self.initialized = True
        return Fmi2Status.ok

    # ---------------------------------------------------------------- state
    def model_state(self):
        """JSON-safe state of what the runtime built at initialisation (None: nothing)."""
        return None

    def load_model_state(self, state) -> None:
        """Restore :meth:`model_state`."""

    def get_state(self) -> dict:
        """The FMU state: variables, clock and the model's own state."""
        s = self.base_state()
        s["model"] = self.model_state() if self.initialized else None
        return s

    def set_state(self, state: dict, time: float | None = None) -> None:
        """Restore :meth:`get_state` into this runtime, which must be new (only constructed,
        and :meth:`setup_experiment` called with the state's start time).

        Everything is checked: the variable groups and their lengths, numbers (finite
        except inputs), the parameters (by initialising from them, so the model is
        built from the parameter values the state reports), the model's state against
        those parameters, and the clock against the FMU time ``time``.

        Raises
        ------
        ValueError
            Naming what is wrong.  The FMU layer applies states to a new twin of the
            instance, so a refused state changes nothing.
        """
        if not isinstance(state, dict) or set(state) != {"v", "initialized", "clock", "model"}:
            raise ValueError("runtime state: keys v, initialized, clock, model expected")
        v, initialized = state["v"], state["initialized"]
        if not isinstance(initialized, bool):
            raise ValueError(f"initialized = {initialized!r}; allowed: true or false")
        if not isinstance(v, dict) or set(v) != set(self.v):
            raise ValueError(f"variables: groups {sorted(self.v)} expected")
        inputs = {var.key for var in self.vars if var.causality == "input"}
        values = {}
        for k, a in v.items():
            if not isinstance(a, list) or len(a) != len(self.v[k]):
                raise ValueError(f"variables {k}: a list of {len(self.v[k])} numbers expected")
            for i, x in enumerate(a):
                if isinstance(x, bool) or not isinstance(x, (int, float)) or (k not in inputs and
                                                                              not math.isfinite(x)):
                    raise ValueError(f"variables {k}[{i + 1}] = {x!r}; allowed: a finite number")
            values[k] = [float(x) for x in a]
        for k, a in values.items():
            self.v[k][:] = a
        if not initialized:
            if state["model"] is not None or state["clock"] is not None:
                raise ValueError("a state before initialisation has no model and no clock")
            return
        if state["clock"] is None:
            raise ValueError("an initialised state needs its clock")
        before = len(self.slave.log_queue)
        if int(self.exit_initialization_mode()) > int(Fmi2Status.warning):
            msgs = [m.msg for m in list(self.slave.log_queue)[before:]]
            raise ValueError(f"its parameters are refused: {'; '.join(msgs) or 'invalid'}")
        self.load_model_state(state["model"])
        self.clock.set_state(self.clock.checked(state["clock"], time if self.CLOCKED else None))
        for k, a in values.items():      # initialising set some outputs: the state's values win
            self.v[k][:] = a
        self.check_outputs()

    def check_outputs(self) -> None:
        """Subclasses: raise ValueError if restored outputs contradict the model."""

    def base_state(self) -> dict:
        self.sync_inputs()
        return {"v": {k: list(a) for k, a in self.v.items()}, "initialized": self.initialized,
                "clock": self.clock.get_state() if self.initialized else None}

    def setup_experiment(self, start_time: float) -> None:
        self.t0 = float(start_time)

    def warn_step(self, h: float) -> None:
        if self.clock.off_period(h) and not self.clock.warned:
            self.clock.warned = True
            self.log(f"communication step {h!r} s differs from the sample period Ts = {self.clock.Ts!r} s: "
                     f"the FMU executes each sample instant k*Ts in the step and holds its output "
                     f"in between (logged once)", Fmi2Status.warning)

    def not_ready(self) -> bool:
        if not self.initialized:
            self.log("doStep called before exit_initialization_mode succeeded", Fmi2Status.error)
            return True
        return False
