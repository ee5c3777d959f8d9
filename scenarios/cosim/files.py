"""Output files written whole or not at all, and run folders that say whether they are complete.

Every file the scenario layer writes (``result.csv``, ``metrics.json``, the
figures, the sweep's files) is first written to a temporary file in the
target's own folder, then renamed over the target with :func:`os.replace`,
which POSIX and Windows make atomic within one file system.  A reader therefore
sees either the previous complete file or the new complete file, never a
half-written one, and a run killed mid-write leaves the previous file intact.

``atomic_write(path)`` yields an open file; ``atomic_path(path)`` yields the
temporary path, for writers that take a file name (``matplotlib``'s
``savefig``, given the format explicitly: the temporary name keeps the
target's suffix too).

A run folder (``simulate``'s and ``compare``'s ``--out``) is written as one
transaction, :func:`run_folder`: the run writes every file into a hidden
staging folder inside it (``.staging-<random>``, held by a lock for as long as
the run lives), and only when all are written are they renamed into place,
under the folder's lock, between two writes of :data:`STATUS_FILE`::

    status.json  {"status": "running", ...}        # first: the folder is being changed
    rename every staged file over its target        # the files of the previous run this one
    remove the previous run's files not rewritten   # does not write go (figures of another kind)
    status.json  {"status": "ok", "files": {name: bytes, ...}, ...}   # last

So an interrupt, a kill or a full disk before the renames leaves the previous
folder as it was (complete, its ``status.json`` naming its own run); one during
the renames (milliseconds) leaves ``status.json`` saying ``running`` (or
``incomplete``, when the writer could still say so); a folder whose status is
``ok``, ``diverged`` or ``failed`` (an FMU crashed or refused its set-up: the
rows up to then, ``metrics.json`` saying ``"complete": false``) holds exactly the files its ``status.json`` lists, with
those sizes, all of one run.  Two runs into one folder each publish whole sets
(the lock orders the renames; the last wins).  A staging folder left by a
killed run is removed by the next run into that folder (its lock died with its
process).
"""
from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no locks, no clean-up of other runs' staging folders
    fcntl = None

from controller_fmu.native.store import file_mode

__all__ = ["atomic_write", "atomic_path", "publish", "run_folder", "RunFolder", "folder_status", "check_out",
           "printable", "STATUS_FILE", "STAGING_PREFIX", "TRUSTED"]

#: The marker of a run folder, written first (``running``) and last (``ok``/``diverged``/``failed``) by a commit.
STATUS_FILE = "status.json"
#: Prefix of the hidden staging folders inside a run folder.
STAGING_PREFIX = ".staging-"
#: The statuses of a folder whose files are the complete set of one run.
TRUSTED = ("ok", "diverged", "failed")
_LOCK = ".lock"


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
        _fsync(tmp)          # the content on disk before the name points at it (no 0-byte file after a crash)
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


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    except OSError:   # pragma: no cover - file systems without fsync on a read-only descriptor
        pass
    finally:
        os.close(fd)


