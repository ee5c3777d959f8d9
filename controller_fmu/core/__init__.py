"""Pure numerical core of the hyperstable controller (numpy only).

Nothing here imports pythonfmu, fmpy or matplotlib; the FMU adapter, the
co-simulation master and the plots live outside this package.
"""
from .config import OUTPUT_KINDS, PER_CHANNEL_FIELDS, PRESETS, ControllerConfig
from .controller import DIAGNOSTIC_NAMES, DIAGNOSTICS, HyperstableController
from .gains import adapt_gains, control_law, spr_gain
from .network import ModellingErrorNetwork, backward, forward, train
from .rls import RLSEstimator, bound_covariance, project, rls_correct, rls_update

__all__ = [
    "DIAGNOSTICS", "DIAGNOSTIC_NAMES", "ControllerConfig", "HyperstableController", "OUTPUT_KINDS", "PER_CHANNEL_FIELDS",
    "PRESETS", "ModellingErrorNetwork", "RLSEstimator", "adapt_gains", "backward",
    "bound_covariance", "control_law", "forward", "project", "rls_correct",
    "rls_update", "spr_gain", "train",
]
