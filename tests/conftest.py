import os
import shutil
import sys
import tempfile
from pathlib import Path


os.environ.setdefault("MPLBACKEND", "Agg")
ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

#: one temporary folder per test session: the FMU cache and the native build cache
#: (XDG_CACHE_HOME, inherited by subprocesses; a HYPERSTABLE_CACHE_DIR of the user's, which
#: would take precedence, is unset for the session) and every temporary file or folder
#: made with ``tempfile`` (fmpy's ``extract`` without ``unzipdir``, say) go below it, and it is removed at the end, so
#: the tests never write into the user's ~/.cache and leave nothing in /tmp.  Made in
#: pytest_configure, not at import: a command line pytest refuses loads this file but
#: never configures (nor unconfigures) the session.
_SESSION_TMP = None
_SAVED_CACHE_DIR = None


def pytest_configure(config):
    global _SESSION_TMP, _SAVED_CACHE_DIR
    _SESSION_TMP = tempfile.mkdtemp(prefix="hyperstable_tests_")
    cache = os.path.join(_SESSION_TMP, "xdg_cache")
    tmp = os.path.join(_SESSION_TMP, "tmp")
    os.makedirs(cache, exist_ok=True)
    os.makedirs(tmp, exist_ok=True)
    os.environ["XDG_CACHE_HOME"] = cache
    _SAVED_CACHE_DIR = os.environ.pop("HYPERSTABLE_CACHE_DIR", None)
    os.environ["TMPDIR"] = tmp
    tempfile.tempdir = tmp


def pytest_unconfigure(config):
    tempfile.tempdir = None
    if _SAVED_CACHE_DIR is not None:
        os.environ["HYPERSTABLE_CACHE_DIR"] = _SAVED_CACHE_DIR
    if _SESSION_TMP is not None:
        shutil.rmtree(_SESSION_TMP, ignore_errors=True)
