"""The layering of the code is a contract: import-linter checks it (pyproject.toml [tool.importlinter]), grimp's
import graph shows no cycles, and no Blender-free module imports bpy at module level."""

from __future__ import annotations

import ast
import subprocess
import sys
import tomllib
from pathlib import Path

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")
BLENDER_MODULES = {"bpy", "bpy_extras", "mathutils", "bmesh"}
#: where a module-level ``import bpy`` is allowed: the Blender-facing layer, the operators and the nodes
BLENDER_FACING = ("addon/blender/", "operators/", "nodes/")


def _lint(config: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(LINT_IMPORTS), "--config", str(config), "--no-cache"], capture_output=True, text=True,
                          cwd=ROOT, timeout=300)


def test_import_contracts_are_kept():
    res = _lint(ROOT / "pyproject.toml")
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-2000:]
    assert "2 kept, 0 broken" in res.stdout


def test_contract_catches_a_violation(tmp_path):
    """The same tool on the same graph breaks a contract that reverses two layers (so 'kept' is not vacuous)."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    layers = next(c for c in cfg["contracts"] if c["type"] == "layers")["layers"]
    swapped = [layers[-2], layers[-3]]  # physics above skin: skin imports physics everywhere
    text = (f'[tool.importlinter]\nroot_package = "{cfg["root_package"]}"\n\n[[tool.importlinter.contracts]]\n'
            f'name = "reversed"\ntype = "layers"\nlayers = {swapped!r}\n').replace("'", '"')
    (tmp_path / "pyproject.toml").write_text(text)
    res = _lint(tmp_path / "pyproject.toml")
    assert res.returncode != 0 and "BROKEN" in res.stdout, res.stdout[-2000:]


def _cycles(graph) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    adj = {m: sorted(graph.find_modules_directly_imported_by(m)) for m in graph.modules}
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]
    for root in sorted(adj):
        if root in index:
            continue
        work = [(root, iter(adj[root]))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in adj:
                    continue
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(adj[w])))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    x = stack.pop()
                    on.discard(x)
                    comp.append(x)
                    if x == v:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


class _FakeGraph:
    def __init__(self, edges: dict[str, set[str]]):
        self.modules = set(edges) | {m for v in edges.values() for m in v}
        self._edges = edges

    def find_modules_directly_imported_by(self, m):
        return self._edges.get(m, set())


def test_cycle_finder_finds_a_cycle():
    g = _FakeGraph({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}})
    assert _cycles(g) == [["a", "b", "c"]]
    assert _cycles(_FakeGraph({"a": {"b"}, "b": {"c"}})) == []


def test_no_import_cycles():
    """No two modules import each other, directly or around a loop (imports inside functions included)."""
    assert _cycles(grimp.build_graph("multilayer_skin", cache_dir=None)) == []


def _module_level_imports(tree: ast.Module) -> set[str]:
    names = set()
    for node in tree.body:  # module level only: imports inside functions run when called
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


BLENDER_FREE = sorted(p for p in (q.relative_to(ROOT).as_posix() for q in ROOT.glob("addon/**/*.py"))
                      if not p.startswith(BLENDER_FACING))


@pytest.mark.parametrize("path", BLENDER_FREE)
def test_blender_free_modules_do_not_import_bpy(path):
    tree = ast.parse((ROOT / path).read_text())
    assert not _module_level_imports(tree) & BLENDER_MODULES


def test_module_level_scan_sees_bpy():
    assert _module_level_imports(ast.parse("import bpy\nfrom mathutils import Vector\n")) == {"bpy", "mathutils"}
    assert _module_level_imports(ast.parse("def f():\n    import bpy\n")) == set()
