"""The native controller step (``src/hs_step.c``, behind ``src/hs_controller.h``) through ctypes.

:class:`NativeController` has the methods of
:class:`~controller_fmu.core.controller.HyperstableController` that a test or a
benchmark needs (``step``, ``value``, ``diagnostics``, ``reset``, ``adapt``,
``network_params``) plus the state as one block of bytes (``block`` /
``set_block``).  The library is any shared library built from :data:`SOURCES`
(and ``hs_bench.c`` for :func:`bench_step_us`);
:func:`compile_shared` builds one with a C compiler.

Examples
--------
>>> lib = load_library(compile_shared(tmp / "libhs.so"))        # doctest: +SKIP
>>> c = NativeController(lib, ControllerConfig.default(2))      # doctest: +SKIP
>>> u = c.step([1.0, 0.5], [0.0, 0.0])                          # doctest: +SKIP
"""
from __future__ import annotations

import ctypes
import subprocess
from pathlib import Path

import numpy as np

from controller_fmu.core.config import OUTPUT_KINDS, PER_CHANNEL_FIELDS, ControllerConfig
from controller_fmu.core.settings import SETTINGS, SIGNALS, STATE
from controller_fmu.native import tables

__all__ = ["SRC_DIR", "SOURCES", "HS_MAX_CHANNELS", "VALUE_CODES", "STATE_KEYS", "HsConfig", "FIELD_KINDS",
           "HsConfigField", "config_fields", "config_to_c", "compile_shared", "load_library", "NativeController",
           "bench_step_us"]

#: The folder of the C sources.
SRC_DIR = Path(__file__).resolve().parent / "src"
#: The C sources of the controller: its settings, its block, its network, its step, its supervisor (D25),
#: the kernels for the tests, and what they use (tanh, the generator of the initial weights, locale-free
#: number formatting).
SOURCES = ("hs_config.c", "hs_block.c", "hs_network.c", "hs_step.c", "hs_supervise.c", "hs_kernels.c", "hs_math.c",
           "hs_rng.c", "hs_locale.c")
HS_MAX_CHANNELS = 64

#: hs_controller_value's signal codes (HS_<NAME>), by the names of the core's value(): settings.toml's order.
VALUE_CODES = {g.name: code for code, g in enumerate(SIGNALS)}

#: The signals' FMI types, and what their values are in Python (hs_controller_value gives doubles).
_SIGNAL_TYPES = {g.name: g.type for g in SIGNALS}
_CONV = {"Real": float, "Integer": int, "Boolean": bool}
_DTYPES = {"Real": float, "Integer": np.int64, "Boolean": bool}

#: The arrays of the block by the core's state keys (hs_controller_state_array): settings.toml's order.
STATE_KEYS = tuple(a.key for a in STATE)

_D, _I = ctypes.c_double, ctypes.c_int
_C_TYPES = {"int": _I, "bool": _I, "choice": _I, "float": _D, "seed": ctypes.c_ulonglong}


class HsConfig(ctypes.Structure):
    """``hs_config`` of ``hs_controller.h``: ``n``, then every setting of settings.toml in its order
    (the generated ``HS_SETTINGS``), per-channel ones as arrays of ``HS_MAX_CHANNELS``."""

    _fields_ = [("n", _I)] + [(s.name, _C_TYPES[s.type] * HS_MAX_CHANNELS if s.per_channel else _C_TYPES[s.type])
                              for s in SETTINGS]


#: hs_config_field's kinds (HS_FIELD_* of hs_controller.h)
FIELD_KINDS = ("int", "real", "bool", "output", "seed")


class HsConfigField(ctypes.Structure):
    """``hs_config_field`` of ``hs_controller.h``: one row of the table of the settings."""

    _fields_ = [("name", ctypes.c_char_p), ("kind", _I), ("per_channel", _I), ("offset", ctypes.c_size_t),
                ("lo", _D), ("hi", _D), ("lo_open", _I), ("hi_open", _I), ("has_off", _I), ("off", _D)]


