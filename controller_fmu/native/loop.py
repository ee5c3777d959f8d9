"""The compiled closed loop (``src/hs_loop.c``) through ctypes: the backend ``native`` of the scenarios.

:class:`NativeLoop` runs the native controller (or the native PI baseline) and a
plant of the registry in one C loop, in blocks of :data:`BLOCK` samples, one
ctypes call per block.  Each sample is what the co-simulation master
(``scenarios/cosim/master.py``) does with the native controller FMU and the native
plant FMU: the same order (Gauss-Seidel or Jacobi, the latter giving the plant
``u(t - 1)``), the same C code for the controller and the plant, the same
recorded columns (``time``, the controller's Real inputs ``r[i]``, ``y[i]``,
then its outputs as its interface table lists them, Booleans as 0.0 / 1.0), and
the same stop with the same message where an FMU would refuse a step.

The library is the host library of :func:`controller_fmu.native.build.host_library`
(built on first use by the compiler of the FMU library, so that both round alike),
not the FMU library, which exports the FMI functions only.

Examples
--------
>>> loop = NativeLoop(ControllerConfig.default(2), "paper", {}, Ts=1.0)   # doctest: +SKIP
>>> stop = loop.run(R, recorder.record_block)                              # doctest: +SKIP
"""
from __future__ import annotations

import ctypes
import functools
import platform
import sys
import time
from dataclasses import dataclass

import numpy as np

from controller_fmu.core.config import ControllerConfig
from controller_fmu.interface import controller_interface, pi_interface

from .build import NativeBuildError, host_library
from .ctypes_controller import HS_MAX_CHANNELS, VALUE_CODES, HsConfig, config_to_c

__all__ = ["BLOCK", "MASTERS", "HsLoopSetup", "LoopStop", "NativeLoop", "load_host_library"]

#: samples per ctypes call (a block of rows is ~4096 x 27 doubles, under 1 MB)
BLOCK = 4096
#: the master orders, as ``scenarios.cosim.master.MODES`` names them, and their codes in hs_loop.h
MASTERS = {"gauss-seidel": 0, "jacobi": 1}
HS_PLANT_MAX_PARAMS = 16
HS_LOOP_MAX_OUTPUTS = 16 * HS_MAX_CHANNELS
_STATUS = {2: "DISCARD", 3: "ERROR"}
_WHO = {1: "controller", 2: "plant"}

_D, _I = ctypes.c_double, ctypes.c_int
_DA = _D * HS_MAX_CHANNELS


class HsLoopSetup(ctypes.Structure):
    """``hs_loop_setup`` of ``hs_loop.h``."""

    _fields_ = [("controller", _I), ("master", _I), ("n", _I), ("Ts", _D), ("t0", _D), ("config", HsConfig),
                ("pi_kp", _DA), ("pi_ki", _DA), ("pi_u_min", _DA), ("pi_u_max", _DA),
                ("plant", ctypes.c_char_p), ("n_params", _I), ("params", _D * HS_PLANT_MAX_PARAMS),
                ("n_outputs", _I), ("out_code", _I * HS_LOOP_MAX_OUTPUTS),
                ("out_channel", _I * HS_LOOP_MAX_OUTPUTS)]


@functools.lru_cache(maxsize=None)
def load_host_library() -> ctypes.CDLL:
    """The host library (built when missing or stale), with the signatures of its ``hs_loop_*`` functions."""
    path = host_library()
    if path is None:
        raise NativeBuildError(f"backend = 'native' needs the host library, built on x86_64 Linux only; this is "
                               f"{sys.platform} on {platform.machine()}: use backend 'fmu'")
    lib = ctypes.CDLL(str(path))
    P, S, C, L = ctypes.c_void_p, ctypes.c_size_t, ctypes.c_char_p, ctypes.c_longlong
    PS, PD = ctypes.POINTER(HsLoopSetup), ctypes.POINTER(_D)
    sig = {"hs_loop_size": (S, [PS, C, S]), "hs_loop_init": (_I, [P, S, PS, C, S]), "hs_loop_width": (_I, [P]),
           "hs_loop_run": (L, [P, PD, L, PD]), "hs_loop_stop": (_I, [P, ctypes.POINTER(_I), PD, C, S]),
           "hs_loop_samples": (L, [P]), "hs_loop_plant_output": (None, [P, PD])}
    for name, (res, args) in sig.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = res, args
    return lib


@dataclass(frozen=True)
class LoopStop:
    """Where the loop stopped as an FMU would have refused its step.

    Attributes
    ----------
    fmu : str
        ``controller`` or ``plant`` (the master's instance names).
    status : str
        ``DISCARD`` or ``ERROR``: what the FMU's ``fmi2DoStep`` returns.
    t : float
        The communication point of the refused step.
    log : str
        The FMU's log message.
    """

    fmu: str
    status: str
    t: float
    log: str

    @property
    def message(self) -> str:
        """The master's message for the same refusal (``MasterError``)."""
        return f"FMU {self.fmu!r}: fmi2DoStep at t = {self.t:g} returned {self.status}: {self.log}"


