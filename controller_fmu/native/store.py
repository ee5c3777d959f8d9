"""The user's build cache: folders of built files kept by a key, reused across installs.

A native library is compiled once per source and compiler version (:mod:`.build`);
every later build of the same sources with the same compiler -- the second README
command, a reinstall, a fresh virtual environment -- copies it from here. An entry is
``<root>/<area>/<key>/``: the built files and ``manifest.json`` beside them (what the
key was made of and the SHA-256 of each file). ``<key>`` is a hash of that key data.

An entry is written atomically: built and checked in a temporary folder inside
``<root>/<area>/``, its manifest written, then renamed into place, so a reader sees a
whole entry or none. An entry is used only when its files still have the recorded
hashes and pass the caller's checks; a damaged one is replaced by a fresh build.

``<root>`` is :func:`cache_root`: ``$HYPERSTABLE_CACHE_DIR``, else
``$XDG_CACHE_HOME/hyperstable``, else ``~/.cache/hyperstable`` (the FMU cache of
:mod:`controller_fmu.cache` lives there too). Everything here may be deleted at any
time; it is rebuilt on demand. When the folder cannot be written (a read-only home),
builds go to a temporary folder that is removed afterwards: nothing is reused, nothing
fails.

This module uses the standard library only: ``setup.py`` loads :mod:`.build`, and with
it this module, before the package's dependencies are installed.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Callable, Iterator

__all__ = ["ENV_VAR", "cache_root", "entry_key", "entry", "valid_entry", "zig_cache_env", "umask", "file_mode",
           "file_sha256"]

#: the environment variable that moves the whole cache (tests point it at their own folder)
ENV_VAR = "HYPERSTABLE_CACHE_DIR"
MANIFEST = "manifest.json"


def cache_root() -> Path:
    """``$HYPERSTABLE_CACHE_DIR``, else ``$XDG_CACHE_HOME/hyperstable``, else ``~/.cache/hyperstable``
    (not created here)."""
    if os.environ.get(ENV_VAR):
        return Path(os.environ[ENV_VAR])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "hyperstable"


def umask() -> int:
    """The process's umask, read without changing it (Linux ``/proc``), else the usual 022."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    return 0o022


def file_mode(executable: bool = False) -> int:
    """The mode ``open()`` gives a new file under the umask (0644 under 022; 0755 with
    ``executable``): what a file staged with ``mkstemp`` (0600) gets before it is published."""
    return (0o777 if executable else 0o666) & ~umask()


def entry_key(key_data: dict) -> str:
    """The folder name of the entry for ``key_data``: 32 hex digits of its SHA-256."""
    return hashlib.sha256(json.dumps(key_data, sort_keys=True).encode()).hexdigest()[:32]


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's content (hex), read in chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def valid_entry(folder: Path, key_data: dict, verify: Callable[[Path], None]) -> bool:
    """Whether ``folder`` is a whole entry for ``key_data``: its manifest names that key, every
    file it lists has the recorded SHA-256, and ``verify(folder)`` raises nothing."""
    try:
        manifest = json.loads((Path(folder) / MANIFEST).read_text())
        files = manifest["files"]
        if manifest.get("key") != key_data or not files:
            return False
        if any(file_sha256(Path(folder) / name) != digest for name, digest in files.items()):
            return False
        verify(Path(folder))
    except Exception:      # unreadable, half-written, foreign, or failing its checks: rebuild
        return False
    return True


def _writable_area(area: str) -> Path | None:
    d = cache_root() / area
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    return d if os.access(d, os.W_OK | os.X_OK) else None


def _seal(tmp: Path) -> None:
    files = {p.name: file_sha256(p) for p in sorted(tmp.iterdir()) if p.is_file() and p.name != MANIFEST}
    (tmp / MANIFEST).write_text(json.dumps({"files": files}, indent=1, sort_keys=True) + "\n")


def _place(tmp: Path, dest: Path, key_data: dict, verify: Callable[[Path], None]) -> Path:
    """Rename ``tmp`` to ``dest``; a damaged ``dest`` is moved aside first; a valid one made by
    another process meanwhile wins (``tmp`` is then dropped)."""
    for _ in range(5):
        try:
            os.rename(tmp, dest)
            return dest
        except OSError:
            if not dest.exists():
                raise
        if valid_entry(dest, key_data, verify):
            shutil.rmtree(tmp, ignore_errors=True)
            return dest
        old = Path(tempfile.mkdtemp(prefix=".damaged-", dir=dest.parent))
        try:
            os.rename(dest, old / "entry")
        except OSError:
            pass            # another process moved it first
        shutil.rmtree(old, ignore_errors=True)
    raise OSError(f"the cache entry {dest} keeps changing under concurrent builds; try again")


@contextlib.contextmanager
def entry(area: str, key_data: dict, build: Callable[[Path], None],
          verify: Callable[[Path], None]) -> Iterator[tuple[Path, bool]]:
    """The entry of ``area`` for ``key_data``, built when missing or damaged.

    Parameters
    ----------
    area : str
        Sub-folder of the cache root (``native``).
    key_data : dict
        Everything the files depend on (JSON-serialisable): sources digest, flags,
        compiler identity.
    build : callable
        ``build(folder)`` writes the files into the empty ``folder``; what it raises
        propagates and nothing is kept.
    verify : callable
        ``verify(folder)`` raises when the files are not fit for use; run on a fresh
        build before it is kept and on an entry before it is reused.

    Yields
    ------
    (Path, bool)
        The folder holding the files (valid only inside the ``with`` block when the
        cache cannot be written) and whether it was reused rather than built.
    """
    key_data = json.loads(json.dumps(key_data, sort_keys=True))   # as the manifest will read it back
    area_dir = _writable_area(area)
    if area_dir is None:       # no cache to write to: build privately and drop it afterwards
        with tempfile.TemporaryDirectory(prefix="hs-build-") as tmp:
            build(Path(tmp))
            verify(Path(tmp))
            yield Path(tmp), False
        return
    dest = area_dir / entry_key(key_data)
    if valid_entry(dest, key_data, verify):
        yield dest, True
        return
    tmp = Path(tempfile.mkdtemp(prefix=".tmp-", dir=area_dir))
    try:
        build(tmp)
        verify(tmp)
        _seal(tmp)
        manifest = json.loads((tmp / MANIFEST).read_text())
        (tmp / MANIFEST).write_text(json.dumps({"key": key_data, **manifest}, indent=1, sort_keys=True) + "\n")
        placed = _place(tmp, dest, key_data, verify)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    yield placed, False


def zig_cache_env(env: dict, fallback: Path) -> dict:
    """``env`` with zig's global and local caches in ``<root>/zig`` (kept between builds: zig's
    own libc and compiler-rt objects are built once), unless the caller chose them; in
    ``fallback`` when the cache root cannot be written."""
    area = _writable_area("zig")
    where = str(area if area is not None else fallback)
    env = dict(env)
    env.setdefault("ZIG_GLOBAL_CACHE_DIR", where)
    env.setdefault("ZIG_LOCAL_CACHE_DIR", where)
    return env
