"""The native controller's settings (hs_config, hs_config_fields, hs_config_check) and the
controller FMU's parameters equal the core's ControllerConfig.

The presets, every refused value with the core's message, the one table of the settings
(``hs_config_fields``: names, kinds, offsets and ranges those of ControllerConfig and of
the ctypes mirror), and a native controller FMU in fmpy: it runs with every parameter at
its start value as the core does, and each parameter reaches its setting.
"""
import ctypes
import math
import shutil

import numpy as np
import pytest

from controller_fmu.core import ControllerConfig
from controller_fmu.core.config import PER_CHANNEL_FIELDS
from controller_fmu.core.settings import SETTINGS
from controller_fmu.native import tables
from controller_fmu.native.ctypes_controller import (SRC_DIR, HsConfig, NativeController, config_fields, config_to_c,
                                                     compile_shared, load_library)


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    """The controller, its generator and the benchmark as one shared library (fails on any warning)."""
    out = tmp_path_factory.mktemp("native") / "libhs_controller.so"
    return load_library(compile_shared(out, extra_sources=("hs_bench.c",)))

# ---------------------------------------------------------------- settings
def test_presets_equal_the_cores(lib):
    for name, fn in (("default", lib.hs_config_default), ("paper", lib.hs_config_paper)):
        for n in (1, 2, 5):
            got = HsConfig()
            fn(ctypes.byref(got), n)
            want = config_to_c(ControllerConfig.preset(name, n))
            for field, _ in HsConfig._fields_:
                g, w = getattr(got, field), getattr(want, field)
                if hasattr(g, "_length_"):
                    g, w = list(g)[:n], list(w)[:n]
                assert g == w, (name, n, field)
            assert lib.hs_config_check(ctypes.byref(got), None, 0) == 0


BAD = [
    ("n", [0, 65]), ("y_lags", [0, 9]), ("u_lags", [-1, 9]), ("input_delay", [0, 9]), ("hidden", [0, 257]),
    ("eta", [-0.1, 10.5, math.nan, math.inf, 1e-300, 5e-324]), ("rho", [-1.0, 11.0]), ("train_passes", [-1, 101]),
    ("weight_init", [-0.5, 10.1]), ("f_max", [0.0, -1.0, 2e6, math.nan]), ("forgetting", [0.4, 1.2, 1e-300]),
    ("p0", [0.0, 2e12]), ("p_max", [0.0, 1e16]), ("hs_pole", [-0.1, 1.0]),
    ("a0", [1001.0, -2000.0, 1.6]), ("b0", [2e6, 20.0, -1.0, 0.04]), ("a_max", [0.0, 1001.0]),
    ("b_min", [0.0, 20.0, 1e7]), ("b_max", [2e6, 0.01]), ("sign_b", [0, 2, -2]), ("delta", [0.0, 101.0]),
    ("pole_max", [0.0, -1.0, -math.inf, math.nan]), ("kp_min", [-2e9, 20.0]), ("kp_max", [2e9, -1.0]),
    ("lam1", [-1.0, 1001.0]), ("lam2", [-1e-9]), ("lam3", [1e4]), ("lam4", [math.inf]),
    ("leakage", [1.0, -0.1]), ("dead_zone", [-1.0, 2e6]), ("normalize", [2, -1]), ("sign_projection", [3]),
    ("k3_min", [-2e9, 1.0, -0.6, -0.5, math.inf]), ("k3_max", [2e9, -1.0, 1.0, -math.inf]), ("k_scale", [0.0, -math.inf, math.nan]),
    ("k_max", [0.0, 2e9]), ("u_min", [6.0, -2e9]), ("u_max", [2e9, -6.0]), ("causal_adaptation", [2]),
    ("anti_windup", [5]), ("windup_partial", [2]), ("backoff", [0.0, 1.5, math.nan]),
    ("backoff_window", [0, 100001]), ("ref_predict", [2]), ("ref_forgetting", [0.4, 1.01]),
    ("backoff_recovery", [1.0, -0.1]), ("integral", [-0.1, 1.5, math.nan]), ("integral_leak", [1.0, -0.01]),
    ("ring_backoff", [0.0, 1.01, math.nan]), ("ring_recovery", [1.0, -0.5]),
    ("rate_boost", [0.99, 1000.5, math.nan]), ("integral_boost", [0.0, 1e4, math.inf]),
    ("reversal_excuse", [0.0, -1.0, math.nan, -math.inf]),
    ("input_max", [0.0, 2e12]), ("seed", [2**63, 2**64 - 1]),
]
PER_CHANNEL = PER_CHANNEL_FIELDS


