"""The import graph of the project: no cycle, arrows one way between the layers.

Every ``.py`` of the three layer folders and the facade is parsed with ``ast``;
every import counts (at module level, inside functions, under ``TYPE_CHECKING``),
relative ones resolved against the module's package.  ``from pkg import name``
counts as an import of ``pkg.name`` when that is a module, else of ``pkg``.
"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: folder -> import package (pyproject's package-dir mapping)
PACKAGES = {"ftcfmu": "ftcfmu", "components": "ftcfmu.components", "fmus": "ftcfmu.fmus",
            "orchestration": "ftcfmu.orchestration"}


def project_modules() -> dict[str, Path]:
    mods = {}
    for folder, pkg in PACKAGES.items():
        for f in sorted((ROOT / folder).glob("*.py")):
            mods[pkg if f.stem == "__init__" else f"{pkg}.{f.stem}"] = f
    return mods


def imports_of(name: str, path: Path, modules: set[str]) -> list[tuple[str, int]]:
    """(imported name, line) for every import statement in the file."""
    package = name if path.stem == "__init__" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            for a in node.names:
                sub = f"{mod}.{a.name}"
                out.append((sub if sub in modules else mod, node.lineno))
    return out


def graph() -> dict[str, set[str]]:
    mods = project_modules()
    names = set(mods)
    g: dict[str, set[str]] = {m: set() for m in mods}
    for m, p in mods.items():
        for imp, _ in imports_of(m, p, names):
            # importing a.b.c runs a and a.b too: the deepest project module named is the edge
            while imp and imp not in names:
                imp = imp.rpartition(".")[0]
            if imp and imp != m and not m.startswith(imp + ".") and imp != "ftcfmu":
                g[m].add(imp)
    return g


def find_cycle(g: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(g[n]):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state and (c := visit(m)):
                return c
        state[n] = 2
        stack.pop()
        return None

    for n in sorted(g):
        if n not in state and (c := visit(n)):
            return c
    return None


def test_finder_sees_a_cycle():
    """The cycle finder itself, on a three-module loop and on a tree."""
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_imports_inside_functions_and_type_checking_count(tmp_path):
    src = tmp_path / "m.py"
    src.write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .x import A\n"
                   "def f():\n    from . import y\n    import ftcfmu.orchestration.z\n")
    got = {i for i, _ in imports_of("ftcfmu.orchestration.m", src, {"ftcfmu.orchestration.y"})}
    assert {"ftcfmu.orchestration.x", "ftcfmu.orchestration.y", "ftcfmu.orchestration.z"} <= got


def test_no_import_cycle():
    cycle = find_cycle(graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_layer_arrows_point_one_way():
    g = graph()
    for m, deps in g.items():
        for d in deps:
            if m.startswith("ftcfmu.components"):
                assert not d.startswith(("ftcfmu.fmus", "ftcfmu.orchestration")), f"{m} imports {d}"
            if m.startswith("ftcfmu.fmus"):
                assert not d.startswith("ftcfmu.orchestration"), f"{m} imports {d}"


def test_no_bare_layer_imports():
    mods = project_modules()
    bad = [f"{p.relative_to(ROOT)}:{line}: {imp}" for m, p in mods.items()
           for imp, line in imports_of(m, p, set(mods))
           if imp.split(".")[0] in ("components", "fmus", "orchestration")]
    assert not bad, "import the layers as ftcfmu.<layer>: " + "; ".join(bad)
