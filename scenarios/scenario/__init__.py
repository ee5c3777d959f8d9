"""One scenario: its file read and checked, and its run on one backend.

Above :mod:`scenarios.analysis` and :mod:`scenarios.cosim`: a scenario file names the
master's mode and may bring a plant FMU, which are checked when it is loaded, and a run
ends in the metrics and figures of its folder.  The scenario files themselves
(``scenarios/<name>.toml``, their data in ``scenarios/data/``) stay in the package's
own folder, where users find them.

- :mod:`~scenarios.scenario.reference`: the reference signals (square, step, sine, CSV, ...);
- :mod:`~scenarios.scenario.spec`: a scenario file read into a :class:`~scenarios.scenario.spec.Scenario`;
- :mod:`~scenarios.scenario.settings`: ``--set NAME=VALUE``, checked like the scenario file;
- :mod:`~scenarios.scenario.runner`: one scenario run on the Python loop, the native loop or the
  FMUs on the master, and its files written;
- :mod:`~scenarios.scenario.system`, :mod:`~scenarios.scenario.ssp`: the scenario as a system
  of FMUs for other tools (libcosim, an SSP 1.0 archive).
"""
