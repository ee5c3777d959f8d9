"""The ``hyperstable`` command, on top of every layer of the project.

Layers, each importing only those below it:

1. ``plants`` and ``controller_fmu.core``: the numerical models (numpy only);
2. ``controller_fmu``: interface tables, FMU export (python and native backends),
   validation;
3. ``scenarios``: scenario files, the co-simulation master, runner, plots, metrics,
   sweeps, benchmark;
4. ``hyperstable``: the command line, composing the parsers of the layers below.
"""
from controller_fmu import __version__

__all__ = ["__version__"]
