"""Output files written whole or not at all.

Every file the scenario layer writes (``result.csv``, ``metrics.json``, the
figures) is first written to a temporary file in the target's own folder, then
renamed over the target with :func:`os.replace`, which POSIX and Windows make
atomic within one file system.  A reader therefore sees either the previous
complete file or the new complete file, never a half-written one, and a run
killed mid-write leaves the previous file intact.  Two runs into the same
folder each publish complete files; the last rename wins.

``atomic_write(path)`` yields an open file; ``atomic_path(path)`` yields the
temporary path, for writers that take a file name (``matplotlib``'s
``savefig``: the temporary name keeps the target's suffix, so the format is
inferred as for the target).
"""
from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path

from controller_fmu.native.store import file_mode

__all__ = ["atomic_write", "atomic_path", "publish"]


def _temporary(path: Path) -> Path:
    """A new empty file beside ``path``: ``.<name>.<random>.tmp<suffix>``, with the permissions of a new file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".tmp{path.suffix}", dir=path.parent)
    try:
        os.fchmod(fd, file_mode())     # mkstemp makes 0600; an output file is readable as open() makes it
    finally:
        os.close(fd)
    return Path(tmp)


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; on success rename it over ``path``.

    Parameters
    ----------
    path : path
        The file to (re)place.  Its folder is created if missing.

    Yields
    ------
    Path
        Write the content there (it exists, empty).  On an exception the
        temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    tmp = _temporary(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


@contextlib.contextmanager
def atomic_write(path, mode: str = "w", **open_args):
    """Yield an open file; on success flush, ``fsync`` and rename it over ``path``.

    Parameters
    ----------
    path : path
    mode : str
        ``"w"`` (text, the default) or ``"wb"``.
    **open_args
        Passed to :func:`open` (``newline=""`` for CSV, ``encoding``).

    Examples
    --------
    >>> with atomic_write(out / "metrics.json") as fh:   # doctest: +SKIP
    ...     json.dump(metrics, fh)
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode = {mode!r}; allowed: w, wb")
    with atomic_path(path) as tmp:
        with open(tmp, mode, **open_args) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())


def publish(src, path) -> Path:
    """Move the finished file ``src`` to ``path`` atomically (copied first when on another file system)."""
    src, path = Path(src), Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.replace(src, path)
    except OSError:   # another file system: copy beside the target, then rename
        with atomic_path(path) as tmp:
            shutil.copyfile(src, tmp)
        src.unlink()
    return path
