"""The native plant sources compiled into one test library and declared for ctypes.

Shared by tests/test_native_plants.py and tests/test_native_zoo.py: the plant sources
(``hs_plants.c``, ``hs_plant_small.c``, ``hs_plant_zoo.c``, ``hs_plant_zoo2.c``, the generator
``hs_rng.c`` the noisy plant draws from, and the table hs_plant_table.h generated from
plants/plants.toml) are compiled with ``-pedantic -Werror`` into
one shared library, whose functions get their signatures here.
"""
import ctypes
import shutil
import subprocess
from pathlib import Path

import numpy as np

from controller_fmu.native import build as nb

SRC = Path(__file__).resolve().parents[1] / "controller_fmu" / "native" / "src"
FILES = ("hs_plants.c", "hs_plant_small.c", "hs_plant_zoo.c", "hs_plant_zoo2.c", "hs_rng.c", "hs_locale.c")
D = ctypes.POINTER(ctypes.c_double)
MSG = 512


class Info(ctypes.Structure):
    """``hs_plant_info`` of hs_plants.h."""

    _fields_ = [("name", ctypes.c_char_p), ("n_u", ctypes.c_int), ("n_y", ctypes.c_int),
                ("discrete", ctypes.c_int), ("n_params", ctypes.c_int),
                ("param_names", ctypes.POINTER(ctypes.c_char_p)), ("param_low", D), ("param_high", D),
                ("param_default", D), ("class_name", ctypes.c_char_p), ("params_class", ctypes.c_char_p)]


def arr(values):
    """``values`` as a ctypes array of doubles (at least one element)."""
    values = [float(v) for v in values]
    return (ctypes.c_double * max(len(values), 1))(*values)


class CPlant:
    """A C plant block driven like a plants.base.Plant.

    ``params``: a list in the plant's parameter order, or a dict of some parameters
    (the others keep their defaults), or None for the defaults.
    """

    def __init__(self, lib, name, params=None, Ts=1.0):
        self.lib, self.info = lib, lib.hs_plant_find(name.encode())
        assert self.info, name
        info = self.info.contents
        self.n_y = info.n_y
        self.mem = ctypes.create_string_buffer(lib.hs_plant_size(self.info))
        self.msg = ctypes.create_string_buffer(MSG)
        values = {info.param_names[i].decode(): info.param_default[i] for i in range(info.n_params)}
        if isinstance(params, dict):
            unknown = set(params) - set(values)
            assert not unknown, unknown
            values.update(params)
        elif params is not None:
            values = dict(zip(values, params))
        self.rc = lib.hs_plant_init(self.mem, len(self.mem), self.info, arr(values.values()), Ts, self.msg, MSG)

    @property
    def y(self):
        y = arr([0.0] * self.n_y)
        self.lib.hs_plant_output(self.mem, y)
        return np.array(y[:self.n_y])

    def step(self, u, dt=1.0):
        rc = self.lib.hs_plant_step(self.mem, arr(u), dt, self.msg, MSG)
        return rc, self.msg.value.decode()

    def validate(self, raw=None):
        buf = self.mem if raw is None else ctypes.create_string_buffer(bytes(raw), len(raw))
        rc = self.lib.hs_plant_validate_block(buf, len(self.mem), self.info, self.msg, MSG)
        return rc, self.msg.value.decode()


def _signatures() -> dict:
    P, S, C, I, LL = ctypes.c_void_p, ctypes.c_size_t, ctypes.c_char_p, ctypes.c_int, ctypes.c_longlong
    return {
        "hs_plant_find": (ctypes.POINTER(Info), [C]),
        "hs_plant_at": (ctypes.POINTER(Info), [I]),
        "hs_plant_count": (I, []),
        "hs_plant_size": (S, [P]),
        "hs_plant_init": (I, [P, S, P, D, ctypes.c_double, C, S]),
        "hs_plant_output": (None, [P, D]),
        "hs_plant_step": (I, [P, D, ctypes.c_double, C, S]),
        "hs_plant_samples": (LL, [P]),
        "hs_plant_validate_block": (I, [P, S, P, C, S]),
        "hs_pi_size": (S, [I]),
        "hs_pi_init": (I, [P, S, I, D, D, D, D, C, S]),
        "hs_pi_step": (I, [P, D, D, D, C, S]),
        "hs_pi_output": (None, [P, D, D]),
        "hs_pi_validate_block": (I, [P, S, I, C, S]),
        "hs_ref_size": (S, [I, LL]),
        "hs_ref_init": (I, [P, S, I, LL, D, C, S]),
        "hs_ref_output": (None, [P, LL, D]),
        "hs_ref_validate_block": (I, [P, S, C, S]),
        "hs_pass_size": (S, [I]),
        "hs_pass_init": (I, [P, S, I, I, ctypes.POINTER(I), C, S]),
        "hs_pass_output": (None, [P, D, D]),
        "hs_pass_validate_block": (I, [P, S, C, S]),
        "hs_repr_double": (None, [C, S, ctypes.c_double]),
    }


def plant_library(folder: Path) -> ctypes.CDLL:
    """Compile the plant sources into ``folder/libhsplants.so`` (any warning fails) and load it;
    the generated plant table (hs_plant_table.h) is brought up to date first."""
    nb.write_plant_table(SRC)
    cc = shutil.which("cc") or shutil.which("gcc")
    out = Path(folder) / "libhsplants.so"
    subprocess.run([cc, "-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-pedantic", "-Werror",
                    "-fPIC", "-shared", "-o", str(out)] + [str(SRC / f) for f in FILES] + ["-lm"],
                   check=True, capture_output=True)
    lib = ctypes.CDLL(str(out))
    for name, (res, args) in _signatures().items():
        f = getattr(lib, name)
        f.restype, f.argtypes = res, args
    return lib
