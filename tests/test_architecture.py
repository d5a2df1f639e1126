"""The house rules of runtime/, checked from the source: layers, one-way flow, public names.

runtime/ is layered, bottom to top (a module may import its own layer and those below):

    errors.py, provenance.py      0  anyone may raise or record
    core/                         1  numerics on one generated model
    case/                         2  one case: configuration, files, run, results
    study/, optimize/             3  peers: neither imports the other
    report/                       4  tables and figures (the only place that imports matplotlib)
    api/                          5  the public Python API (`import fstdyn`)
    commands/, bench*.py          6  argparse faces (bench_commands.py: the bench's whole commands)
    cli.py                        7  the `fstdyn` command

core/model.py is the runtime's one door into the artefact store: no other runtime module
imports fstdyn.generated.store (the spec and manifest records of fstdyn.generated may be used
anywhere).
"""
from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
RUNTIME = ROOT / "runtime"

LAYERS = {"errors": 0, "provenance": 0, "core": 1, "case": 2, "study": 3, "optimize": 3,
          "report": 4, "api": 5, "commands": 6, "bench": 6,
          "bench_commands": 6, "cli": 7}
PEERS = {("study", "optimize"), ("optimize", "study")}


def _part(module: str) -> str | None:
    """The layer part of a dotted runtime module name ('fstdyn.runtime.core.model' -> 'core')."""
    if module == "fstdyn" or module.startswith("fstdyn.") and not module.startswith(
            ("fstdyn.runtime", "fstdyn.generated", "fstdyn.generator")):
        return "api"                               # the public package is runtime/api/
    if not module.startswith("fstdyn.runtime"):
        return None
    rest = module[len("fstdyn.runtime"):].lstrip(".")
    return rest.split(".")[0] or None


def _imports(path: Path, root: Path = RUNTIME) -> list[tuple[int, str]]:
    """(line, absolute module) of every import in a runtime file, nested ones included."""
    rel = path.relative_to(root).with_suffix("").parts
    package = ["fstdyn", "runtime", *rel[:-1]]
    if rel[0] == "api":                            # runtime/api/ is the package `fstdyn`
        package = ["fstdyn", *rel[1:-1]]
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.append((node.lineno, mod))
            out += [(node.lineno, f"{mod}.{a.name}") for a in node.names]
    return out


def layer_violations(root: Path = RUNTIME) -> list[str]:
    """Every import that goes up a layer or across the study/optimize peers."""
    bad = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root).with_suffix("").parts
        here = rel[0]
        if here not in LAYERS:
            continue
        for line, mod in _imports(path, root):
            there = _part(mod)
            if there is None or there not in LAYERS or there == here:
                continue
            if LAYERS[there] > LAYERS[here] or (here, there) in PEERS:
                bad.append(f"{path.relative_to(root).as_posix()}:{line}: {here} imports {mod} ({there})")
    return bad


def test_every_runtime_module_sits_in_a_layer():
    loose = [p.name for p in RUNTIME.glob("*.py") if p.stem not in LAYERS and p.name != "__init__.py"]
    folders = [p.name for p in RUNTIME.iterdir() if p.is_dir() and p.name not in LAYERS
               and p.name not in ("data", "__pycache__")]
    assert not loose and not folders, (loose, folders)


def test_no_layer_imports_one_above_it():
    assert layer_violations() == []


def test_the_layer_check_catches_a_wrong_import(tmp_path):
    """A copy of runtime/ with core importing the case layer must be caught."""
    import shutil
    copy = tmp_path / "runtime"
    shutil.copytree(RUNTIME, copy, ignore=shutil.ignore_patterns("__pycache__"))
    bad = copy / "core" / "model.py"
    bad.write_text(bad.read_text() + "\nfrom fstdyn.runtime.case.config import CaseConfig\n")
    peer = copy / "study" / "stats.py"
    peer.write_text(peer.read_text() + "\nfrom fstdyn.runtime.optimize import design\n")
    found = layer_violations(copy)
    assert any("core/model.py" in v and "case" in v for v in found), found
    assert any("study/stats.py" in v and "optimize" in v for v in found), found


STORE = "fstdyn.generated.store"
STORE_DOOR = "core/model.py"


def store_importers(root: Path = RUNTIME) -> list[str]:
    """Every import of the artefact store outside core/model.py (`import fstdyn.generated.store`,
    `from fstdyn.generated import store`, `from fstdyn.generated.store import ...`)."""
    bad = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        if rel == STORE_DOOR:
            continue
        for line, mod in _imports(path, root):
            if mod == STORE or mod.startswith(STORE + "."):
                bad.append(f"{rel}:{line}: imports {mod}")
    return sorted(set(bad))


