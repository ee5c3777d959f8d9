"""Scenarios: the controller co-simulated with plants, the runs measured, studied and commanded.

The modules live in five rooms.  Each room imports only from itself and from the rooms
below it in this list, so that the imports point one way, from the command line down to
the co-simulation engine (``tests/test_layers.py`` reads the list here and checks it):

1. ``commands/``: the command line of the scenarios (``hyperstable simulate``, ``compare``,
   ``plot``, ``scenarios``, ``references``, ``loop``);
2. ``studies/``: many runs: the tuned-PI baseline, the plant zoo, sweeps on Dask, the bench;
3. ``scenario/``: one scenario: its file, reference signals and ``--set`` settings, its run
   on one backend, and the scenario as a system of FMUs for other tools (libcosim, SSP);
4. ``analysis/``: the metrics and the figures of a result table;
5. ``cosim/``: the co-simulation engine: FMI 2.0/3.0 slaves, the master, a foreign FMU in a
   child process, plant FMUs checked, the in-process loop, recorders, run folders.

A scenario file names a master mode and may bring a plant FMU, both checked when it is
loaded, so the scenario sits above the engine; a run ends in metrics and figures, so it
sits above the analysis too.  The scenario files and their data stay at the top of the
package, where users find them: ``scenarios/<name>.toml``, ``scenarios/data/``,
``scenarios/examples/`` (a plant FMU to bring, and its builder, which imports no room),
``scenarios/sweeps/`` and ``scenarios/zoo/``.

This module gives the few names a script of the in-process loop needs.
"""
from .analysis.metrics import channel_metrics, floor_ratio
from .cosim.loop import DIAGNOSTIC_NAMES, ResultTable, run_loop
from .scenario.reference import paper_reference

__all__ = ["DIAGNOSTIC_NAMES", "ResultTable", "run_loop", "channel_metrics",
           "floor_ratio", "paper_reference"]
