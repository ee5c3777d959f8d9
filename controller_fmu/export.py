"""``hyperstable export`` and the export API: controller, plant and PI baseline FMUs.

Two backends write the same interface (names, value references, start values):

``native`` (the default)
    Self-contained C: the controller step and the plants compiled for linux64,
    win64 and darwin64, plus ``sources/``; needs nothing on the target machine
    (:mod:`controller_fmu.native`).
``python``
    The pythonfmu FMU: the Python core running in the Python the FMU was exported
    with (:mod:`controller_fmu.fmu`).

:func:`build` writes an FMU of either backend, :func:`cached_fmu` takes it from the
cache of :mod:`controller_fmu.cache`.  The native backend also writes FMI 3.0 (``fmi=3``,
``--fmi 3``; with ``clock``, ``--clock``: the controller's clocked variant); the python
backend writes FMI 2.0 only.
"""
from __future__ import annotations

import sys
import zipfile
from dataclasses import asdict, fields
from pathlib import Path
from xml.etree import ElementTree

import plants
from controller_fmu.assignments import export_overrides
from controller_fmu.cache import cached, python_environment
from controller_fmu.commands import add_command
from controller_fmu.core import PRESETS, ControllerConfig
from controller_fmu.fmu.build import build_fmu, settings_key
from controller_fmu.interface import fmi3_groups, table_for
from controller_fmu.native.build import source_files
from controller_fmu.native.export import build_native_fmu, native_guid
from controller_fmu.native.fmi3 import TYPES as FMI3_TYPES
from controller_fmu.variables import ts_error

__all__ = ["export_controller", "export_plant", "export_pi", "controller_settings", "plant_settings",
           "pi_settings", "plant_identifier", "add_parser", "build", "cached_fmu", "BACKENDS"]

DEFAULT_CONTROLLER_NAME = "HyperstableController"
#: The FMU backends, the default first.
BACKENDS = ("native", "python")
#: The FMI versions the export writes, the default first (3: native backend only).
FMI_VERSIONS = (2, 3)


def _check_backend(backend: str) -> None:
    if backend not in BACKENDS:
        raise ValueError(f"backend = {backend!r} is unknown; allowed: {', '.join(BACKENDS)}")


def _check_fmi(backend: str, fmi: int) -> None:
    if fmi not in FMI_VERSIONS:
        raise ValueError(f"fmi = {fmi!r} is unknown; allowed: {', '.join(map(str, FMI_VERSIONS))}")
    if fmi != 2 and backend != "native":
        raise ValueError(f"fmi = {fmi}: the {backend} backend writes FMI 2.0 only; allowed with fmi = 3: "
                         f"backend = native")


def build(kind: str, settings: dict, out, model_identifier: str, backend: str = "native", fmi: int = 2,
          clock: bool = False) -> Path:
    """Write ``out/<model_identifier>.fmu`` of ``kind`` (controller, plant, pi, reference,
    passthrough) with the export ``settings``, by ``backend``, for FMI ``fmi`` (2 or 3; 3 with
    ``clock``: the controller's clocked variant)."""
    _check_backend(backend)
    _check_fmi(backend, fmi)
    if backend == "native":
        return build_native_fmu(kind, settings, out, model_identifier, fmi, clock)
    return build_fmu(kind, settings, out, model_identifier)


def cached_fmu(kind: str, settings: dict, model_identifier: str, backend: str = "native", fmi: int = 2,
               clock: bool = False) -> Path:
    """The FMU of :func:`build` from the cache (built there first when missing or damaged).

    The key holds the settings, kind, identifier, backend and the digest of the code
    the FMU is made of; for the python backend also the Python environment.
    """
    _check_backend(backend)
    _check_fmi(backend, fmi)
    full = dict(settings, kind=kind, model_identifier=model_identifier)
    if backend == "native":
        key = {"backend": "native", "guid": native_guid(kind, settings, model_identifier, source_files(), fmi, clock)}
    else:
        key = {"backend": "python", "code": settings_key(full), "env": python_environment()}
    return cached(dict(key, settings=full), model_identifier,
                  lambda folder: build(kind, settings, folder, model_identifier, backend, fmi, clock))


def controller_settings(channels: int = 2, preset: str = "default", Ts: float = 1.0,
                        overrides: dict | None = None) -> dict:
    """Export settings of the controller FMU (validated)."""
    config = ControllerConfig.preset(preset, channels, **(overrides or {}))
    _check_Ts(Ts)
    return {"config": config.to_dict(), "Ts": float(Ts), "preset": preset,
            "description": f"Hyperstable neural-network adaptive decoupling controller, "
                           f"{channels} channel(s), preset {preset}"}


