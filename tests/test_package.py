"""The package's shape: every module imports on its own, the import graph has no cycle, modules
and functions stay small, and DVC's stages depend on all the code they run."""

from __future__ import annotations

import ast
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src"
PKG = SRC / "marinesnow"


def modules() -> list[str]:
    import marinesnow

    return ["marinesnow"] + sorted(m.name for m in pkgutil.walk_packages(marinesnow.__path__, "marinesnow."))


def module_file(name: str) -> Path:
    base = SRC.joinpath(*name.split("."))
    return base / "__init__.py" if base.is_dir() else base.with_suffix(".py")


def imports_of(path: Path, name: str | None, toplevel_only: bool = False) -> set[str]:
    """The ``marinesnow`` modules that ``path`` imports (module ``name``; None for a script)."""
    tree = ast.parse(path.read_text())
    pkg = (name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]) if name else []
    found = set()
    nodes = tree.body if toplevel_only else ast.walk(tree)
    for node in nodes:
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == "marinesnow"}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = ".".join(pkg[: len(pkg) - node.level + 1] + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            if base.split(".")[0] != "marinesnow":
                continue
            for a in node.names:  # `from pkg import module` names a module
                sub = f"{base}.{a.name}"
                found.add(sub if module_file(sub).exists() else base)
    if name and "importlib.import_module(" in path.read_text():
        # a dynamic import (report sections, stage CLIs) loads modules of its own package by name
        own = name if path.name == "__init__.py" else name.rpartition(".")[0]
        found |= {m for m in modules() if m.startswith(own + ".")}
    return {m for m in found if module_file(m).exists()}


def closure(script: Path) -> set[str]:
    """Every package module that running ``script`` can import (function-level imports too),
    with the packages whose ``__init__`` runs on the way."""
    todo, seen = list(imports_of(script, None)), set()
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        parts = m.split(".")
        todo += [".".join(parts[:i]) for i in range(1, len(parts))]  # parent packages run first
        todo += list(imports_of(module_file(m), m))
    return seen


@pytest.mark.parametrize("name", modules())
def test_each_module_imports_on_its_own(name):
    r = subprocess.run([sys.executable, "-c", f"import {name}"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]


def test_import_graph_is_acyclic():
    # module-level imports only: an import inside a function runs after both modules loaded
    graph = {m: imports_of(module_file(m), m, toplevel_only=True) - {m} for m in modules()}
    # a package's __init__ that imports its own submodules is fine; a submodule importing back is the cycle
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(m):
        state[m] = 1
        path.append(m)
        for n in graph.get(m, ()):
            if state.get(n) == 1:
                raise AssertionError("import cycle: " + " -> ".join(path[path.index(n):] + [n]))
            if not state.get(n):
                visit(n)
        path.pop()
        state[m] = 2

    for m in graph:
        if not state.get(m):
            visit(m)


def _functions(tree):
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node


def test_modules_and_functions_stay_small():
    # the simulator's renderer is one long numeric pipeline per frame: exempt from the function bound
    too_long, too_big = [], []
    for path in PKG.rglob("*.py"):
        text = path.read_text()
        rel = path.relative_to(PKG)
        if text.count("\n") > 420:
            too_big.append(f"{rel}: {text.count(chr(10))} lines")
        if rel.parts[0] == "sim":
            continue
        for fn in _functions(ast.parse(text)):
            n = fn.end_lineno - fn.lineno + 1
            if n > 80:
                too_long.append(f"{rel}:{fn.lineno} {fn.name}: {n} lines")
    assert not too_big, too_big
    assert not too_long, too_long


def test_dvc_stages_depend_on_all_the_code_they_run():
    """Walk the imports of each stage's scripts: every module they can import lies under one
    of the stage's deps (so editing it makes `dvc repro` rerun the stage)."""
    stages = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]
    checked = 0
    for name, stage in stages.items():
        deps = [REPO / d for d in stage.get("deps", [])]
        scripts = [d for d in deps if d.suffix == ".py" and "workflow/scripts" in str(d)]
        assert scripts, f"stage {name} names no workflow/scripts/*.py"
        for script in scripts:
            for m in closure(script):
                f = module_file(m)
                assert any(f == d or d in f.parents for d in deps), \
                    f"dvc.yaml stage {name}: {script.name} imports {m} ({f.relative_to(REPO)}), which no dep covers"
                checked += 1
    assert checked > 30