class NativeLoop:
    """A controller and a registry plant in the compiled loop.

    Parameters
    ----------
    controller : ControllerConfig or dict
        The hyperstable controller's settings, or the PI baseline's per-channel
        ``{"kp", "ki", "u_min", "u_max"}`` lists (``controller_fmu.export.pi_settings(...)["pi"]``).
    plant : str
        A registry plant with ``n`` inputs and ``n`` outputs.
    params : dict
        Its parameters, every field of its ``Params`` dataclass in field order
        (``controller_fmu.export.plant_settings(...)["params"]``).
    Ts : float
        The sample period, the master's communication step.
    master : str
        ``gauss-seidel`` or ``jacobi``.

    Raises
    ------
    ValueError
        With the library's one-line message when it refuses the setup.
    """

    def __init__(self, controller, plant: str, params: dict, Ts: float, master: str = "gauss-seidel"):
        if master not in MASTERS:
            raise ValueError(f"master = {master!r}; allowed: {', '.join(MASTERS)}")
        self.lib = load_host_library()
        s = HsLoopSetup()
        s.master, s.Ts, s.t0 = MASTERS[master], float(Ts), 0.0
        if isinstance(controller, ControllerConfig):
            s.controller, s.n, s.config = 0, controller.n, config_to_c(controller)
            table = controller_interface(controller, Ts)
        else:
            s.controller, s.n = 1, len(controller["kp"])
            for key in ("kp", "ki", "u_min", "u_max"):
                getattr(s, f"pi_{key}")[:s.n] = [float(v) for v in controller[key]]
            table = pi_interface(s.n, controller, Ts)
        self.n = s.n
        self._plant_name = plant.encode()          # kept alive: the setup points at it
        s.plant = self._plant_name
        values = [float(v) for v in params.values()]
        if len(values) > HS_PLANT_MAX_PARAMS:
            raise ValueError(f"plant {plant}: {len(values)} parameters; at most {HS_PLANT_MAX_PARAMS}")
        s.n_params = len(values)
        s.params[:len(values)] = values
        self.columns = self._columns(table, s)
        self._setup = s
        msg = ctypes.create_string_buffer(1024)
        size = self.lib.hs_loop_size(ctypes.byref(s), msg, 1024)
        if size == 0:
            raise ValueError(msg.value.decode())
        self._mem = (_D * ((size + 7) // 8))()         # 8-byte aligned
        if self.lib.hs_loop_init(self._mem, size, ctypes.byref(s), msg, 1024):
            raise ValueError(msg.value.decode())
        self.width = self.lib.hs_loop_width(self._mem)
        #: seconds spent in the stepping loop of the last run (C blocks and recording)
        self.loop_seconds = 0.0

    def _columns(self, table, s: HsLoopSetup) -> list[str]:
        """The master's recorded columns (Real inputs, then outputs, in table order) and their codes."""
        inputs = [v.name for v in table if v.causality == "input" and v.type == "Real"]
        if inputs != [f"r[{i}]" for i in range(1, self.n + 1)] + [f"y[{i}]" for i in range(1, self.n + 1)]:
            raise ValueError(f"the controller's Real inputs are {inputs}; the native loop records r, then y")
        outputs = [v for v in table if v.causality == "output"]
        if len(outputs) > HS_LOOP_MAX_OUTPUTS:
            raise ValueError(f"{len(outputs)} controller outputs; the native loop records at most "
                             f"{HS_LOOP_MAX_OUTPUTS}")
        s.n_outputs = len(outputs)
        for j, v in enumerate(outputs):
            s.out_code[j], s.out_channel[j] = VALUE_CODES[v.key], v.channel
        return inputs + [v.name for v in outputs]

    @property
    def samples(self) -> int:
        """Samples run so far."""
        return self.lib.hs_loop_samples(self._mem)

    def plant_output(self) -> np.ndarray:
        """The plant's output now: ``y(k Ts)`` after ``k`` samples (after the last step of a run)."""
        y = np.zeros(self.n)
        self.lib.hs_loop_plant_output(self._mem, y.ctypes.data_as(ctypes.POINTER(_D)))
        return y

    def run(self, R, record_block, block: int = BLOCK, progress=None) -> LoopStop | None:
        """Run ``len(R)`` samples, handing each block of rows to ``record_block``.

        Parameters
        ----------
        R : array (samples, n)
            The reference, one row per sample.
        record_block : callable
            ``record_block(rows)``, rows an array ``(m, 1 + len(columns))``:
            ``time`` then :attr:`columns`; the array is reused by the next block.
        block : int
            Samples per call of the C loop.
        progress : callable, optional
            ``progress(done, samples)`` after each block.

        Returns
        -------
        LoopStop or None
            None when every sample ran; else where an FMU would have refused its
            step (the rows up to it were recorded, the loop runs no more).
        """
        R = np.ascontiguousarray(R, dtype=float)
        if R.ndim != 2 or R.shape[1] != self.n:
            raise ValueError(f"R has shape {R.shape}; expected (samples, {self.n})")
        steps = len(R)
        rows = np.empty((min(block, max(steps, 1)), self.width))
        out = rows.ctypes.data_as(ctypes.POINTER(_D))
        start = time.perf_counter()
        done = 0
        try:
            while done < steps:
                m = min(block, steps - done)
                got = self.lib.hs_loop_run(self._mem, R[done:].ctypes.data_as(ctypes.POINTER(_D)), m, out)
                if got:
                    record_block(rows[:got])
                done += got
                if progress is not None:
                    progress(done, steps)
                if got < m:
                    return self.stop()
            return None
        finally:
            self.loop_seconds = time.perf_counter() - start

    def stop(self) -> LoopStop | None:
        """Why the loop stopped (None while it has not)."""
        status, t, msg = _I(), _D(), ctypes.create_string_buffer(1100)
        who = self.lib.hs_loop_stop(self._mem, ctypes.byref(status), ctypes.byref(t), msg, 1100)
        if who == 0:
            return None
        return LoopStop(_WHO[who], _STATUS.get(status.value, str(status.value)), t.value,
                        msg.value.decode("utf-8", "replace"))
