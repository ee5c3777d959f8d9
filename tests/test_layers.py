"""The house: layers whose imports point down, no import dodging a cycle, links that resolve.

Layers, bottom up: ``plants`` and ``controller_fmu.core`` (numpy only), the FMU layer
(the rest of ``controller_fmu``), ``scenarios``, and the ``hyperstable`` command.
"""
import ast
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("plants", "controller_fmu", "scenarios", "hyperstable")
#: Imports a function may make on the path that needs them: optional heavy dependencies.
OPTIONAL_HEAVY = {"matplotlib", "libcosimpy", "dask", "distributed", "pyarrow", "pandas", "tqdm"}


def _loaded_after(statement: str) -> set:
    code = (f"import json, sys\nbefore = set(sys.modules)\n{statement}\n"
            f"print(json.dumps(sorted(set(sys.modules) - before)))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return set(json.loads(proc.stdout.strip().splitlines()[-1]))


def _top(mods: set) -> set:
    return {m.split(".")[0] for m in mods}


def test_the_core_and_the_plants_import_numpy_and_nothing_of_the_layers_above():
    for stmt in ("import controller_fmu.core", "import plants"):
        mods = _loaded_after(stmt)
        assert not _top(mods) & {"scenarios", "hyperstable", "pythonfmu", "fmpy", "matplotlib"}, stmt
        own = {m for m in mods if m.startswith("controller_fmu")}
        assert own <= {"controller_fmu"} | {m for m in own if m.startswith("controller_fmu.core")}, stmt


def test_the_fmu_layer_does_not_import_scenarios_or_the_command():
    mods = _loaded_after("import controller_fmu.export, controller_fmu.validate, controller_fmu.interface, "
                         "controller_fmu.fmu.build")
    assert "controller_fmu.export" in mods
    assert not _top(mods) & {"scenarios", "hyperstable"}


def test_scenarios_do_not_import_the_command():
    mods = _loaded_after("import scenarios, scenarios.commands.cli, scenarios.scenario.runner, scenarios.cosim.master, scenarios.studies.bench")
    assert "scenarios.scenario.runner" in mods
    assert "hyperstable" not in _top(mods)


def _sources():
    for pkg in PACKAGES:
        yield from sorted((ROOT / pkg).rglob("*.py"))


def _own_modules() -> set:
    return set(PACKAGES)


def test_no_function_imports_project_code_and_only_optional_heavy_dependencies_are_deferred():
    bad = []
    for path in _sources():
        tree = ast.parse(path.read_text(), str(path))
        for fn in ast.walk(tree):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(fn):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom):
                    names = ["." if node.level else node.module]
                else:
                    continue
                for name in names:
                    if name.split(".")[0] not in OPTIONAL_HEAVY:
                        bad.append(f"{path.relative_to(ROOT)}:{node.lineno} imports {name} inside {fn.name}()")
    assert not bad, "\n".join(bad)


# --------------------------------------------------------------- links
#: A path into the repository (or out of it: ``../``) as the texts cite one.
_PATH = re.compile(r"(?<![\w./-])((?:\.\./|(?:controller_fmu|plants|scenarios|hyperstable|tests|docs|\.ci)/)"
                   r"[\w./-]*[\w-])")


def _texts():
    yield ROOT / "README.md", (ROOT / "README.md").read_text()
    for path in sorted((ROOT / "docs").rglob("*.md")):
        yield path, path.read_text()
    for path in _sources():
        tree = ast.parse(path.read_text())
        docs = [ast.get_docstring(n) for n in ast.walk(tree)
                if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))]
        yield path, "\n".join(d for d in docs if d)


def test_every_path_the_readme_docs_and_docstrings_cite_exists_in_the_repository():
    missing = []
    for path, text in _texts():
        for m in _PATH.finditer(text):
            ref = m.group(1)
            if ref.endswith(".fmu") and not ref.startswith("../"):
                continue            # an FMU is what a command writes (git ignores them), not a file we ship
            if ref.startswith("../") or not (ROOT / ref).exists():
                missing.append(f"{path.relative_to(ROOT)}: {ref}")
    assert not missing, "\n".join(missing)


def test_markdown_links_resolve():
    missing = []
    for path, text in _texts():
        if path.suffix != ".md":
            continue
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text):
            if "://" in target:
                continue
            if not (path.parent / target).exists():
                missing.append(f"{path.relative_to(ROOT)}: {target}")
    assert not missing, "\n".join(missing)


@pytest.mark.parametrize("kind, allowed, forbidden", [
    ("controller", "controller_fmu/core/", "plants/"),
    ("plant", "plants/", "controller_fmu/core/"),
])
def test_a_python_backend_fmu_ships_only_the_code_of_its_kind(kind, allowed, forbidden):
    from controller_fmu.fmu.build import shipped_files
    files = shipped_files(kind)
    assert any(f.startswith(allowed) for f in files)
    assert not any(f.startswith(forbidden) for f in files)
    assert not any(f.startswith(("scenarios/", "hyperstable/")) or f.endswith(("export.py", "cli.py"))
                   for f in files)
