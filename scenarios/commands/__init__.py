"""The command line of the scenarios: the subcommands that run, compare and plot scenarios.

The top room of :mod:`scenarios`: it may import every room below it, and none imports it.
``hyperstable/cli.py`` composes these subcommands with the ones each lower room declares
for its own work (``sweep``, ``zoo``, ``bench`` in :mod:`scenarios.studies`, ``inspect`` in
:mod:`scenarios.cosim.user_plant`).

- :mod:`~scenarios.commands.cli`: ``hyperstable simulate``, ``compare``, ``plot``, ``scenarios``
  and ``references``;
- :mod:`~scenarios.commands.cli_loop`: ``hyperstable loop``, the closed loop on the paper plant.
"""
