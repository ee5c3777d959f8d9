"""The ``hyperstable`` command: argparse subcommands, each layer adding its own.

Every module in :data:`COMMAND_MODULES` has ``add_parser(subparsers)``, which
registers its subcommand with :func:`controller_fmu.commands.add_command` (a help line,
and the docstring of the function that runs it as its description).  The one command that
spans two layers, ``export ssp`` (an export of a *scenario*), is composed here:
``controller_fmu.export.add_parser`` returns the ``export`` subcommand group and
the scenario layer adds ``ssp`` to it.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import re
import signal
import sys
import warnings
import zipfile
from pathlib import Path

from controller_fmu import __version__, export, interface, validate
from controller_fmu.commands import add_command
from scenarios.commands import cli, cli_loop
from scenarios.cosim import user_plant
from scenarios.cosim.files import printable
from scenarios.scenario.spec import find
from scenarios.scenario.ssp import export_ssp
from scenarios.studies import bench, sweep, zoo

COMMAND_MODULES = (validate, interface, cli, cli_loop, sweep, zoo, bench)


class Parser(argparse.ArgumentParser):
    """argparse with a one-line error (``hyperstable: error: ...``, exit 2) and help in plain words.

    Subcommand parsers are made of the same class (argparse's ``parser_class``),
    so this holds for every subcommand.  Help texts taken from docstrings lose
    their reStructuredText markup (see :func:`plain_words`).
    """

    def error(self, message: str):
        command = self.prog.split(" ", 1)[1] + ": " if " " in self.prog else ""
        sys.stderr.write(f"hyperstable: error: {command}{printable(message)} (see '{self.prog} --help')\n")
        self.exit(2)

    def format_help(self) -> str:
        return plain_words(super().format_help())


def plain_words(text: str) -> str:
    """``text`` without reStructuredText markup: roles (:func:, :mod:, ...), double back-quotes,
    single back-quotes with a link underscore, and the double colon of a literal block."""
    text = re.sub(r":[a-z]+:`~?([^`]+)`", r"\1", text)
    text = re.sub(r"``([^`]+)``", r"\1", text)
    text = re.sub(r"`([^`]+)`_?", r"\1", text)
    return re.sub(r"::(\s)", r":\1", text)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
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
    sp = add_command(what, "ssp", _export_ssp, "a scenario's FMUs, connections and parameters as an SSP 1.0 archive")
    sp.add_argument("scenario", nargs="?", default="paper", help="scenario name or .toml file")
    sp.add_argument("--out", required=True, help="the .ssp file to write")
    sp.add_argument("--samples", type=int, default=None, help="reference samples to include")
    sp.add_argument("--seed", type=int, default=0)


def _export_ssp(args) -> int:
    """Write a scenario as an SSP 1.0 archive: its FMUs, their connections and parameters, for
    an SSP importer (fmpy's simulate_ssp, libcosim, OMSimulator)."""
    sc = find(args.scenario)
    if args.samples is not None:
        sc = sc.shortened(args.samples)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        path = export_ssp(sc, Path(args.out), args.seed)
    for w in caught:
        print(f"hyperstable: warning: {' '.join(str(w.message).split())}", file=sys.stderr)
    print(path)
    return 0


def error_message(exc: BaseException) -> str:
    """One line for any exception a command raises: what went wrong and, where known, the path."""
    if isinstance(exc, zipfile.BadZipFile):
        return f"not an FMU (an FMU is a zip archive): {exc}"
    if isinstance(exc, PermissionError):
        where = f": {exc.filename}" if exc.filename else ""
        return (f"permission denied{where} (choose a folder you can write: --out DIR for results, "
                f"XDG_CACHE_HOME for the FMU cache)")
    if isinstance(exc, OSError) and exc.strerror:
        where = f": {exc.filename}" if exc.filename else ""
        return f"{exc.strerror.lower()}{where}"
    text = " ".join(str(exc).split()) or "(no message)"
    if isinstance(exc, (ValueError, OSError, KeyError)) or type(exc).__name__ == "MasterError":
        return text
    return f"{type(exc).__name__}: {text} (an unexpected error; set HYPERSTABLE_TRACEBACK=1 to see where)"


def _caused_by_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` comes from a KeyboardInterrupt: an extension module interrupted while it
    initialises raises ``ImportError: initialization failed`` from it (pybind11's modules do, such
    as matplotlib's, imported when the first figure is drawn)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


class _InterruptWatch:
    """Python's SIGINT handler (raise KeyboardInterrupt) that also remembers it ran: a library may turn
    the KeyboardInterrupt raised inside its code into another error without chaining it (matplotlib's
    "Invalid affine transformation matrix" when the interrupt lands in its transform conversion)."""

    def __init__(self):
        self.seen = False

    def __call__(self, signum, frame):
        self.seen = True
        raise KeyboardInterrupt

    @contextlib.contextmanager
    def installed(self):
        """Watch SIGINT while the block runs where Python's own handler is in place (not when a
        caller ignores SIGINT or handles it, nor outside the main thread), then put it back."""
        try:
            mine = signal.getsignal(signal.SIGINT) is signal.default_int_handler
            if mine:
                signal.signal(signal.SIGINT, self)
        except ValueError:      # not the main thread
            mine = False
        try:
            yield self
        finally:
            if mine:
                signal.signal(signal.SIGINT, signal.default_int_handler)


def main(argv: list[str] | None = None) -> int:
    """Run one ``hyperstable`` command; every error is one line on stderr and exit status 2."""
    watch = _InterruptWatch()
    try:
        with watch.installed():
            return _run(argv, watch)
    except KeyboardInterrupt:       # one that lands while the watch is put in place or taken away
        print("hyperstable: interrupted", file=sys.stderr)
        return 130


def _run(argv, watch: _InterruptWatch) -> int:
    try:    # an interrupt while the parser is built (the command's modules import) is one too
        parser = build_parser()
        args = parser.parse_args(argv)
        if not hasattr(args, "execute"):
            parser.print_help()
            return 0
        return int(args.execute(args) or 0)
    except KeyboardInterrupt:
        print("hyperstable: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - the command line turns every error into one line
        if watch.seen or _caused_by_interrupt(exc):
            print("hyperstable: interrupted", file=sys.stderr)
            return 130
        if os.environ.get("HYPERSTABLE_TRACEBACK"):
            raise
        print(f"hyperstable: error: {printable(error_message(exc))}", file=sys.stderr)   # no escape code gets through
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
