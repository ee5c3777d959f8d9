"""Fixtures of the fault suite (defined in fault_support.py)."""
from fault_support import backend, fault_fmus, twins  # noqa: F401
