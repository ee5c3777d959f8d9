"""Example files: a plant FMU of a user's own (``tank2/``), built by :mod:`scenarios.examples.tank2_fmu`."""
