"""The house: layers whose imports point down, no import dodging a cycle, links that resolve.

Layers, bottom up: ``plants`` and ``controller_fmu.core`` (numpy only), the FMU layer
(the rest of ``controller_fmu``), ``scenarios``, and the ``hyperstable`` command.  Inside
``scenarios``, rooms (``commands``, ``studies``, ``scenario``, ``analysis``, ``cosim``, in the order
its ``__init__`` lists them), each importing only from itself and the rooms below it.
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
    mods = _loaded_after("import scenarios, scenarios.commands.cli, scenarios.scenario.runner, scenarios.cosim.master, "
                         "scenarios.studies.bench")
    assert "scenarios.scenario.runner" in mods
    assert "hyperstable" not in _top(mods)


SCENARIOS = ROOT / "scenarios"
#: Folders of ``scenarios`` that hold code but are no room: the example plant FMU's builder (imports no room).
NOT_ROOMS = ("examples",)


def _rooms() -> list:
    """The rooms of ``scenarios``, top down, as its ``__init__`` docstring numbers them."""
    doc = ast.get_docstring(ast.parse((SCENARIOS / "__init__.py").read_text()))
    return re.findall(r"^\d+\. ``(\w+)/``", doc, re.M)


def _imported(path: Path):
    """``(line, module)`` for every module of ``scenarios`` that the file at ``path`` imports,
    relative imports resolved, ``from package import module`` naming the module."""
    package = path.relative_to(ROOT).with_suffix("").parts[:-1]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [(alias.name, []) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = list(package[:len(package) - node.level + 1]) if node.level else []
            base += node.module.split(".") if node.module else []
            targets = [(".".join(base), [alias.name for alias in node.names])]
        else:
            continue
        for module, names in targets:
            if module.split(".")[0] != "scenarios":
                continue
            folder = ROOT.joinpath(*module.split("."))
            subs = [n for n in names if (folder / f"{n}.py").is_file() or (folder / n / "__init__.py").is_file()]
            for name in subs or [None]:
                yield node.lineno, module + (f".{name}" if name else "")


def test_the_rooms_of_scenarios_are_listed_and_hold_every_module():
    rooms = _rooms()
    assert len(rooms) >= 5 and len(set(rooms)) == len(rooms), rooms
    folders = {p.parent.name for p in SCENARIOS.glob("*/__init__.py")}
    assert folders == set(rooms) | set(NOT_ROOMS)
    assert [p.name for p in SCENARIOS.glob("*.py")] == ["__init__.py"], "a module of scenarios/ belongs in a room"


def test_the_rooms_of_scenarios_import_only_their_own_and_the_rooms_below():
    rooms = _rooms()
    bad = []
    for path in sorted(SCENARIOS.rglob("*.py")):
        parts = path.relative_to(SCENARIOS).parts
        if len(parts) == 1:
            continue                                 # the package's own names, from the rooms
        for line, module in _imported(path):
            target = module.split(".")[1] if "." in module else None
            where = f"{path.relative_to(ROOT)}:{line} imports {module}"
            if parts[0] in NOT_ROOMS:
                bad.append(f"{where}: {parts[0]}/ imports no room")
            elif target in NOT_ROOMS:
                continue
            elif target not in rooms:
                bad.append(f"{where}: a room imports from a room, not from the package")
            elif rooms.index(target) < rooms.index(parts[0]):
                bad.append(f"{where}: room {parts[0]} is below room {target}")
    assert not bad, "\n".join(bad)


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
