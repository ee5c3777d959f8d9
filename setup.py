"""Build hook: compile the native FMU libraries when the package is built or installed.

Everything else is in pyproject.toml.  ``build_py`` is extended so that both
``pip install .`` (the libraries go into the wheel's ``controller_fmu/native/binaries``)
and the editable ``pip install -e .`` (they go into the source tree's
``controller_fmu/native/binaries``) build them, with ``controller_fmu/native/build.py``:
linux64 with zig for glibc 2.17, win64 with mingw-w64 or zig, darwin64 with zig (the ``ziglang``
build requirement).  Without a working linux64 build the installation fails.

Each library is compiled once per sources and compiler version and kept in the user's
build cache (``$HYPERSTABLE_CACHE_DIR``, else ``$XDG_CACHE_HOME/hyperstable``, else
``~/.cache/hyperstable``): a reinstall, ``pip install -e .`` after ``pip install .``,
or another virtual environment copies it from there. One line per library (compiled,
with the time it took, or reused) goes to stderr, which pip shows with ``pip install -v``.
"""
import importlib.util
import shutil
import sys
import time
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent


def _native_build_module():
    # loaded by path: importing the package would need its dependencies, not yet installed
    spec = importlib.util.spec_from_file_location("_hyperstable_native_build",
                                                  ROOT / "controller_fmu" / "native" / "build.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


class BuildPyWithNative(build_py):
    """``build_py``, then the native libraries (into the build tree, or the source tree
    when editable)."""

    def run(self):
        nb = _native_build_module()
        try:   # first, so that the package data copied below holds the generated headers
            nb.write_plant_table()
            nb.write_settings_header()
            nb.write_vr_layout()
        except nb.NativeBuildError as exc:
            raise SystemExit(f"error: hyperstable cannot generate its native headers: {exc}")
        if not getattr(self, "editable_mode", False):
            # build_py only adds files to the build tree: a module or C source removed or moved
            # since an earlier build (a checkout built before) would go into the wheel beside
            # its successor (two C definitions of one function, two copies of a module)
            for package in ("controller_fmu", "plants", "scenarios", "hyperstable"):
                shutil.rmtree(Path(self.build_lib) / package, ignore_errors=True)
        super().run()
        if getattr(self, "editable_mode", False):
            out = nb.BIN_DIR
        else:
            out = Path(self.build_lib) / "controller_fmu" / "native" / "binaries"
        start = time.monotonic()
        try:
            built = nb.build_for_install(out, log=lambda m: print(m, file=sys.stderr, flush=True))
        except nb.NativeBuildError as exc:
            raise SystemExit(f"error: hyperstable needs its linux64 native library and cannot build it: "
                             f"{exc}")
        print(f"hyperstable: native libraries ({', '.join(built)}) ready in {time.monotonic() - start:.0f} s",
              file=sys.stderr)


setup(cmdclass={"build_py": BuildPyWithNative})
