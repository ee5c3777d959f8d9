"""Checks of a plant FMU beyond its model description: the archive, aliases, and one trial run of its binary.

:func:`archive_problem` and :func:`shared_references` read only the zip's
entry names and the model description.  :func:`probe_fmu` loads the FMU's
library and instantiates it once, in a child process
(:class:`scenarios.cosim.isolation.IsolatedSlave`), so that a binary that is a text
file, is truncated, lacks FMI functions, crashes, hangs or refuses the GUID is
a one-line answer and never takes the caller down.  Each returns ``None`` when
all is well, else the problem in words (the caller prefixes the file and key).
"""
from __future__ import annotations

import hashlib
import os
import re
import tempfile
from pathlib import Path, PurePosixPath
from fmpy import platform, platform_tuple, sharedLibraryExtension
from fmpy.fmi1 import FMICallException

from .isolation import DEFAULT_TIMEOUT, SUPPORTED, ChildFailure, ChildRaised, IsolatedSlave

__all__ = ["archive_problem", "shared_references", "probe_fmu"]

_GUID = re.compile(rb"\{?[0-9A-Fa-f]{8}-[0-9A-Fa-f]{4}-[0-9A-Fa-f]{4}-[0-9A-Fa-f]{4}-[0-9A-Fa-f]{12}\}?")
#: Verdicts of :func:`probe_fmu` by (content hash, timeout, environment): a scenario loaded again is not probed again.
_PROBED: dict = {}


def archive_problem(names) -> str | None:
    """An entry of the zip that would land outside the FMU's folder when extracted (zip slip)."""
    for name in sorted(names):
        posix = name.replace("\\", "/")
        if posix.startswith("/") or re.match(r"[A-Za-z]:", posix) or ".." in PurePosixPath(posix).parts:
            return (f"zip entry {name!r} leaves the FMU's folder (an absolute path or '..'); allowed: "
                    f"relative paths inside the archive")
    return None


def shared_references(variables) -> str | None:
    """Two variables of one type on one value reference that both take a start value.

    FMI 2.0 lets aliases share a value reference, but at most one variable of
    an alias set may carry a start value (constants aside): two such variables
    are two values for one memory cell, and setting one sets the other.
    """
    sets: dict = {}
    for v in variables:
        sets.setdefault((v.type, v.valueReference), []).append(v)
    for (typ, vr), group in sorted(sets.items(), key=lambda kv: (kv[0][0], kv[0][1])):
        started = [v.name for v in group if v.start is not None and v.variability != "constant"]
        if len(started) > 1:
            return (f"value reference {vr} ({typ}) is shared by {', '.join(map(repr, started))}, each with a "
                    f"start value; allowed: unique value references (aliases share one, with one start value)")
    return None


def _guid_hint(binary: Path, guid: str) -> str:
    """What GUIDs the binary holds when the model description's is not among them."""
    try:
        found = sorted({m.decode() for m in _GUID.findall(binary.read_bytes())})
    except OSError:
        return ""
    if not found or any(guid.strip("{}").lower() == g.strip("{}").lower() for g in found):
        return ""
    return f"; the binary holds the GUID {found[0]}, modelDescription.xml says {guid}: they must be equal"


def _trial(path: Path, folder: str, md, timeout: float) -> str | None:
    """Open, load and instantiate the FMU once in a child process; free it."""
    slave = IsolatedSlave(path, "probe", folder, timeout, "the FMU")
    said = lambda: f" (the FMU's last message: {slave.last_message()!r})" if slave.log else ""  # noqa: E731
    try:
        slave.instantiate(True)
        slave.free()
    except ChildFailure as exc:
        text = str(exc)
        return text[len("the FMU: "):] if exc.call == "loading" and text.startswith("the FMU: ") else text
    except ChildRaised as exc:
        fmi3 = exc.call.startswith("fmi3")
        binary = Path(folder, "binaries", platform_tuple if fmi3 else platform,
                      md.coSimulation.modelIdentifier + sharedLibraryExtension)
        return (f"{exc.call} returned NULL when instantiated in a child process{said()}"
                f"{_guid_hint(binary, md.guid)}" if "Instantiate" in exc.call else f"{exc.call}: {exc}")
    except FMICallException as exc:
        return f"{getattr(exc, 'call', exc.function)} returned status {exc.status}{said()}"
    finally:
        slave.close()
    return None


def probe_fmu(path: Path, md, timeout: float = DEFAULT_TIMEOUT) -> str | None:
    """Load the FMU's binary and instantiate it once, in a child process.

    Parameters
    ----------
    path : Path
        The ``.fmu`` file (its model description already read and checked).
    md : fmpy.model_description.ModelDescription
    timeout : float
        Seconds each call may take.

    Returns
    -------
    str or None
        None, or the problem: the library does not load (not a library,
        truncated), lacks FMI 2.0 functions, crashed, exited or hung, or
        ``fmi2Instantiate`` returned NULL (with the FMU's last log message and,
        where the binary holds a GUID other than the model description's, both).
        Without process isolation (not POSIX) nothing is run and the answer is None.
    """
    if not SUPPORTED:
        return None
    # the environment is part of the key: an FMU may read it (the tests' faults are chosen so)
    env = hashlib.sha256(repr(sorted(os.environ.items())).encode()).hexdigest()
    key = (hashlib.sha256(Path(path).read_bytes()).hexdigest(), float(timeout), env)
    if key not in _PROBED:
        with tempfile.TemporaryDirectory(prefix="hyperstable_probe_") as tmp:
            _PROBED[key] = _trial(Path(path), tmp, md, timeout)
    return _PROBED[key]
