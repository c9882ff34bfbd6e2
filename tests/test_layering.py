"""The package's import graph follows the pipeline: no circle, no arrow back up.

Floors, bottom to top (README, "Map of the package"): the base modules at the
package's top level; ``data``; ``model``; ``train``; ``render``; ``evaluate``;
``jobs``; ``cli``. A module may import its own floor or a lower one. Every
import counts, also one inside a function (a lazy import is still a
dependency). The package's ``__init__`` is the public entry point above every
floor: it may import anything, and nothing inside the package imports it.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "neubtf_mi"
FLOORS = ("", "data", "model", "train", "render", "evaluate", "jobs", "cli")
ROOT = "neubtf_mi"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def imports_of(name: str, path: Path, known: set[str]) -> set[str]:
    """The package modules that ``name`` (file ``path``) imports, anywhere in it."""
    pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            # ``from pkg import sub`` imports the submodule ``pkg.sub``.
            targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in known else mod
                       for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in known:         # ``import neubtf_mi.x.y`` -> the module
                t = t.rpartition(".")[0]
            if t and t != name:
                out.add(t)
    return out


def floor(name: str) -> int:
    if name == ROOT:
        return len(FLOORS)
    parts = name.split(".")
    sub = parts[1] if len(parts) > 2 or (len(parts) == 2 and parts[1] in FLOORS) else ""
    return FLOORS.index(sub)


def graph() -> dict[str, set[str]]:
    mods = modules()
    return {n: imports_of(n, p, set(mods)) for n, p in mods.items()}


def test_every_module_is_on_a_floor():
    for name in modules():
        parts = name.split(".")
        if len(parts) > 2 or (len(parts) == 2 and (PACKAGE / parts[1]).is_dir()):
            assert parts[1] in FLOORS, f"{name}: sub-package {parts[1]!r} is on no floor"


def up_arrows(g) -> list[str]:
    def where(m):
        return "the package root" if floor(m) == len(FLOORS) else FLOORS[floor(m)] or "base"
    return [f"{a} ({where(a)}) imports {b} ({where(b)})"
            for a, targets in g.items() if a != ROOT
            for b in sorted(targets) if floor(b) > floor(a)]


def circles(g) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in g[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in g:
        if v not in index:
            visit(v)
    return found


def test_no_import_goes_up_a_floor():
    bad = up_arrows(graph())
    assert not bad, "imports that go up a floor:\n" + "\n".join(bad)


def test_no_import_circle():
    found = circles(graph())
    assert not found, "import circles: " + "; ".join(" <-> ".join(c) for c in found)


def test_the_checks_see_a_bad_graph():
    """The walk finds what it looks for: a planted arrow up, a planted circle."""
    g = graph()
    assert "neubtf_mi.model.config" in g["neubtf_mi.model.neural_btf"]
    planted = {k: set(v) for k, v in g.items()}
    planted["neubtf_mi.data.dataset"].add("neubtf_mi.render.bsdf")
    assert any(a.startswith("neubtf_mi.data.dataset") for a in up_arrows(planted))
    planted["neubtf_mi.model.config"].add("neubtf_mi.model.neural_btf")
    assert any({"neubtf_mi.model.config", "neubtf_mi.model.neural_btf"} <= set(c)
               for c in circles(planted))