def test_only_core_model_imports_the_artefact_store():
    assert store_importers() == []


def test_the_store_check_catches_a_wrong_import(tmp_path):
    """A copy of runtime/ where core/statics.py and case/run.py reach the store must be caught,
    in each spelling of the import."""
    import shutil
    copy = tmp_path / "runtime"
    shutil.copytree(RUNTIME, copy, ignore=shutil.ignore_patterns("__pycache__"))
    for rel, line in (("core/statics.py", "from fstdyn.generated import store"),
                      ("case/run.py", "    from fstdyn.generated.store import load"),
                      ("study/tasks.py", "import fstdyn.generated.store as s")):
        bad = copy / rel
        indent = "def f():\n" if line.startswith(" ") else ""
        bad.write_text(bad.read_text() + f"\n{indent}{line}\n")
    found = store_importers(copy)
    for rel in ("core/statics.py", "case/run.py", "study/tasks.py"):
        assert any(v.startswith(rel) for v in found), (rel, found)
    assert not any(v.startswith(STORE_DOOR) for v in found)


def test_matplotlib_only_in_report_and_never_a_backend_at_import():
    for path in RUNTIME.rglob("*.py"):
        text = path.read_text()
        rel = path.relative_to(RUNTIME)
        if rel.parts[0] != "report":
            assert not any(m.split(".")[0] == "matplotlib" for _, m in _imports(path)), rel
        assert "matplotlib.use(" not in text, rel


def test_no_module_reaches_into_another_modules_private_names():
    """Shared code has public names: no `from x import _y`, no `module._y` across modules."""
    bad = []
    for path in sorted([*RUNTIME.rglob("*.py"), *(ROOT / "generator").glob("*.py"),
                        *(ROOT / "generated").glob("*.py"), *(ROOT / "tests").glob("*.py")]):
        tree = ast.parse(path.read_text())
        modules = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("fstdyn"):
                for a in node.names:
                    modules.add(a.asname or a.name)
                    if a.name.startswith("_"):
                        bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: import {a.name}")
            elif isinstance(node, ast.Import):
                modules |= {a.asname or a.name for a in node.names if a.name.startswith("fstdyn")}
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                    and node.value.id in modules and node.attr.startswith("_") \
                    and not node.attr.startswith("__"):
                bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: {node.value.id}.{node.attr}")
    assert bad == []


@pytest.mark.parametrize("folder", ["generator", "generated"])
def test_one_way_flow_generator_generated_runtime(folder):
    """Neither the generator nor the artefact store imports the runtime or the public API (the
    generator uses the store's spec and artefact types; the store calls the generator on a miss)."""
    pattern = re.compile(r"^\s*(?:import\s+fstdyn\s*$|from\s+fstdyn\s+import|(?:import|from)\s+"
                         r"fstdyn\.runtime\b)", re.M)
    for path in (ROOT / folder).glob("*.py"):
        assert not pattern.search(path.read_text()), path


def test_runtime_never_imports_sympy_or_the_generator_when_the_model_exists():
    from fstdyn.runtime.core.model import isolator_law
    isolator_law()                                 # the artefact exists: no generation needed
    code = ("import sys; from fstdyn.runtime import cli; "
            "from fstdyn.runtime.core import isolator, groups; "
            "isolator.evaluate(groups.shipped().get('case4')); "
            "bad = [m for m in sys.modules if m == 'sympy' or m.startswith('fstdyn.generator')]; "
            "print(bad); sys.exit(1 if bad else 0)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
    pattern = re.compile(r"^\s*(import|from)\s+(sympy|fstdyn\.generator|\.\.generator)\b", re.M)
    for p in RUNTIME.rglob("*.py"):
        assert not pattern.search(p.read_text()), p


def test_the_api_is_only_ever_imported_as_fstdyn():
    """runtime/api/ is the package `fstdyn`; importing it as fstdyn.runtime.api would load its
    modules twice, under two names (two Case classes)."""
    bad = []
    for path in sorted([*RUNTIME.rglob("*.py"), *(ROOT / "tests").glob("*.py"),
                        *(ROOT / "examples").glob("*.py")]):
        for line, mod in _imports(path) if path.is_relative_to(RUNTIME) else \
                [(n.lineno, n.module or "") for n in ast.walk(ast.parse(path.read_text()))
                 if isinstance(n, ast.ImportFrom)]:
            if mod.startswith("fstdyn.runtime.api"):
                bad.append(f"{path.relative_to(ROOT)}:{line}: {mod}")
    assert bad == []
