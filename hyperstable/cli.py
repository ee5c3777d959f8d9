"""The ``hyperstable`` command: argparse subcommands, each layer adding its own.

Every module in :data:`COMMAND_MODULES` has ``add_parser(subparsers)``, which
registers its subcommand with ``set_defaults(execute=...)``.  The one command that
spans two layers, ``export ssp`` (an export of a *scenario*), is composed here:
``controller_fmu.export.add_parser`` returns the ``export`` subcommand group and
the scenario layer adds ``ssp`` to it.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from controller_fmu import __version__, export, interface, validate
from scenarios import bench, cli, cli_loop, user_plant
from scenarios.spec import find
from scenarios.ssp import export_ssp

COMMAND_MODULES = (validate, interface, cli, cli_loop, bench)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hyperstable",
        description="Hyperstable neural-network adaptive decoupling controller as an FMI 2.0 FMU.")
    parser.add_argument("--version", action="version", version=f"hyperstable {__version__}")
    sub = parser.add_subparsers(title="commands", metavar="COMMAND")
    _add_export_ssp(export.add_parser(sub))
    for module in COMMAND_MODULES:
        module.add_parser(sub)
    user_plant.add_inspect_parser(sub)
    return parser


def _add_export_ssp(what) -> None:
    sp = what.add_parser("ssp", help="a scenario's FMUs, connections and parameters as an SSP 1.0 archive")
    sp.add_argument("scenario", nargs="?", default="paper", help="scenario name or .toml file")
    sp.add_argument("--out", required=True, help="the .ssp file to write")
    sp.add_argument("--samples", type=int, default=None, help="reference samples to include")
    sp.add_argument("--seed", type=int, default=0)
    sp.set_defaults(execute=_export_ssp)


def _export_ssp(args) -> int:
    sc = find(args.scenario)
    if args.samples is not None:
        sc = sc.shortened(args.samples)
    print(export_ssp(sc, Path(args.out), args.seed))
    return 0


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
