"""The cache of exported FMUs, for both backends.

Scenarios, sweeps and the other tools' wiring export the same FMUs again and again;
the cache keeps one file per *key*: the export settings, the FMU kind and model
identifier, the backend, a digest of the code the FMU is made of (its sources), and
for the python backend the Python environment the FMU is recorded against
(interpreter, prefix, site directories: an FMU recorded against another virtual
environment is another FMU).

An entry is ``<cache>/hyperstable/fmus/<key>/<id>.fmu`` with ``<id>.fmu.sha256``
beside it, the SHA-256 of the file's content. An entry is used only when the file's
content still has that hash; a missing, truncated or damaged entry is rebuilt.
Entries are written atomically: the FMU is built into a temporary folder inside the
cache, its hash recorded, and both moved into place with ``os.replace``, so a reader
sees the old entry, the new one or none, never half of one, and two processes
building the same entry both end with a valid one.

:func:`cached_file` keeps any other file the same way (the python backend's compiled
export library and probe, ``<cache>/hyperstable/hyperstable_export-<digest>.so``).

``<cache>/hyperstable`` is :func:`controller_fmu.native.store.cache_root`:
``$HYPERSTABLE_CACHE_DIR``, else ``$XDG_CACHE_HOME/hyperstable``, else
``~/.cache/hyperstable`` (the native libraries' build cache is there too); tests point
both variables at a temporary folder of their own.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import site
import sys
import tempfile
from pathlib import Path
from typing import Callable

from controller_fmu.native.store import ENV_VAR, cache_root, file_sha256

__all__ = ["cache_dir", "cached", "cached_file", "file_sha256", "python_environment"]


def cache_dir() -> Path:
    """The cache root (:func:`~controller_fmu.native.store.cache_root`), created if missing.

    Raises
    ------
    OSError
        With the folder's path when it cannot be created or written (read-only).
    """
    d = cache_root()
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OSError(f"the FMU cache folder {d} cannot be created ({exc.strerror}); set "
                      f"{ENV_VAR} (or XDG_CACHE_HOME) to a writable folder") from None
    if not os.access(d, os.W_OK):
        raise OSError(f"the FMU cache folder {d} is not writable; set {ENV_VAR} (or XDG_CACHE_HOME) to "
                      f"a writable folder")
    return d


def python_environment() -> dict:
    """What a python-backend FMU is recorded against: interpreter version, prefix, site dirs."""
    return {"version": sys.version, "prefix": sys.prefix, "base_prefix": sys.base_prefix,
            "site": sorted(site.getsitepackages() + [site.getusersitepackages()])}


def _valid(target: Path, stamp: Path) -> bool:
    try:
        return stamp.read_text().strip() == file_sha256(target)
    except OSError:
        return False


def cached(key_data: dict, model_identifier: str, build: Callable[[Path], Path]) -> Path:
    """The FMU for ``key_data`` from the cache, built with ``build(folder)`` when missing or damaged.

    Parameters
    ----------
    key_data : dict
        Everything the FMU depends on (JSON-serialisable): settings, kind, backend,
        code digest, environment.
    model_identifier : str
        File name of the FMU (``<id>.fmu``).
    build : callable
        ``build(folder) -> path`` writes the FMU into ``folder`` and returns its path.

    Returns
    -------
    Path
        The cached FMU (its content verified against the recorded hash).
    """
    key = hashlib.sha256(json.dumps(key_data, sort_keys=True, default=str).encode()).hexdigest()[:32]
    return cached_file(Path("fmus") / key / f"{model_identifier}.fmu", build)


def cached_file(entry, build: Callable[[Path], Path]) -> Path:
    """The cache entry ``<cache>/hyperstable/<entry>``, built with ``build(folder)`` when missing or damaged.

    Parameters
    ----------
    entry : str or Path
        The entry's path below :func:`cache_dir` (an FMU, the export library, the probe).
    build : callable
        ``build(folder) -> path`` writes the file into the empty temporary ``folder``
        (inside the cache) and returns its path; what it raises propagates, the
        entry untouched.

    Returns
    -------
    Path
        The entry, its content verified against the SHA-256 recorded beside it
        (``<entry>.sha256``).
    """
    root = cache_dir()
    target = root / entry
    stamp = target.with_name(target.name + ".sha256")
    for _ in range(5):
        if target.is_file() and _valid(target, stamp):
            return target
        tmp = Path(tempfile.mkdtemp(prefix="export_", dir=root))
        try:
            built = Path(build(tmp))
            (tmp / "stamp").write_text(file_sha256(built) + "\n")
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(built, target)
            os.replace(tmp / "stamp", stamp)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        # another process may have replaced the file between the two moves: check again
    raise OSError(f"the cache entry {target} keeps changing under concurrent exports; try again")
