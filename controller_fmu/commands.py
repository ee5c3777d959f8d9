"""How a layer declares a subcommand of the one ``hyperstable`` command.

``hyperstable/cli.py`` composes the subcommands; each layer's module registers its
own with :func:`add_command`, so that every subcommand reads the same way: one
help line for ``hyperstable --help``, and the docstring of the function that runs
it as the description of its own ``--help``.
"""
from __future__ import annotations

import inspect

__all__ = ["add_command"]


def add_command(sub, name: str, execute, help: str, description: str | None = None):
    """Add the subcommand ``name`` to ``sub`` (an argparse subparsers action) and return its parser.

    ``execute(args) -> int`` runs it; ``help`` is its line in the list of commands;
    its ``--help`` describes it with ``description`` (default: ``execute``'s docstring).
    """
    p = sub.add_parser(name, help=help, description=inspect.getdoc(execute) if description is None else description)
    p.set_defaults(execute=execute)
    return p
