"""The FMU cache: checked entries, rebuilt when damaged, keyed by backend and environment."""
import zipfile

import pytest

from controller_fmu import cache
from controller_fmu.export import cached_fmu, controller_settings, plant_settings


@pytest.fixture()
def own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    return tmp_path / "cache" / "hyperstable"


@pytest.mark.parametrize("backend", ["native", "python"])
def test_a_damaged_entry_is_rebuilt(own_cache, backend):
    settings = plant_settings("paper")
    first = cached_fmu("plant", settings, "Plant_Paper", backend)
    assert first.parent.parent.parent == own_cache
    good = first.read_bytes()
    assert cached_fmu("plant", settings, "Plant_Paper", backend) == first      # a hit: the same file
    first.write_bytes(good[: len(good) // 3])                                  # truncated
    again = cached_fmu("plant", settings, "Plant_Paper", backend)
    assert again == first and zipfile.ZipFile(again).testzip() is None
    (first.parent / "Plant_Paper.fmu.sha256").unlink()                         # no record: rebuilt too
    assert zipfile.ZipFile(cached_fmu("plant", settings, "Plant_Paper", backend)).testzip() is None


def test_the_key_holds_the_backend_the_settings_and_the_python_environment(own_cache, monkeypatch):
    s = controller_settings(2)
    native = cached_fmu("controller", s, "HyperstableController", "native")
    python = cached_fmu("controller", s, "HyperstableController", "python")
    other = cached_fmu("controller", controller_settings(2, overrides={"eta": 0.1}), "HyperstableController")
    assert len({native.parent, python.parent, other.parent}) == 3
    monkeypatch.setattr(cache, "python_environment", lambda: {"prefix": "/another/venv"})
    import controller_fmu.export as export
    monkeypatch.setattr(export, "python_environment", lambda: {"prefix": "/another/venv"})
    assert cached_fmu("controller", s, "HyperstableController", "python").parent != python.parent
    assert cached_fmu("controller", s, "HyperstableController", "native") == native


def test_an_unusable_cache_folder_is_a_clear_error(tmp_path, monkeypatch):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))     # the cache cannot be made below a file
    with pytest.raises(OSError, match="cache folder .*not_a_folder.* XDG_CACHE_HOME"):
        cache.cache_dir()
