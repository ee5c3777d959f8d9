"""The native build cache (controller_fmu/native/store.py) and the file modes of what is exported.

Each test has a cache of its own (HYPERSTABLE_CACHE_DIR in tmp_path): a library is
compiled once per sources digest and compiler identity, reused by a later build into
another folder (what the README's second command does after the first), re-checked on
reuse, and rebuilt when its entry is damaged.  Exported FMUs are readable by all.
"""
import json
import os
import shutil
import stat

import pytest

from controller_fmu import export
from controller_fmu.cache import cache_dir
from controller_fmu.native import build as nb
from controller_fmu.native import store


@pytest.fixture(scope="module")
def zig_cache(tmp_path_factory):
    """One zig cache for the module's builds (zig's libc objects are the slow part of a cold build);
    the caller's ZIG_*_CACHE_DIR is what zig_cache_env keeps."""
    return tmp_path_factory.mktemp("zig")


@pytest.fixture
def cache(tmp_path, monkeypatch, zig_cache):
    root = tmp_path / "cache"
    monkeypatch.setenv(store.ENV_VAR, str(root))
    monkeypatch.setenv("ZIG_GLOBAL_CACHE_DIR", str(zig_cache))
    monkeypatch.setenv("ZIG_LOCAL_CACHE_DIR", str(zig_cache))
    return root


@pytest.fixture
def sources(tmp_path):
    src, inc = tmp_path / "src", tmp_path / "include"
    shutil.copytree(nb.SRC_DIR, src)
    shutil.copytree(nb.fmi2_include_dir(), inc)
    return src, inc


def _build(out, sources, lines):
    src, inc = sources
    return nb.build_libraries(out, ["linux64"], src, inc, log=lines.append)["linux64"]


def _no_compiler(*args):
    raise AssertionError("compiled although the cache holds the library")


def test_a_second_build_reuses_the_cached_library(cache, sources, tmp_path, monkeypatch):
    lines = []
    first = _build(tmp_path / "a", sources, lines)
    assert "compiled in" in lines[-1] and "linux64" in lines[-1]
    entries = list((cache / "native").iterdir())
    assert len(entries) == 1 and (entries[0] / "manifest.json").is_file()
    manifest = json.loads((entries[0] / "manifest.json").read_text())
    assert manifest["key"]["compiler"] == nb.compiler_identity("linux64")
    assert manifest["key"]["compiler"].split()[0] in ("zig", "cc", "gcc") or os.environ.get("CC")
    # another folder (another virtual environment): copied from the cache, nothing compiled
    monkeypatch.setattr(nb, "_compile", _no_compiler)
    second = _build(tmp_path / "b", sources, lines)
    assert "reused from the build cache" in lines[-1]
    assert second.read_bytes() == first.read_bytes()
    assert nb.stale_platforms(tmp_path / "b", ["linux64"], *sources) == {}
    # zig's own caches are kept in the cache root, not thrown away with the build folder
    monkeypatch.delenv("ZIG_GLOBAL_CACHE_DIR")
    monkeypatch.delenv("ZIG_LOCAL_CACHE_DIR")
    env = store.zig_cache_env(os.environ, tmp_path / "fallback")
    assert env["ZIG_GLOBAL_CACHE_DIR"] == env["ZIG_LOCAL_CACHE_DIR"] == str(cache / "zig")
    assert store.zig_cache_env({"ZIG_GLOBAL_CACHE_DIR": "/x"}, tmp_path)["ZIG_GLOBAL_CACHE_DIR"] == "/x"


@pytest.mark.parametrize("damage", ["truncate", "manifest", "foreign"])
def test_a_damaged_entry_is_rebuilt(cache, sources, tmp_path, damage):
    lines = []
    good = _build(tmp_path / "a", sources, lines).read_bytes()
    entry = next((cache / "native").iterdir())
    lib = entry / "hyperstable_native.so"
    if damage == "truncate":
        lib.write_bytes(lib.read_bytes()[:1000])
    elif damage == "manifest":
        (entry / "manifest.json").write_text("{not json")
    else:   # a file that matches its recorded hash but fails the checks (exports hs_* symbols)
        shutil.copyfile(nb.host_library(), lib)
        manifest = json.loads((entry / "manifest.json").read_text())
        manifest["files"][lib.name] = store.file_sha256(lib)
        (entry / "manifest.json").write_text(json.dumps(manifest))
    again = _build(tmp_path / "b", sources, lines)
    assert "compiled in" in lines[-1]
    assert again.read_bytes() == good
    assert [p.name for p in (cache / "native").iterdir()] == [entry.name]   # replaced, nothing left over


def test_another_compiler_version_is_another_entry(cache, sources, tmp_path, monkeypatch):
    lines = []
    _build(tmp_path / "a", sources, lines)
    real = nb.compiler_identity
    monkeypatch.setattr(nb, "compiler_identity", lambda p: real(p) + " (next release)")
    _build(tmp_path / "b", sources, lines)
    assert "compiled in" in lines[-1] and len(list((cache / "native").iterdir())) == 2


def test_a_failed_build_leaves_no_entry(cache, sources, tmp_path):
    src, _ = sources
    (src / "hs_plants.c").write_text("this is not C;\n")
    with pytest.raises(nb.NativeBuildError, match="hs_plants.c"):
        _build(tmp_path / "a", sources, [])
    assert list((cache / "native").iterdir()) == []       # no entry, no temporary folder


def test_an_unwritable_cache_builds_without_keeping_anything(cache, tmp_path, sources, monkeypatch):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    monkeypatch.setenv(store.ENV_VAR, str(blocker / "cache"))     # cannot be made below a file
    lines = []
    lib = _build(tmp_path / "a", sources, lines)
    assert lib.is_file() and "compiled in" in lines[-1]
    assert nb.elf_defined(lib) and blocker.read_text() == ""


def test_the_cache_root_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv(store.ENV_VAR, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert store.cache_root() == tmp_path / "xdg" / "hyperstable"
    monkeypatch.setenv(store.ENV_VAR, str(tmp_path / "mine"))
    assert store.cache_root() == tmp_path / "mine"
    assert cache_dir() == tmp_path / "mine"       # the FMU cache moves with it


def test_the_session_never_uses_the_users_cache():
    """tests/conftest.py unsets HYPERSTABLE_CACHE_DIR and points XDG_CACHE_HOME at the session's folder."""
    home = os.path.join(os.path.expanduser("~"), ".cache")
    assert store.ENV_VAR not in os.environ
    assert not store.cache_root().resolve().is_relative_to(os.path.realpath(home))


# --------------------------------------------------------------- file modes
@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    try:
        yield
    finally:
        os.umask(old)


@pytest.mark.parametrize("backend", ["native", "python"])
def test_exported_fmus_are_readable_by_all(tmp_path, umask_022, backend):
    fmu = export.export_plant("paper", tmp_path / "out", backend=backend)
    assert stat.S_IMODE(fmu.stat().st_mode) == 0o644
    cached = export.cached_fmu("plant", export.plant_settings("paper"), "PaperPlant", backend)
    assert stat.S_IMODE(cached.stat().st_mode) == 0o644
    assert store.file_mode() == 0o644 and store.file_mode(executable=True) == 0o755


def test_installed_libraries_are_readable_by_all():
    for lib in (*nb.library_paths().values(), nb.host_library()):
        assert stat.S_IMODE(lib.stat().st_mode) & 0o444 == 0o444, lib
