"""Support of the fault suite: the FMUs of each backend, and an fmpy driver that
returns statuses instead of raising.

Every FMU is exported into a folder of this test session (the session's
``XDG_CACHE_HOME`` is a temporary folder too, see ``tests/conftest.py``).  The
``backend`` fixture runs a case for the python backend and for the native one;
the native parametrisation is skipped only while
``controller_fmu.native.export.build_native_fmu`` does not exist.
"""
from __future__ import annotations

import importlib
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from fmi_helpers import Instance

from controller_fmu.export import controller_settings, pi_settings, plant_identifier, plant_settings
from controller_fmu.fmu.build import build_fmu

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
#: fmi2StatusKind
DO_STEP_STATUS, PENDING_STATUS, LAST_SUCCESSFUL_TIME, TERMINATED = 0, 1, 2, 3


def _native_builder():
    try:
        module = importlib.import_module("controller_fmu.native.export")
    except ImportError as exc:
        return None, f"controller_fmu.native.export cannot be imported ({exc})"
    fn = getattr(module, "build_native_fmu", None)
    if fn is None:
        return None, "controller_fmu.native.export.build_native_fmu does not exist yet"
    return fn, ""


BUILDERS = {"python": build_fmu}
_native, _native_missing = _native_builder()
if _native is not None:
    BUILDERS["native"] = _native

BACKENDS = [pytest.param("python", id="python"),
            pytest.param("native", id="native",
                         marks=[pytest.mark.skipif(_native is None, reason=_native_missing)])]

SETTINGS = {
    "controller": (lambda: controller_settings(2, "default", 1.0), "HyperstableController"),
    "plant": (lambda: plant_settings("paper", 1.0), plant_identifier("paper")),
    "tank": (lambda: plant_settings("quadruple_tank", 1.0), plant_identifier("quadruple_tank")),
    "pi": (lambda: pi_settings(2), "DiscretePI"),
}


def export(backend: str, kind: str, out: Path) -> Path:
    """Export the FMU ``kind`` (a key of :data:`SETTINGS`) of ``backend`` into ``out``."""
    make, name = SETTINGS[kind]
    fmu_kind = "plant" if kind == "tank" else kind
    return BUILDERS[backend](fmu_kind, make(), out, name)


@pytest.fixture(scope="session")
def fault_fmus(tmp_path_factory):
    """``(backend, kind) -> path``, exported once per session on first use."""
    root = tmp_path_factory.mktemp("fault_fmus")
    made: dict = {}

    def get(backend: str, kind: str) -> Path:
        if (backend, kind) not in made:
            made[backend, kind] = export(backend, kind, root / f"{backend}_{kind}")
        return made[backend, kind]
    return get


@pytest.fixture(params=BACKENDS)
def backend(request):
    return request.param


class Slave(Instance):
    """One FMU instance driven through fmpy; :meth:`call` returns the fmi2Status. Extracted into a
    folder of its own (below ``workdir`` when given), removed by :meth:`free` when it made it."""

    def __init__(self, path, name="inst", logging_on=True, guid=None, workdir=None, instantiate=True):
        self._own = workdir is None
        super().__init__(path, name, logging_on, tempfile.mkdtemp(prefix="fault_", dir=workdir), guid, instantiate)

    def init(self, start=0.0, params=None):
        return super().init(params, start)

    def outputs(self):
        """Every Real output and the values of every Real variable (the observable state)."""
        names = [n for n, v in self.var.items() if v.type == "Real"]
        return dict(zip(names, self.get(*names)))

    def free(self):
        try:
            self.s.freeInstance()
        finally:
            if self._own:
                shutil.rmtree(self.dir, ignore_errors=True)


def inputs_of(slave: Slave) -> list[str]:
    return [n for n, v in slave.var.items() if v.causality == "input" and v.type == "Real"]


def drive(slave: Slave, k0: int, k1: int, seed: int = 0, h: float = 1.0) -> list:
    """Steps ``k0 .. k1 - 1`` with seeded inputs in [0.2, 1]; the outputs after each step."""
    names = inputs_of(slave)
    rng = np.random.default_rng(seed)
    U = rng.uniform(0.2, 1.0, (k1, len(names)))
    rows = []
    for k in range(k0, k1):
        slave.set_many(names, U[k])
        status = slave.call("doStep", k * h, h)
        assert status == OK, (k, status, slave.messages())
        rows.append(slave.outputs())
    return rows


@pytest.fixture
def twins(fault_fmus, tmp_path):
    """``make(backend, kind) -> (victim, twin)``: two instances stepped alike to k = 10."""
    made = []

    def make(backend, kind, steps=10):
        path = fault_fmus(backend, kind)
        pair = []
        for name in ("victim", "twin"):
            s = Slave(path, name, workdir=tmp_path).init()
            made.append(s)
            drive(s, 0, steps, seed=1)
            pair.append(s)
        return pair
    yield make
    for s in made:
        try:
            s.free()
        except Exception:  # noqa: BLE001 - freeing after a failed case must not hide it
            pass


def assert_same_future(victim: Slave, twin: Slave, k0: int, steps: int = 10):
    """The victim of a refused call behaves exactly as its undisturbed twin from k0 on."""
    a = drive(victim, k0, k0 + steps, seed=2)
    b = drive(twin, k0, k0 + steps, seed=2)
    assert a == b, "state lost: the refused call changed the instance"

