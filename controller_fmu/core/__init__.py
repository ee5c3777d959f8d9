"""Pure numerical core of the hyperstable controller (numpy only).

Nothing here imports pythonfmu, fmpy or matplotlib; the FMU adapter, the
co-simulation master and the plots live outside this package.  The fast step is
:class:`HyperstableController`; the readable statement of the same sample, the one it
is tested against, is :mod:`.reference`.
"""
from .config import OUTPUT_KINDS, PER_CHANNEL_FIELDS, PRESETS, ControllerConfig
from .controller import DIAGNOSTIC_NAMES, DIAGNOSTICS, HyperstableController
from .reference import ReferenceController

__all__ = [
    "DIAGNOSTICS", "DIAGNOSTIC_NAMES", "ControllerConfig", "HyperstableController", "OUTPUT_KINDS", "PER_CHANNEL_FIELDS",
    "PRESETS", "ReferenceController",
]
