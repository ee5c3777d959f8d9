"""The ``hyperstable`` command: argparse subcommands, each module adding its own.

Every module listed in ``COMMAND_MODULES`` has ``add_parser(subparsers)``, which
registers its subcommand with ``set_defaults(execute=...)``.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from . import __version__

COMMAND_MODULES = (
    "controller_fmu.export",
    "controller_fmu.validate",
    "controller_fmu.interface",
    "scenarios.cli",
    "scenarios.cli_loop",
    "scenarios.bench",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hyperstable",
        description="Hyperstable neural-network adaptive decoupling controller as an FMI 2.0 FMU.")
    parser.add_argument("--version", action="version", version=f"hyperstable {__version__}")
    sub = parser.add_subparsers(title="commands", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "execute"):
        parser.print_help()
        return 0
    try:
        return int(args.execute(args) or 0)
    except (ValueError, OSError) as exc:
        print(f"hyperstable: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