def printable(text: str) -> str:
    """``text`` with every character that is not printable (escape codes, line breaks) as an escape."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))


# ------------------------------------------------------------------ run folders
def check_out(out, option: str = "--out") -> Path:
    """Make the output folder ``out`` (parents too) and check a file can be created in it.

    Raises
    ------
    ValueError
        One line naming ``option`` and the path: a file of that name (or of a
        parent's name) exists, the folder cannot be made, or it is not writable.
    """
    out = Path(out)
    where = f"{option} {printable(out)}"
    if out.exists() and not out.is_dir():
        raise ValueError(f"{where}: is a file, not a folder; allowed: a folder (made if missing)")
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".probe-", dir=out)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        what = "cannot be created" if not out.is_dir() else "is not writable"
        reason = (exc.strerror or type(exc).__name__).lower()
        on = f" ({printable(exc.filename)})" if exc.filename and Path(exc.filename) != out else ""
        raise ValueError(f"{where}: {what}: {reason}{on}; allowed: a folder this user can write") from None
    return out


def folder_status(out) -> dict | None:
    """The ``status.json`` of run folder ``out`` (None: there is none, or it is unreadable)."""
    try:
        data = json.loads((Path(out) / STATUS_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _lock(path: Path):
    """An exclusive lock on the file ``path`` (made if missing), held while the returned file is open."""
    fh = open(path, "a+b")
    if fcntl is not None:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
    return fh


def _abandoned(stage: Path) -> bool:
    """The run that made staging folder ``stage`` is gone: its lock can be taken (or it never got one)."""
    lock = stage / _LOCK
    if not lock.exists():
        return time.time() - stage.stat().st_mtime > 60
    if fcntl is None:   # pragma: no cover
        return False
    with open(lock, "a+b") as fh:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return False
    return True


def _remove_abandoned(out: Path) -> None:
    for stage in out.glob(STAGING_PREFIX + "*"):
        with contextlib.suppress(OSError):
            if stage.is_dir() and not stage.is_symlink() and _abandoned(stage):
                shutil.rmtree(stage)


def _inside(name) -> bool:
    """``name`` (from a ``status.json``, which anyone may have edited) is a relative path that stays inside."""
    return (isinstance(name, str) and bool(name) and not name.startswith(("/", "\\"))
            and ".." not in Path(name).parts and not Path(name).is_absolute())


def _stamp() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


class RunFolder:
    """One run's writes into the folder ``out``: staged, then committed (see the module docstring).

    Write every file under :attr:`stage`; :meth:`commit` moves them into
    ``out``.  Made by :func:`run_folder`, which discards the staging folder
    when the block ends without a commit.
    """

    def __init__(self, out, run: dict | None = None):
        self.out = check_out(out)
        self.run = dict(run or {})
        _remove_abandoned(self.out)
        self.stage = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=self.out))
        self._held = _lock(self.stage / _LOCK)      # says "alive" to other runs' clean-up
        self.started = _stamp()
        self.committed = False

    def _staged(self) -> list[str]:
        """The staged files, as paths relative to the stage (``/``-separated), in a stable order."""
        return sorted(name for name in (p.relative_to(self.stage).as_posix() for p in self.stage.rglob("*")
                                        if p.is_file()) if name not in (_LOCK, STATUS_FILE))

    def _status(self, status: str, files: dict, message: str = "") -> None:
        record = {"status": status, "run": self.run, "started": self.started, "message": message, "files": files}
        if status != "running":
            record["finished"] = _stamp()
        with atomic_write(self.out / STATUS_FILE) as fh:
            fh.write(json.dumps(record, indent=1) + "\n")

    def commit(self, status: str = "ok", message: str = "", merge: bool = False) -> dict:
        """Rename the staged files into ``out`` and mark it ``status`` (one of :data:`TRUSTED`).

        With ``merge`` the staged files join the previous run's (``hyperstable
        plot``: new figures of the same run) instead of replacing the set.

        Returns
        -------
        dict
            ``{relative path: bytes}`` of the folder's files (``status.json`` aside).
        """
        if status not in TRUSTED:
            raise ValueError(f"status = {status!r}; allowed: {', '.join(TRUSTED)}")
        names = self._staged()
        files = {name: (self.stage / name).stat().st_size for name in names}
        with contextlib.closing(_lock(self.out / _LOCK)):
            previous = (folder_status(self.out) or {}).get("files") or {}
            if merge:       # the same run's files, new figures among them
                self.started = (folder_status(self.out) or {}).get("started", self.started)
                files = {**{n: (self.out / n).stat().st_size for n in previous
                            if _inside(n) and (self.out / n).is_file()}, **files}
            self._status("running", files)
            try:
                for name in names:
                    target = self.out / name
                    target.parent.mkdir(parents=True, exist_ok=True)
                    os.replace(self.stage / name, target)
                for name in previous:
                    if name not in files:
                        self._remove_stale(name)
                self._status(status, files, message)
            except BaseException as exc:
                with contextlib.suppress(BaseException):
                    self._status("incomplete", files, f"stopped while its files were renamed into place: "
                                                      f"{type(exc).__name__}: {printable(exc)}")
                raise
        self.committed = True
        return files

    def _remove_stale(self, name) -> None:
        """Remove file ``name`` of the previous run's list if it is a plain file inside ``out``."""
        if not _inside(name):
            return
        target = self.out / name
        with contextlib.suppress(OSError):
            if target.is_file() and not target.is_symlink():
                target.unlink()
            parent = target.parent
            while parent != self.out and not any(parent.iterdir()):
                parent.rmdir()
                parent = parent.parent

    def final(self, path) -> Path:
        """Where the staged file ``path`` is after the commit."""
        path = Path(path)
        return self.out / path.relative_to(self.stage) if path.is_relative_to(self.stage) else path

    def discard(self) -> None:
        """Remove the staging folder (what it still holds was never published)."""
        with contextlib.suppress(OSError):
            self._held.close()
        shutil.rmtree(self.stage, ignore_errors=True)


@contextlib.contextmanager
def run_folder(out, run: dict | None = None):
    """Yield a :class:`RunFolder` for ``out``; its staging folder goes when the block ends.

    Parameters
    ----------
    out : path
        The run folder (made if missing; checked writable, :func:`check_out`).
    run : dict, optional
        What ran (scenario, controller, seed, command), recorded in ``status.json``.

    Examples
    --------
    >>> with run_folder("out/paper", {"scenario": "paper"}) as folder:   # doctest: +SKIP
    ...     write_files(folder.stage)
    ...     folder.commit("ok")
    """
    folder = RunFolder(out, run)
    try:
        yield folder
    finally:
        folder.discard()