def config_fields(lib) -> list[dict]:
    """The library's ``hs_config_fields`` table as dicts (``kind`` as a name of :data:`FIELD_KINDS`)."""
    count = _I.in_dll(lib, "hs_config_field_count").value
    table = (HsConfigField * count).in_dll(lib, "hs_config_fields")
    return [{"name": f.name.decode(), "kind": FIELD_KINDS[f.kind], "per_channel": bool(f.per_channel),
             "offset": f.offset, "lo": f.lo, "hi": f.hi, "lo_open": bool(f.lo_open), "hi_open": bool(f.hi_open),
             "off": f.off if f.has_off else None} for f in table]


def config_to_c(cfg: ControllerConfig) -> HsConfig:
    """The ``hs_config`` holding the settings of ``cfg`` (channels beyond ``n`` zero)."""
    c = HsConfig()
    for name, _ in HsConfig._fields_:
        value = getattr(cfg, name)
        if name in PER_CHANNEL_FIELDS:
            arr = getattr(c, name)
            for i, v in enumerate(value):
                arr[i] = v
        elif name == "output":
            c.output = OUTPUT_KINDS.index(value)
        else:
            setattr(c, name, int(value) if isinstance(value, bool) else value)
    return c


def compile_shared(out: Path, cc: str = "cc", extra_sources: tuple = (), flags: tuple = (),
                   src_dir: Path = SRC_DIR) -> Path:
    """Compile ``SOURCES`` (and ``extra_sources``, names in ``src_dir``) into the shared
    library ``out`` with ``cc -std=c99 -Wall -Wextra -O2 -shared -fPIC``.

    The sources include the generated ``hs_settings.h``: in the package's own ``src/`` it is
    brought up to date from ``settings.toml`` first; another ``src_dir`` (a test's copy) must
    hold its own.

    Raises
    ------
    RuntimeError
        With the compiler's output if it fails or warns.
    """
    out, src_dir = Path(out), Path(src_dir)
    if src_dir.resolve() == SRC_DIR.resolve():
        tables.write_settings_header(src_dir)
    srcs = [str(src_dir / s) for s in (*SOURCES, *extra_sources)]
    cmd = [cc, "-std=c99", "-Wall", "-Wextra", "-O2", "-shared", "-fPIC", *flags, *srcs, "-o", str(out), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0 or proc.stderr.strip():
        raise RuntimeError(f"{' '.join(cmd)} failed or warned:\n{proc.stdout}{proc.stderr}")
    return out


def load_library(path) -> ctypes.CDLL:
    """Load a library built from the controller sources, with its functions' signatures."""
    lib = ctypes.CDLL(str(path))
    P, S, C = ctypes.c_void_p, ctypes.c_size_t, ctypes.c_char_p
    PD, PC = ctypes.POINTER(_D), ctypes.POINTER(HsConfig)
    sig = {
        "hs_config_default": (None, [PC, _I]),
        "hs_config_paper": (None, [PC, _I]),
        "hs_config_check": (_I, [PC, C, S]),
        "hs_controller_size": (S, [PC]),
        "hs_controller_init": (_I, [P, S, PC, C, S]),
        "hs_controller_init_weights": (_I, [P, S, PC, PD, PD, PD, PD, C, S]),
        "hs_controller_reset": (None, [P]),
        "hs_controller_step": (_I, [P, PD, PD, PD, C, S]),
        "hs_controller_set_adapt": (None, [P, _I]),
        "hs_controller_get_adapt": (_I, [P]),
        "hs_controller_value": (_D, [P, _I, _I]),
        "hs_controller_samples": (ctypes.c_longlong, [P]),
        "hs_controller_network": (None, [P, PD, PD, PD, PD]),
        "hs_controller_validate_block": (_I, [P, S, PC, C, S]),
        "hs_controller_state_array": (PD, [P, C, ctypes.POINTER(S)]),
        "hs_controller_set_samples": (None, [P, ctypes.c_longlong]),
        "hs_kernel_rls": (None, [PD, PD, _D, _D, PD]),
        "hs_kernel_project": (None, [PD, _D, _D, _D]),
        "hs_kernel_spr_gain": (_D, [_D, _D, _D, _D, _D, _D]),
        "hs_kernel_guarded_gain": (_D, [_D, _D, _D, _D, _D, _D]),
        "hs_kernel_adapt_gains": (None, [PD, PD, PD, _D, PD]),
        "hs_kernel_adapt_gains_rate": (None, [PD, PD, PD, _D, PD, _D]),
        "hs_kernel_rate": (None, [PD, PD, _D, _D]),
        "hs_kernel_integral_rate": (None, [PD, _D, _D]),
        "hs_kernel_control_law": (_D, [_D, _D, PD, PD, _D, _D, _D]),
        "hs_kernel_integral": (_D, [_D, _D, _D, _D, _D, PD]),
        "hs_kernel_ring": (None, [PD, _D, _D, _D]),
        "hs_kernel_limit_step": (None, [PD, PD, PD, PD, PD]),
        "hs_kernel_backoff": (None, [PD, _I, _D, _D, PD]),
        "hs_kernel_reference": (_D, [PD, PD, _D, _I]),
        "hs_bench_step_us": (_D, [_I, ctypes.c_long]),
        "hs_bench_step_us_delay_max": (_D, [_I, ctypes.c_long, _I]),
    }
    for name, (res, args) in sig.items():
        fn = getattr(lib, name, None)
        if fn is None:
            continue          # hs_bench_step_us lives only in the benchmark's build
        fn.restype, fn.argtypes = res, args
    return lib


def _dptr(arr: np.ndarray):
    return arr.ctypes.data_as(ctypes.POINTER(_D))


class NativeController:
    """The C controller on a block owned by this object.

    Parameters
    ----------
    lib : ctypes.CDLL
        From :func:`load_library`.
    config : ControllerConfig, optional
        ``ControllerConfig.default(2)`` when omitted.
    weights : tuple, optional
        ``(W1, b1, W2, b2)`` initial network (``hs_controller_init_weights``);
        by default drawn from ``config.seed`` in C.

    Raises
    ------
    ValueError
        With the library's message if it refuses the settings.
    """

    def __init__(self, lib, config: ControllerConfig | None = None, weights: tuple | None = None):
        self.lib = lib
        self.config = config if config is not None else ControllerConfig.default(2)
        self.c_config = config_to_c(self.config)
        self.n = self.config.n
        size = lib.hs_controller_size(ctypes.byref(self.c_config))
        if size == 0:
            raise ValueError(self.check_message())
        self.size = size
        self._mem = (ctypes.c_double * ((size + 7) // 8))()     # 8-byte aligned
        self._msg = ctypes.create_string_buffer(512)
        if weights is None:
            rc = lib.hs_controller_init(self._mem, size, ctypes.byref(self.c_config), self._msg, 512)
        else:
            W1, b1, W2, b2 = (None if w is None else np.ascontiguousarray(w, dtype=float) for w in weights)
            self._keep = (W1, b1, W2, b2)
            ptr = [None if w is None else _dptr(w) for w in self._keep]
            rc = lib.hs_controller_init_weights(self._mem, size, ctypes.byref(self.c_config), *ptr, self._msg, 512)
        if rc:
            raise ValueError(self._msg.value.decode())
        self._u = np.zeros(self.n)
        self._r = np.zeros(self.n)
        self._y = np.zeros(self.n)

    def check_message(self) -> str:
        """hs_config_check's message for this controller's settings ('' if allowed)."""
        msg = ctypes.create_string_buffer(512)
        self.lib.hs_config_check(ctypes.byref(self.c_config), msg, 512)
        return msg.value.decode()

    def step(self, r, y) -> np.ndarray:
        """One sample; ``ValueError`` with the library's message for bad input."""
        self._r[:] = r
        self._y[:] = y
        rc = self.lib.hs_controller_step(self._mem, _dptr(self._r), _dptr(self._y), _dptr(self._u), self._msg, 512)
        if rc:
            raise ValueError(self._msg.value.decode())
        return self._u.copy()

    def value(self, name: str, i: int):
        """One signal of channel ``i`` (0-based), as the core's ``value``."""
        v = self.lib.hs_controller_value(self._mem, VALUE_CODES[name], i)
        return _CONV[_SIGNAL_TYPES[name]](v)

    def diagnostics(self) -> dict:
        """As the core's ``diagnostics()`` (``spr_ok`` as bools, ``mode`` and ``delay`` as ints)."""
        out = {}
        for g in SIGNALS[1:]:
            vals = [self.lib.hs_controller_value(self._mem, VALUE_CODES[g.name], i) for i in range(self.n)]
            out[g.name] = np.array(vals, dtype=_DTYPES[g.type])
        return out

    def reset(self) -> None:
        self.lib.hs_controller_reset(self._mem)

    @property
    def adapt(self) -> bool:
        return bool(self.lib.hs_controller_get_adapt(self._mem))

    @adapt.setter
    def adapt(self, on: bool) -> None:
        self.lib.hs_controller_set_adapt(self._mem, 1 if on else 0)

    @property
    def t(self) -> int:
        return self.lib.hs_controller_samples(self._mem)

    def network_params(self) -> tuple:
        """``(W1, b1, W2, b2)`` in the paper's form."""
        c = self.config
        W1, b1 = np.zeros((c.hidden, c.inputs)), np.zeros(c.hidden)
        W2, b2 = np.zeros((c.n, c.hidden)), np.zeros(c.n)
        self.lib.hs_controller_network(self._mem, _dptr(W1), _dptr(b1), _dptr(W2), _dptr(b2))
        return W1, b1, W2, b2

    def load_core_state(self, state: dict) -> None:
        """Write a :meth:`HyperstableController.get_state` dict of the same settings into
        the block (per-channel lists, histories, half weights, ``t``, ``adapt``), so that
        the next step starts where the Python controller stands."""
        if state.get("config") != self.config.to_dict():
            raise ValueError("state was taken from a controller with other settings (config differs)")
        for key in STATE_KEYS:
            vals = np.asarray(state[key], dtype=float).ravel()
            count = ctypes.c_size_t()
            ptr = self.lib.hs_controller_state_array(self._mem, key.encode(), ctypes.byref(count))
            if not ptr or count.value != vals.size:
                raise ValueError(f"state[{key!r}] has {vals.size} values; the block holds {count.value}")
            ctypes.memmove(ptr, vals.ctypes.data, vals.size * 8)
        self.lib.hs_controller_set_samples(self._mem, int(state["t"]))
        self.adapt = bool(state["adapt"])

    def block(self) -> bytes:
        """The whole controller block (its complete state)."""
        return ctypes.string_at(self._mem, self.size)

    def validate(self, data: bytes) -> str:
        """hs_controller_validate_block's message for ``data`` ('' if it is a block of these settings)."""
        buf = (ctypes.c_double * ((len(data) + 7) // 8 + 1))()
        ctypes.memmove(buf, data, len(data))
        msg = ctypes.create_string_buffer(512)
        rc = self.lib.hs_controller_validate_block(buf, len(data), ctypes.byref(self.c_config), msg, 512)
        return msg.value.decode() if rc else ""

    def set_block(self, data: bytes) -> None:
        """Restore a block from :meth:`block`; ``ValueError`` (nothing changed) if it is not one."""
        err = self.validate(data)
        if err:
            raise ValueError(err)
        ctypes.memmove(self._mem, data, self.size)


def bench_step_us(lib, n: int = 2, samples: int = 20000, delay_max: int | None = None) -> float:
    """``hs_bench_step_us``: microseconds per step of the default preset, timed in C; with
    ``delay_max`` that setting instead of the preset's (``hs_bench_step_us_delay_max``)."""
    fn = getattr(lib, "hs_bench_step_us", None)
    if fn is None:
        raise RuntimeError("this library has no hs_bench_step_us (build it with hs_bench.c)")
    if delay_max is None:
        return fn(n, samples)
    return lib.hs_bench_step_us_delay_max(n, samples, int(delay_max))
