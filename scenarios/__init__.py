"""Scenarios: references, the in-process loop, metrics and (later) the runner."""
from .analysis.metrics import channel_metrics, floor_ratio
from .cosim.loop import DIAGNOSTIC_NAMES, ResultTable, run_loop
from .scenario.reference import paper_reference

__all__ = ["DIAGNOSTIC_NAMES", "ResultTable", "run_loop", "channel_metrics",
           "floor_ratio", "paper_reference"]