def plant_settings(plant: str, Ts: float = 1.0, params: dict | None = None) -> dict:
    """Export settings of a plant FMU (validated)."""
    cls = plants.get(plant)
    _check_Ts(Ts)
    known = [f.name for f in fields(cls.Params)]
    unknown = sorted(set(params or {}) - set(known))
    if unknown:
        raise ValueError(f"plant {plant}: unknown parameter(s) {', '.join(unknown)}; allowed: {', '.join(known)}")
    p = cls(**(params or {})).params    # validates the parameters
    doc = (sys.modules[cls.__module__].__doc__ or plant).strip().splitlines()[0]
    return {"plant": plant, "params": asdict(p), "Ts": float(Ts), "description": doc}


def pi_settings(channels: int = 2, kp=0.5, ki=0.3, u_min=-5.0, u_max=5.0, Ts: float = 1.0) -> dict:
    """Export settings of the discrete PI baseline FMU."""
    _check_Ts(Ts)

    def per(v):
        return [float(x) for x in (v if isinstance(v, (list, tuple)) else [v] * channels)]
    return {"n": channels, "pi": {"kp": per(kp), "ki": per(ki), "u_min": per(u_min), "u_max": per(u_max)},
            "Ts": float(Ts), "description": f"Discrete PI baseline, {channels} channel(s)"}


def export_controller(out=".", channels: int = 2, preset: str = "default",
                      name: str = DEFAULT_CONTROLLER_NAME, Ts: float = 1.0,
                      overrides: dict | None = None, backend: str = "native", fmi: int = 2,
                      clock: bool = False) -> Path:
    """Write the controller FMU; start values of its parameters come from the preset.

    Parameters
    ----------
    out : path
        Folder for ``<name>.fmu``.
    channels : int
        Number of channels ``N`` (``r[1..N]``, ``y[1..N]``, ``u[1..N]``).
    preset : str
        ``default`` or ``paper``.
    name : str
        Model identifier and file name.
    Ts : float
        Start value of the sample period (``DefaultExperiment`` step size).
    overrides : dict, optional
        ``ControllerConfig`` fields that replace the preset's values.
    backend : str
        ``native`` (default) or ``python``.
    fmi : int
        2 (FMI 2.0, default) or 3 (FMI 3.0: arrays, ``fixedInternalStepSize``; native only).
    clock : bool
        With ``fmi = 3``: the variant whose samples follow a periodic input clock.

    Returns
    -------
    Path
    """
    return build("controller", controller_settings(channels, preset, Ts, overrides), out, name, backend,
                 fmi, clock)


def export_plant(plant: str, out=".", name: str | None = None, Ts: float = 1.0,
                 params: dict | None = None, backend: str = "native", fmi: int = 2) -> Path:
    """Write a plant FMU (any plant of the registry), for FMI ``fmi`` (2 or 3)."""
    return build("plant", plant_settings(plant, Ts, params), out, name or plant_identifier(plant), backend,
                 fmi)


def export_pi(out=".", channels: int = 2, kp=0.5, ki=0.3, u_min=-5.0, u_max=5.0,
              name: str = "DiscretePI", Ts: float = 1.0, backend: str = "native") -> Path:
    """Write the discrete PI baseline FMU (same interface as the controller)."""
    return build("pi", pi_settings(channels, kp, ki, u_min, u_max, Ts), out, name, backend)


def _check_Ts(Ts: float) -> None:
    bad = ts_error(Ts)
    if bad:
        raise ValueError(bad)


def plant_identifier(plant: str) -> str:
    """The default model identifier of a plant FMU."""
    return "Plant_" + "".join(part.capitalize() for part in plant.replace("-", "_").split("_"))


# ------------------------------------------------------------------------- CLI
def add_parser(sub):
    """Register ``export controller|plant``; returns the group, for the layers above to extend."""
    p = sub.add_parser("export", help="export the controller or a plant as an FMI 2.0 or 3.0 co-simulation FMU")
    what = p.add_subparsers(title="what", metavar="WHAT")
    c = add_command(what, "controller", _export_controller, "the hyperstable controller FMU")
    c.add_argument("--channels", type=int, default=2, help="number of channels N (default 2)")
    c.add_argument("--preset", choices=PRESETS, default="default")
    _add_export_options(c, DEFAULT_CONTROLLER_NAME,
                        "start value of a controller setting, e.g. --set eta=0.1 --set lam1=[0.4,0.5] (repeatable)")
    c.add_argument("--clock", action="store_true",
                   help="with --fmi 3: sample on a periodic input Clock (interval Ts) in Event Mode, for "
                        "importers that make it a discrete sample time (Simulink)")
    pl = add_command(what, "plant", _export_plant, "a plant of the registry")
    pl.add_argument("plant", nargs="?", help="plant name (see --list)")
    pl.add_argument("--list", action="store_true", help="list the plants")
    _add_export_options(pl, None, "start value of a plant parameter, e.g. --set b1=0.4 (repeatable)")
    p.set_defaults(execute=lambda args: p.print_help() or 0)
    return what