def _edges():
    """For every setting of settings.toml, the values just outside its range (and NaN for a
    Real): the cases no hand list needs to name, so that a new setting is checked too."""
    for st in SETTINGS:
        if st.type == "bool":
            yield st.name, 2
        elif st.type in ("int", "seed"):
            low = st.low - 1 if st.low is not None and st.type == "int" else None   # the seed is unsigned in C
            yield from ((st.name, v) for v in (low,
                                               st.high + 1 if st.high is not None else None) if v is not None)
        elif st.type == "float":
            lo = None if st.low is None else (st.low if st.low_open else math.nextafter(st.low, -math.inf))
            hi = None if st.high is None else (st.high if st.high_open else math.nextafter(st.high, math.inf))
            yield from ((st.name, v) for v in (lo, hi, math.nan) if v is not None and v != st.off)


def test_the_c_settings_are_the_cores_fields_in_order_and_all_are_checked():
    from dataclasses import fields
    names = [f.name for f in fields(ControllerConfig)]
    assert [name for name, _ in HsConfig._fields_] == names
    assert {name for name, _ in _bad_cases()} == set(names) - {"output"}


def _bad_cases():
    for field, values in BAD:
        for v in values:
            yield field, v
    yield from _edges()
    yield "eta", 0.0          # rho > 0 needs eta > 0
    yield "p0", 2e4           # p0 > p_max


@pytest.mark.parametrize("field,value", list(_bad_cases()))
def test_check_refuses_what_the_core_refuses_with_its_message(lib, field, value):
    good = ControllerConfig.default(2)
    c = config_to_c(good)
    if field in PER_CHANNEL:
        getattr(c, field)[1] = value                      # the second channel
        override = {field: (getattr(good, field)[0], value)}
    else:
        setattr(c, field, value)
        override = {field: value}
    with pytest.raises(ValueError) as want:
        ControllerConfig(**override) if field == "n" else ControllerConfig.default(2, **override)
    msg = ctypes.create_string_buffer(400)
    assert lib.hs_config_check(ctypes.byref(c), msg, 400) == 1
    assert msg.value.decode() == str(want.value)
    assert lib.hs_controller_size(ctypes.byref(c)) == 0
    mem = (ctypes.c_double * 4096)()
    assert lib.hs_controller_init(mem, ctypes.sizeof(mem), ctypes.byref(c), msg, 400) == 1


def test_check_refuses_an_unknown_output_kind_naming_the_kinds(lib):
    c = config_to_c(ControllerConfig.default(2))
    c.output = 3
    msg = ctypes.create_string_buffer(400)
    assert lib.hs_config_check(ctypes.byref(c), msg, 400) == 1
    assert msg.value.decode().startswith("output = 3: allowed: bipolar, sigmoid, linear")


