"""``--set NAME=VALUE``: controller and plant parameters from the command line, checked like a scenario file.

``NAME`` is a :class:`~controller_fmu.core.ControllerConfig` setting (``eta``,
``u_max``, ...) or a field of the scenario plant's parameters dataclass
(``switch_at`` of ``switching``, ``A1`` of ``quadruple_tank``, ...), optionally
prefixed ``controller.`` or ``plant.`` (needed only when both have the name).
A per-channel controller setting takes one value for every channel
(``u_max=8``), a list (``u_max=[8, 10]``) or one channel (``u_max[2]=10``; the
other channels keep their values in the command's first preset with the
scenario's overrides).  ``VALUE`` is read as a TOML value
(``0.1``, ``2000``, ``true``, ``inf``, ``[0, 0]``, ``"sigmoid"``); a bare word
that is no TOML value is taken as a string (``output=sigmoid``).

The settings become the scenario's ``[controller] overrides`` and
``[plant] params`` (a copy made with :func:`dataclasses.replace`), checked by
the same code that checks a scenario file: a bad name or value is a
``ValueError`` naming the setting, the value and what is allowed.
"""
from __future__ import annotations

from dataclasses import fields, replace

import plants
from controller_fmu.assignments import parse_setting
from controller_fmu.core import PER_CHANNEL_FIELDS, ControllerConfig

__all__ = ["parse_setting", "apply_settings", "controller_names", "plant_names"]

def controller_names() -> list[str]:
    """Names of the controller settings ``--set`` accepts."""
    return [f.name for f in fields(ControllerConfig) if f.name != "n"]


def plant_names(sc) -> list[str]:
    """Names of the plant parameters of scenario ``sc`` (none for a plant FMU)."""
    if sc.plant_fmu is not None:
        return []
    return [f.name for f in fields(plants.get(sc.plant).Params)]


def _scope(sc, text: str, scope, key: str) -> str:
    in_ctrl, in_plant = key in controller_names(), key in plant_names(sc)
    if scope == "controller" and not in_ctrl:
        raise ValueError(f"--set {text!r}: unknown controller setting {key!r}; allowed: {', '.join(controller_names())}")
    if scope == "plant" and not in_plant:
        if sc.plant_fmu is not None:
            raise ValueError(f"--set {text!r}: the plant of scenario {sc.name!r} is an FMU; set its start values "
                             f"in the scenario file ([plant] start)")
        raise ValueError(f"--set {text!r}: unknown parameter {key!r} of plant {sc.plant!r}; allowed: "
                         f"{', '.join(plant_names(sc))}")
    if scope:
        return scope
    if in_ctrl and in_plant:
        raise ValueError(f"--set {text!r}: {key!r} is a controller setting and a parameter of plant {sc.plant!r}; "
                         f"write controller.{key} or plant.{key}")
    if in_ctrl:
        return "controller"
    if in_plant:
        return "plant"
    plant_part = f"; plant {sc.plant!r}: {', '.join(plant_names(sc))}" if plant_names(sc) else ""
    raise ValueError(f"--set {text!r}: unknown parameter {key!r}; allowed: controller settings "
                     f"{', '.join(controller_names())}{plant_part}")


def apply_settings(sc, items, presets=("default",)):
    """Scenario ``sc`` with the ``--set`` items applied, and the settings as a dict.

    Parameters
    ----------
    sc : Scenario
    items : list of str
        ``NAME=VALUE`` texts, applied in order (a later one wins).
    presets : tuple of str
        The controller presets the settings must be valid for (the ones the command
        runs); the first gives the other channels of a ``NAME[channel]`` setting.

    Returns
    -------
    (Scenario, dict)
        The new scenario (``sc`` itself without items) and ``{"controller.NAME": value,
        "plant.NAME": value}`` for ``metrics.json``.

    Raises
    ------
    ValueError
        Naming the ``--set`` item, the value and what is allowed.
    """
    if not items:
        return sc, {}
    overrides, params, applied = dict(sc.overrides), dict(sc.plant_params), {}
    for text in items:
        scope, key, index, value = parse_setting(text)
        scope = _scope(sc, text, scope, key)
        if index is not None:
            if scope != "controller" or key not in PER_CHANNEL_FIELDS:
                raise ValueError(f"--set {text!r}: [channel] is for per-channel controller settings only "
                                 f"({', '.join(PER_CHANNEL_FIELDS)})")
            if not 1 <= index <= sc.n:
                raise ValueError(f"--set {text!r}: channel {index} out of range; allowed: 1 .. {sc.n}")
            try:
                current = list(getattr(ControllerConfig.preset(presets[0], sc.n, **overrides), key))
            except (ValueError, TypeError) as exc:
                raise ValueError(f"--set {text!r}: {exc}") from None
            current[index - 1] = value
            value = current
        (overrides if scope == "controller" else params)[key] = value
        applied[f"{scope}.{key}"] = value
        try:
            for preset in presets:
                ControllerConfig.preset(preset, sc.n, **overrides)
            if scope == "plant":
                plants.get(sc.plant)(**params)
        except (ValueError, TypeError) as exc:
            raise ValueError(f"--set {text!r}: {exc}") from None
    return replace(sc, overrides=overrides, plant_params=params, settings=dict(sc.settings, **applied)), applied
