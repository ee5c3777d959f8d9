"""A scenario as a self-contained system of three FMUs, for other tools.

``reference`` (the scenario's reference samples, exported as an FMU of their
own) -> ``controller`` <-> ``plant``.  The same wiring serves our master, an
SSP archive (``hyperstable export ssp``) and libcosim (Open Simulation
Platform), so that their runs can be compared sample by sample.

In a Jacobi master (libcosim, fmpy's ``simulate_ssp``) every FMU steps on the
exchange of the previous step: the controller gets ``r(t)`` and ``y(t)`` as it
should, and the plant gets ``u(t-1)``: one sample of extra delay against the
discrete loop, which the controller's ``input_delay = 2`` accounts for (with the
paper's ``d = 1`` the paper loop ends in a limit cycle at the output limits).  In Gauss-Seidel order the reference FMU must step last (it
outputs ``r(t+1)`` after the step that starts at ``t``).

A plant FMU of the user's (:mod:`scenarios.cosim.user_plant`) takes the plant's
place as it is, wired by its own variable names; other tools step it at the
system step ``Ts`` (a ``plant.step`` below ``Ts`` needs our master).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from fmpy import read_model_description

from controller_fmu.core import DIAGNOSTIC_NAMES
from controller_fmu.export import cached_fmu, controller_settings, plant_identifier, plant_settings

from ..cosim.loop import ResultTable
from ..cosim.master import Connection
from .runner import controller_config
from .spec import Scenario

__all__ = ["system_fmus", "system_connections", "run_libcosim"]

def system_fmus(sc: Scenario, seed: int = 0, variant: str = "default", input_delay: int = 2,
                fmu_backend: str = "native") -> dict:
    """Paths of the three FMUs (from the export cache) of scenario ``sc``.

    The controller is exported with ``input_delay = 2`` by default: the tools this
    system is for (libcosim, fmpy's ``simulate_ssp``) are Jacobi masters, which add
    one sample between ``u`` and the plant.
    """
    cfg = controller_config(sc, variant, seed).replace(input_delay=input_delay)
    settings = controller_settings(sc.n, "default", sc.Ts)
    settings["config"], settings["preset"] = cfg.to_dict(), variant
    R = sc.reference(seed)
    ref_settings = {"table": R.tolist(), "Ts": float(sc.Ts),
                    "description": f"reference signals of scenario {sc.name} (seed {seed})"}
    plant = sc.plant_fmu.path if sc.plant_fmu is not None else cached_fmu(
        "plant", plant_settings(sc.plant, sc.Ts, sc.plant_params), plant_identifier(sc.plant), fmu_backend)
    return {
        "reference": cached_fmu("reference", ref_settings, "Reference", fmu_backend),
        "controller": cached_fmu("controller", settings, "HyperstableController", fmu_backend),
        "plant": plant,
    }


def system_connections(n: int, plant_inputs=None, plant_outputs=None) -> list:
    """``reference.r -> controller.r``, ``plant.y -> controller.y``, ``controller.u -> plant.u``.

    Parameters
    ----------
    n : int
        Number of channels.
    plant_inputs, plant_outputs : sequence of str, optional
        The plant's variables driven by ``u[i]`` and fed back as ``y[i]``
        (``Scenario.plant_inputs``/``plant_outputs``); default ``u[i]``, ``y[i]``.
    """
    ins = list(plant_inputs) if plant_inputs is not None else [f"u[{i}]" for i in range(1, n + 1)]
    outs = list(plant_outputs) if plant_outputs is not None else [f"y[{i}]" for i in range(1, n + 1)]
    if len(ins) != n or len(outs) != n:
        raise ValueError(f"n = {n} channels but {len(ins)} plant input(s) and {len(outs)} plant output(s)")
    out = [Connection("reference", f"r[{i}]", "controller", f"r[{i}]") for i in range(1, n + 1)]
    out += [Connection("plant", name, "controller", f"y[{i}]") for i, name in enumerate(outs, 1)]
    out += [Connection("controller", f"u[{i}]", "plant", name) for i, name in enumerate(ins, 1)]
    return out


def run_libcosim(sc: Scenario, seed: int = 0, steps: int | None = None, fmus: dict | None = None,
                 ssp: Path | None = None) -> ResultTable:
    """Run the scenario's system in libcosim (directly wired, or from an SSP file).

    Returns one row per step: the controller's outputs after the step (``u``
    and the diagnostics) and the plant's outputs after it (``plant.<name>``,
    named as in the plant FMU).  A user plant FMU's ``start`` values are given
    to libcosim as initial values (an SSP file carries them as bindings).
    """
    from libcosimpy import CosimConstants
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave
    steps = sc.samples if steps is None else steps
    step_ns = int(round(sc.Ts * 1e9))
    _refuse_fmi3(list((fmus or {}).values()) + ([sc.plant_fmu.path] if sc.plant_fmu is not None else []))
    if ssp is not None:
        ex = CosimExecution.from_ssp_file(str(Path(ssp).resolve()), step_size=step_ns)
        index = {name: ex.slave_index_from_instance_name(name) for name in ("reference", "controller", "plant")}
    else:
        fmus = fmus or system_fmus(sc, seed)
        ex = CosimExecution.from_step_size(step_size=step_ns)
        index = {name: ex.add_local_slave(CosimLocalSlave(fmu_path=str(Path(p).resolve()), instance_name=name))
                 for name, p in fmus.items()}
    described = {name: ex.slave_variables(i) for name, i in index.items()}
    vrs = {name: {v.name.decode(): v.reference for v in vs} for name, vs in described.items()}
    if sc.plant_fmu is not None and sc.plant_fmu.substeps > 1:
        raise ValueError(f"{sc.path}: plant.step = {sc.plant_fmu.step!r}: libcosim steps every FMU at "
                         f"Ts = {sc.Ts:g}; a plant step below Ts runs in `hyperstable simulate` only")
    if ssp is None:
        if sc.plant_fmu is not None:
            _initial_values(ex, index["plant"], sc.plant_fmu)
        for c in system_connections(sc.n, sc.plant_inputs, sc.plant_outputs):
            status = ex.connect_real_variables(index[c.src_fmu], vrs[c.src_fmu][c.src_var],
                                               index[c.dst_fmu], vrs[c.dst_fmu][c.dst_var])
            if status != CosimConstants.success:
                raise RuntimeError(f"libcosim refused the connection {c}")
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    real = CosimVariableType.REAL.value
    ctrl_names = [v.name.decode() for v in described["controller"]     # u and the Real diagnostics
                  if v.name.decode().split("[")[0] in ("u", *DIAGNOSTIC_NAMES) and v.type == real]
    plant_names = list(sc.plant_outputs)
    rows = []
    for k in range(steps):
        if not ex.step():
            raise RuntimeError(f"libcosim failed at step {k}")
        cu = obs.last_real_values(index["controller"], [vrs["controller"][n] for n in ctrl_names])
        py = obs.last_real_values(index["plant"], [vrs["plant"][n] for n in plant_names])
        rows.append([(k + 1) * sc.Ts] + list(cu) + list(py))
    data = np.array(rows, dtype=float)
    cols = {"time": data[:, 0]}
    for j, name in enumerate(ctrl_names):
        cols[name] = data[:, 1 + j]
    for j, name in enumerate(plant_names):
        cols[f"plant.{name}"] = data[:, 1 + len(ctrl_names) + j]
    return ResultTable(cols)


def _refuse_fmi3(paths) -> None:
    """libcosim (libcosimpy 0.0.6) loads FMI 1.0/2.0 only: an FMI 3.0 FMU crashes the process (SIGSEGV)."""
    for path in paths:
        version = read_model_description(str(path)).fmiVersion
        if str(version).startswith("3"):
            raise ValueError(f"{Path(path).name} is an FMI {version} FMU; libcosim runs FMI 1.0 and 2.0 FMUs only "
                             f"(run the scenario with `hyperstable simulate`)")


def _initial_values(ex, index: int, plant) -> None:
    """A user plant FMU's ``start`` values as libcosim initial values."""
    variables = {v.name: v for v in read_model_description(str(plant.path)).modelVariables}
    setter = {"Real": ex.real_initial_value, "Integer": ex.integer_initial_value,
              "Enumeration": ex.integer_initial_value, "Boolean": ex.boolean_initial_value,
              "String": ex.string_initial_value}
    for name, value in plant.start.items():
        v = variables[name]
        if not setter[v.type](index, v.valueReference, value):
            raise RuntimeError(f"libcosim refused the initial value {name} = {value!r} of the plant")