def test_check_accepts_the_edges_the_core_accepts(lib):
    for kw in (dict(pole_max=math.inf, k_scale=math.inf), dict(forgetting=0.5, hs_pole=0.0, leakage=0.0),
               dict(forgetting=1.0, p0=1e4, seed=2**63 - 1, k_max=1e9, input_max=1e12),
               dict(integral=0.0, integral_leak=0.0), dict(integral=1.0),
               dict(ring_backoff=1.0, ring_recovery=0.0), dict(ring_backoff=1e-9),
               dict(rate_boost=1.0, integral_boost=1000.0), dict(rate_boost=1000.0, integral_boost=1.0),
               dict(reversal_excuse=math.inf), dict(reversal_excuse=1e-300),
               dict(eta=0.0, rho=0.0, train_passes=0, u_lags=0, y_lags=8, hidden=256)):
        c = config_to_c(ControllerConfig.default(3, **kw))
        msg = ctypes.create_string_buffer(400)
        assert lib.hs_config_check(ctypes.byref(c), msg, 400) == 0, (kw, msg.value)


def test_init_refuses_too_small_or_misaligned_memory(lib):
    c = config_to_c(ControllerConfig.default(2))
    size = lib.hs_controller_size(ctypes.byref(c))
    mem = (ctypes.c_double * (size // 8 + 2))()
    msg = ctypes.create_string_buffer(300)
    assert lib.hs_controller_init(mem, size - 8, ctypes.byref(c), msg, 300) == 1
    assert b"allowed: at least" in msg.value
    assert lib.hs_controller_init(ctypes.addressof(mem) + 4, size, ctypes.byref(c), msg, 300) == 1
    assert b"aligned" in msg.value
    assert lib.hs_controller_init(mem, size, ctypes.byref(c), msg, 300) == 0


# ------------------------------------------------------- the table of the settings
def test_the_field_table_is_the_cores_fields_but_n_in_order_with_their_kinds_and_ranges(lib):
    """hs_config_fields (the one table the check and the FMI layer read) against ControllerConfig
    and the ctypes mirror of hs_config."""
    from dataclasses import fields
    from controller_fmu.core.config import BOOL_FIELDS, PER_CHANNEL_FIELDS
    from controller_fmu.native.ctypes_controller import config_fields
    table = config_fields(lib)
    assert [f["name"] for f in table] == [f.name for f in fields(ControllerConfig) if f.name != "n"]
    defaults = {f.name: f.default for f in fields(ControllerConfig)}
    for f in table:
        name = f["name"]
        assert f["offset"] == getattr(HsConfig, name).offset, name
        assert f["per_channel"] == (name in PER_CHANNEL_FIELDS), name
        kind = ("bool" if name in BOOL_FIELDS else "output" if name == "output" else "seed" if name == "seed"
                else "int" if name == "sign_b" or type(defaults[name]) is int else "real")
        assert f["kind"] == kind, name
        if kind in ("bool", "output"):
            continue
        meta = ControllerConfig.describe(name)
        assert (f["lo"], f["lo_open"], f["hi_open"], f["off"]) == \
            (meta["low"], meta["low_open"], meta["high_open"], meta["off"]), name
        assert f["hi"] == (math.inf if meta["high"] is None else float(meta["high"])), name


# ------------------------------------------------------- one declaration
EXTRA_DECLARATION = '''
[[setting]]
name = "extra_gain"
type = "float"
default = 0.25
paper = 0.5
low = 0.0
high = 1.0
decision = "test"
description = "a setting no C code names"
doc = "A setting no C code names."

[[state]]
key = "xs"
shape = ["n"]
init = "extra_gain"
decision = "test"
description = "a state array no C code names"
'''


def test_a_new_setting_and_state_array_need_no_c_edit(lib, tmp_path):
    """A setting and a per-channel state array appended to settings.toml reach the C controller
    through the generated header alone, every C source unchanged: the table of the settings, both
    presets, the check, the block (its layout, the array's reset value and state key, the
    validation), and the step's numbers stay those of the declared controller."""
    src = tmp_path / "src"
    src.mkdir()
    for p in SRC_DIR.iterdir():
        if p.suffix in (".c", ".h"):
            shutil.copy(p, src / p.name)
    toml = tmp_path / "settings.toml"
    toml.write_text(tables.SETTINGS_TOML.read_text(encoding="utf-8") + EXTRA_DECLARATION, encoding="utf-8")
    tables.write_settings_header(src, toml)
    ext = ctypes.CDLL(str(compile_shared(tmp_path / "libextra.so", src_dir=src)))
    P, S, D = ctypes.c_void_p, ctypes.c_size_t, ctypes.c_double
    ext.hs_controller_size.restype = S
    ext.hs_controller_size.argtypes = [P]
    ext.hs_controller_state_array.restype = ctypes.POINTER(D)
    ext.hs_controller_state_array.argtypes = [P, ctypes.c_char_p, ctypes.POINTER(S)]
    ext.hs_controller_step.argtypes = [P, P, P, P, ctypes.c_char_p, S]
    fields = config_fields(ext)
    assert [f["name"] for f in fields][-2:] == [SETTINGS[-1].name, "extra_gain"]
    extra = fields[-1]
    assert (extra["kind"], extra["lo"], extra["hi"], extra["per_channel"]) == ("real", 0.0, 1.0, False)
    cfg = ctypes.create_string_buffer(ctypes.sizeof(HsConfig) + 64)
    value = D.from_buffer(cfg, extra["offset"])
    ext.hs_config_paper(cfg, 2)
    assert value.value == 0.5
    ext.hs_config_default(cfg, 2)
    assert value.value == 0.25 and ext.hs_config_check(cfg, None, S(0)) == 0
    msg = ctypes.create_string_buffer(256)
    value.value = 2.0
    assert ext.hs_config_check(cfg, msg, S(256)) == 1
    assert msg.value.decode() == "extra_gain = 2.0 is out of range; allowed: [0, 1]"
    value.value = 0.25
    # the block: the array is there with its reset value, under its key; a step leaves it
    size = ext.hs_controller_size(cfg)
    mem = np.zeros(size // 8, dtype=np.float64)
    assert ext.hs_controller_init(mem.ctypes.data_as(P), S(size), cfg, msg, S(256)) == 0, msg.value
    count = S(0)
    xs = ext.hs_controller_state_array(mem.ctypes.data_as(P), b"xs", ctypes.byref(count))
    assert count.value == 2 and xs[0] == xs[1] == 0.25
    # the numbers of the declared controller, bit for bit
    ref = NativeController(lib, ControllerConfig.default(2))
    r, u = np.array([1.0, -0.5]), np.zeros(2)
    y = np.zeros(2)
    for t in range(200):
        assert ext.hs_controller_step(mem.ctypes.data_as(P), r.ctypes.data_as(P), y.ctypes.data_as(P),
                                      u.ctypes.data_as(P), msg, S(256)) == 0
        want = ref.step(r, y)
        assert u.tobytes() == want.tobytes(), t
        y = 0.8 * y + 0.3 * u
    assert xs[0] == xs[1] == 0.25
    xs[0] = 7.0
    ext.hs_controller_reset(mem.ctypes.data_as(P))
    assert xs[0] == 0.25
    assert ext.hs_controller_validate_block(mem.ctypes.data_as(P), S(size), cfg, msg, S(256)) == 0, msg.value


# -------------------------------------------------------- the controller FMU
OK, ERROR = 0, 3


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    """The native controller FMU of controller_settings(2), unpacked: (model description, folder)."""
    fmpy = pytest.importorskip("fmpy")
    from controller_fmu.export import controller_settings
    from controller_fmu.native.export import build_native_fmu
    root = tmp_path_factory.mktemp("fmu")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_CACHE_HOME", str(root / "cache"))
        path = build_native_fmu("controller", controller_settings(2), root / "out", "C")
    return fmpy.read_model_description(str(path)), fmpy.extract(str(path), unzipdir=str(root / "x"))


class _Instance:
    """One instance of the FMU in fmpy (unpacked in ``folder``, by default the fixture's), in
    initialisation mode, logging into ``log``."""

    def __init__(self, fmu, log=None, folder=None):
        from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
        self.md = fmu[0]
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.log = [] if log is None else log
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(lambda env, inst, status, cat, msg: self.log.append((status, msg.decode())))
        cb.allocateMemory, cb.freeMemory = defaultCallbacks.allocateMemory, defaultCallbacks.freeMemory
        self._cb = cb
        self.s = FMU2Slave(guid=self.md.guid, unzipDirectory=folder or fmu[1],
                           modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="c")
        self.s.instantiate(callbacks=cb, loggingOn=False)
        self.s.setupExperiment(startTime=0.0)
        self.s.enterInitializationMode()

    def set(self, name, value):
        v = self.vars[name]
        fn = {"Real": self.s.setReal, "Integer": self.s.setInteger, "Boolean": self.s.setBoolean}[v.type]
        fn([v.valueReference], [value])

    def exit_init(self):
        from fmpy.fmi1 import FMICallException
        try:
            self.s.exitInitializationMode()
            return OK
        except FMICallException as exc:
            return exc.status

    def run(self, signals):
        """u and the diagnostics after each sample of ``signals`` ((r, y) pairs), Ts = 1."""
        vr = self.vars
        ins = [vr[f"{k}[{i + 1}]"].valueReference for k in "ry" for i in range(2)]
        outs = [vr[f"{k}[{i + 1}]"].valueReference for k in ("u", "a_hat", "b_hat", "kp", "k1", "k4", "f0_hat")
                for i in range(2)]
        rows = []
        for t, (r, y) in enumerate(signals):
            self.s.setReal(ins, [*r, *y])
            self.s.doStep(float(t), 1.0)
            rows.append(self.s.getReal(outs))
        return np.array(rows)

    def free(self):
        self.s.freeInstance()


def _signals(samples=200):
    rng = np.random.default_rng(21)
    return [(rng.uniform(-4, 4, 2), rng.uniform(-3, 3, 2)) for _ in range(samples)]


def _core_run(cfg, signals):
    from controller_fmu.core import HyperstableController
    c, rows = HyperstableController(cfg), []
    for r, y in signals:
        u = c.step(r, y)
        d = c.diagnostics()
        rows.append([*u, *(x for k in ("a_hat", "b_hat", "kp", "k1", "k4", "f0_hat") for x in d[k])])
    return np.array(rows)


def _start(v):
    return {"Real": float, "Integer": int, "Boolean": lambda s: s == "true"}[v.type](v.start)


def _parameters(md):
    return [v for v in md.modelVariables if v.causality == "parameter" and v.name != "Ts"]


def test_the_fmu_runs_with_every_parameter_set_to_its_start_value_as_the_core(fmu):
    s = _Instance(fmu)
    params = _parameters(s.md)
    assert {v.name.split("[")[0] for v in params} == {f["name"] for f in _table_names()}
    for v in params:
        s.set(v.name, _start(v))
    assert s.exit_init() == OK, s.log
    got, sig = s.run(_signals()), _signals()
    s.free()
    np.testing.assert_allclose(got, _core_run(ControllerConfig.default(2), sig), rtol=1e-12, atol=1e-12)


def _table_names():
    from dataclasses import fields
    return [{"name": f.name} for f in fields(ControllerConfig) if f.name != "n"]


def _invalid(v):
    """An out-of-range value of parameter v and the core's message for it."""
    name, ch = v.name.split("[")[0], (int(v.name[:-1].split("[")[1]) - 1 if "[" in v.name else None)
    if name == "output":
        return 3, "invalid parameter: output = 3 is out of range"
    meta = ControllerConfig.describe(name)
    value = (int if v.type == "Integer" else float)(meta["low"] - 1)
    good = ControllerConfig.default(2)
    setting = value if ch is None else tuple(value if i == ch else x for i, x in enumerate(getattr(good, name)))
    with pytest.raises(ValueError) as exc:
        ControllerConfig.default(2, **{name: setting})
    return value, "invalid parameter: " + str(exc.value)


def test_each_parameter_reaches_its_setting(fmu):
    """Each non-Boolean parameter set out of range is refused at exitInitializationMode with the
    core's message for that setting (the instance stays in initialisation mode); each Boolean,
    flipped, gives the core's run with that setting flipped (and not the default run)."""
    md = fmu[0]
    sig = _signals()
    # random (r, y) make the supervisor (D25) take over, which would hide what a switch changes:
    # the Booleans are compared with it off
    default = _core_run(ControllerConfig.default(2, delay_max=0), sig)
    for v in _parameters(md):
        s = _Instance(fmu)
        if v.type == "Boolean":
            flipped = not _start(v)
            s.set(v.name, flipped)
            s.set("delay_max", 0)
            assert s.exit_init() == OK, (v.name, s.log)
            want = _core_run(ControllerConfig.default(2, delay_max=0, **{v.name: flipped}), sig)
            got = s.run(sig)
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12, err_msg=v.name)
            assert np.max(np.abs(got - default)) > 1e-6, f"{v.name}: flipping it changes nothing here"
        else:
            value, message = _invalid(v)
            s.set(v.name, value)
            assert s.exit_init() == ERROR, v.name
            assert any(message in m for st, m in s.log if st == ERROR), (v.name, message, s.log)
            s.set(v.name, _start(v))           # corrected, the instance initialises
            assert s.exit_init() == OK, (v.name, s.log)
        s.free()


def _description_rows(fmu):
    """The variable lines of the fixture FMU's description, without their value references."""
    from pathlib import Path
    from controller_fmu.native.export import DESCRIPTION_FILE
    lines = (Path(fmu[1]) / "resources" / DESCRIPTION_FILE).read_text().splitlines()
    at = next(i for i, ln in enumerate(lines) if ln.startswith("variables "))
    return [ln.split(" ", 1)[1] for ln in lines[at + 1:at + 1 + int(lines[at].split()[1])]]


def _edited_description(fmu, tmp_path, edit):
    """A copy of the unpacked FMU whose resources/hyperstable_native.txt has its variable
    lines replaced by edit(lines), renumbered: the folder."""
    import shutil
    from pathlib import Path
    from controller_fmu.native.export import DESCRIPTION_FILE
    folder = tmp_path / "edited"
    shutil.copytree(fmu[1], folder)
    path = Path(folder) / "resources" / DESCRIPTION_FILE
    lines = path.read_text().splitlines()
    at = next(i for i, ln in enumerate(lines) if ln.startswith("variables "))
    count = int(lines[at].split()[1])
    rows = edit([ln.split(" ", 1)[1] for ln in lines[at + 1:at + 1 + count]])
    out = lines[:at] + [f"variables {len(rows)}"] + [f"{k} {row}" for k, row in enumerate(rows)] + \
        lines[at + 1 + count:]
    path.write_text("\n".join(out) + "\n")
    return str(folder)


def _vr(rows, name):
    return next(k for k, r in enumerate(rows) if r.split()[3] == name)


def _swap(rows, a, b):
    rows = list(rows)
    i, j = _vr(rows, a), _vr(rows, b)
    rows[i], rows[j] = rows[j], rows[i]
    return rows


def _article(word):
    """'an' before a vowel, else 'a' (the C message's article before the type of the last setting)."""
    return "an" if word[0] in "AEIOU" else "a"


def _retype(rows, name, typ):
    return [" ".join([typ] + r.split()[1:]) if r.split()[3] == name else r for r in rows]


# (what, edit(rows), message(rows)): the one-line message names the first variable that differs from
# the generated layout (its value reference) and what the layout has there
LAYOUT_CASES = [
    ("missing", lambda rows: [r for r in rows if r.split()[3] != "backoff"],
     lambda rows: f"variable backoff_window (value reference {_vr(rows, 'backoff')}) differs from this library's "
                  f"layout, which has backoff (a Real parameter) there"),
    ("missing channel", lambda rows: [r for r in rows if r.split()[3] != "lam4[2]"],
     lambda rows: f"variable leakage (value reference {_vr(rows, 'lam4[2]')}) differs from this library's layout, "
                  f"which has lam4[2] (a Real parameter) there"),
    ("twice", lambda rows: rows + [next(r for r in rows if r.split()[3] == "ref_forgetting")],
     lambda rows: f"variable ref_forgetting (value reference {len(rows)}) is unknown to this library: its layout "
                  f"ends after {len(rows)} variables"),
    ("truncated", lambda rows: rows[:-1],
     lambda rows: f"the description ends after {len(rows) - 1} variables; this library expects "
                  f"{rows[-1].split()[3]} ({_article(rows[-1].split()[0])} {rows[-1].split()[0]} parameter) "
                  f"at value reference {len(rows) - 1}"),
    ("swapped", lambda rows: _swap(rows, "integral", "integral_leak"),
     lambda rows: f"variable integral_leak (value reference {_vr(rows, 'integral')}) differs from this library's "
                  f"layout, which has integral (a Real parameter) there"),
    ("swapped channels", lambda rows: _swap(rows, "u[1]", "u[2]"),
     lambda rows: f"variable u[2] (value reference {_vr(rows, 'u[1]')}) differs from this library's layout, "
                  f"which has u[1] (a Real output) there"),
    ("retyped", lambda rows: _retype(rows, "hidden", "Real"),
     lambda rows: f"variable hidden (value reference {_vr(rows, 'hidden')}) differs from this library's layout, "
                  f"which has hidden (an Integer parameter) there"),
]


@pytest.mark.parametrize("what,edit,message", LAYOUT_CASES, ids=[c[0] for c in LAYOUT_CASES])
def test_a_description_that_is_not_the_generated_layout_is_refused_naming_the_first_variable_that_differs(
        fmu, tmp_path, what, edit, message):
    log = []
    with pytest.raises(Exception):
        _Instance(fmu, log, _edited_description(fmu, tmp_path, edit))
    rows = _description_rows(fmu)
    message = message(rows)
    assert any(message in m for st, m in log if st == ERROR), (what, log)


def test_a_library_whose_generated_layout_disagrees_with_its_settings_table_refuses_every_controller(fmu, tmp_path):
    """The layout (generated from ControllerConfig) and hs_config_fields (the C settings table) must
    list the settings in one order: a library compiled with two of them swapped in its layout
    refuses to instantiate, naming the first setting where they part."""
    import dataclasses
    import shutil
    import subprocess
    from pathlib import Path
    from controller_fmu.native import vrmap
    from controller_fmu.native.build import fmi2_include_dir
    groups = vrmap.layouts()
    ctrl = groups["controller"]
    i = next(k for k, g in enumerate(ctrl) if g.key == "integral")
    ctrl[i], ctrl[i + 1] = dataclasses.replace(ctrl[i + 1]), dataclasses.replace(ctrl[i])
    folder = Path(tmp_path / "swapped")
    shutil.copytree(fmu[1], folder)
    (folder / "sources" / vrmap.LAYOUT_HEADER).write_text(vrmap.layout_header(groups))
    lib = folder / "binaries" / "linux64" / f"{fmu[0].coSimulation.modelIdentifier}.so"
    cc = shutil.which("cc") or shutil.which("gcc")
    subprocess.run([cc, "-shared", "-fPIC", "-std=c99", "-O2", f"-I{fmi2_include_dir()}", "-o", str(lib),
                    *sorted(map(str, (folder / "sources").glob("*.c"))), "-lm"], check=True)
    log = []
    with pytest.raises(Exception):
        _Instance(fmu, log, str(folder))
    assert (ERROR, "fmi2Instantiate: this library's value-reference layout disagrees with its settings table at "
                   "integral_leak") in log, log