def _add_export_options(parser, name_default: str | None, set_help: str) -> None:
    """The options ``export controller`` and ``export plant`` share: --name, --Ts, --out, --set,
    --backend, --fmi, --force."""
    parser.add_argument("--name", default=name_default, help="model identifier / file name")
    parser.add_argument("--Ts", type=float, default=1.0, help="sample period in seconds (default 1)")
    parser.add_argument("--out", default=".", help="output folder")
    parser.add_argument("--set", action="append", metavar="NAME=VALUE", help=set_help)
    parser.add_argument("--backend", choices=BACKENDS, default="native",
                        help="native: self-contained C for linux64, win64, darwin64 (default); python: the "
                             "pythonfmu FMU, which needs the exporting Python at run time")
    parser.add_argument("--fmi", type=int, choices=FMI_VERSIONS, default=2,
                        help="FMI version: 2 (default) or 3 (arrays r, y, u; fixedInternalStepSize = Ts; "
                             "native backend only)")
    parser.add_argument("--force", action="store_true", help="replace an existing FMU even of another interface")


def _export_controller(args) -> int:
    """Write the hyperstable controller as an FMI 2.0 co-simulation FMU (inputs r and y, output u),
    native by default (no Python needed where it runs), or on the python backend."""
    if not 1 <= args.channels <= 64:
        raise ValueError(f"--channels = {args.channels}: allowed: 1 .. 64")
    overrides = export_overrides(args.set, "controller")
    if args.clock and args.fmi != 3:
        raise ValueError(f"--clock needs --fmi 3 (FMI 2.0 has no clocks); got --fmi {args.fmi}")
    _check_fmi(args.backend, args.fmi)
    settings = controller_settings(args.channels, args.preset, args.Ts, overrides)
    target = Path(args.out) / f"{args.name}.fmu"
    check_overwrite(target, table_for(dict(settings, kind="controller")), args.force, args.fmi)
    print(export_controller(args.out, args.channels, args.preset, args.name, args.Ts, overrides, args.backend,
                            args.fmi, args.clock))
    return 0


def _export_plant(args) -> int:
    """Write a plant of the registry as an FMI 2.0 co-simulation FMU (input u, output y); --list
    names them."""
    if args.list:
        for name in plants.names():
            doc = (plants.get(name).__doc__ or "").strip().splitlines()[0]
            print(f"{name:14s} {doc}")
        return 0
    if not args.plant:
        raise ValueError(f"export plant: NAME is missing; allowed: {', '.join(plants.names())} (--list describes them)")
    params = export_overrides(args.set, "plant")
    settings = plant_settings(args.plant, args.Ts, params)
    _check_fmi(args.backend, args.fmi)
    name = args.name or plant_identifier(args.plant)
    check_overwrite(Path(args.out) / f"{name}.fmu", table_for(dict(settings, kind="plant")), args.force, args.fmi)
    print(export_plant(args.plant, args.out, name, args.Ts, params, args.backend, args.fmi))
    return 0


def check_overwrite(target: Path, table: list, force: bool, fmi: int = 2) -> None:
    """Refuse to replace ``target`` by an FMU of another interface unless ``force``.

    Re-exporting an FMU with the same variables (names and types, in order; FMI 3.0:
    its arrays, the clock aside) replaces it silently; a different interface (another
    channel count, another plant, another FMI version) would break whatever is wired
    to the file, so it needs ``--force``.
    """
    if force or not target.exists():
        return
    try:
        with zipfile.ZipFile(target) as z:
            root = ElementTree.fromstring(z.read("modelDescription.xml"))
        if root.get("fmiVersion") == "3.0":
            old = [(sv.get("name"), sv.tag) for sv in root.find("ModelVariables") if sv.tag != "Clock"]
        else:
            old = [(sv.get("name"), sv[0].tag) for sv in root.find("ModelVariables")]
    except (OSError, KeyError, zipfile.BadZipFile, ElementTree.ParseError, IndexError, TypeError):
        old = None
    if fmi == 3:
        new = [("time", "Float64")] + [(name, FMI3_TYPES[group[0].type]) for name, group in fmi3_groups(table)]
    else:
        new = [(v.name, v.type) for v in table]
    if old != new:
        what = "an FMU of another interface" if old is not None else "a file that is not an FMU of this project"
        raise ValueError(f"{target} exists and is {what}; refusing to replace it (use --force, or another "
                         f"--name or --out)")
