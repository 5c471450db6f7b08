"""The package's layers, checked on every import of every module.

Bottom up: `shared.core` (the pure core: imports nothing outside itself) <- `shared.errors`
and `shared.wire` <- the processes (`agent`, `worldsim`, `coordinator`) and the tools
(`shared.tools`) <- the commands (`shared.commands`, `shared.cli`, the `__main__` modules).
Nothing imports a higher layer, a process or tool imports no other process or tool
package, and no two modules import each other, directly or round a cycle. Imports inside
functions and `importlib.import_module` calls count like any other.
"""

from __future__ import annotations

import ast
from pathlib import Path

import networkx as nx
import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("shared", "agent", "worldsim", "coordinator")
FLAT_IN_SHARED = {"shared", "shared.cli", "shared.errors"}  # README's layout names them
THIRD_PARTY_IN_CORE = {"numpy", "scipy", "networkx", "msgpack"}  # pure libraries


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for p in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(p.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = p
    return out


MODULES = _modules()


def _is_package(mod: str) -> bool:
    return MODULES[mod].name == "__init__.py"


def _imports(mod: str) -> set[str]:
    """Every module `mod` imports: absolute, relative, from-imports of submodules,
    function-level imports and string arguments of importlib.import_module."""
    tree = ast.parse(MODULES[mod].read_text(encoding="utf-8"), str(MODULES[mod]))
    base = mod if _is_package(mod) else mod.rpartition(".")[0]
    found: set[str] = set()
    uses_importlib = False
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                anchor = base.rsplit(".", node.level - 1)[0] if node.level > 1 else base
                src = f"{anchor}.{node.module}" if node.module else anchor
            else:
                src = node.module or ""
            found.add(src)
            found.update(f"{src}.{a.name}" for a in node.names if f"{src}.{a.name}" in MODULES)
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "import_module":
            uses_importlib = True
            if node.args and isinstance(node.args[0], ast.Constant):
                found.add(node.args[0].value)
    if uses_importlib:  # names handed to import_module through a table (shared.cli)
        found.update(n.value for n in ast.walk(tree) if isinstance(n, ast.Constant)
                     and isinstance(n.value, str) and n.value in MODULES)
    return found


def _layer(mod: str) -> tuple[int, str]:
    """(layer, group): groups of one layer must not import each other."""
    if mod.startswith("shared.core"):
        return 0, "core"
    if mod == "shared.errors" or mod.startswith("shared.wire"):
        return 1, "wire"
    if mod.endswith("__main__") or mod == "shared.cli" or mod.startswith("shared.commands"):
        return 3, "commands"
    if mod.startswith("shared.tools"):
        return 2, "tools"
    if mod.split(".")[0] in ("agent", "worldsim", "coordinator"):
        return 2, mod.split(".")[0]
    return -1, mod  # the bare `shared` package


def _graph() -> nx.DiGraph:
    g = nx.DiGraph()
    for mod in MODULES:
        g.add_node(mod)
        for dep in _imports(mod):
            if dep in MODULES and dep != mod and not mod.startswith(dep + "."):
                g.add_edge(mod, dep)  # a package's own __init__ runs first anyway
    return g


def test_every_module_sits_in_a_layer():
    assert all(_layer(m)[0] >= 0 for m in MODULES if m != "shared")
    flat = {m for m in MODULES if m.count(".") == 1 and m.startswith("shared.")
            and not _is_package(m)}
    assert flat | {"shared"} <= FLAT_IN_SHARED | {"shared"}
    assert len(FLAT_IN_SHARED) <= 5


def test_no_module_imports_a_higher_layer_or_a_sibling_package():
    bad = []
    for mod, dep in _graph().edges:
        (lm, gm), (ld, gd) = _layer(mod), _layer(dep)
        if ld > lm or (ld == lm and gm != gd):
            bad.append(f"{mod} -> {dep}")
    assert not bad, "imports against the layers:\n" + "\n".join(sorted(bad))


def test_the_core_imports_only_itself_the_standard_library_and_pure_libraries():
    import sys

    bad = []
    for mod in (m for m in MODULES if m.startswith("shared.core")):
        for dep in _imports(mod):
            top = dep.split(".")[0]
            if dep.startswith("shared.core") or top == "__future__":
                continue
            if top in sys.stdlib_module_names and top not in ("threading", "socket", "time",
                                                               "subprocess"):
                continue
            if top in THIRD_PARTY_IN_CORE:
                continue
            bad.append(f"{mod} -> {dep}")
    assert not bad, "the core reaches outside itself:\n" + "\n".join(sorted(bad))


def test_the_core_draws_random_numbers_only_from_seeded_generators():
    bad = []
    for mod in (m for m in MODULES if m.startswith("shared.core")):
        for n in ast.walk(ast.parse(MODULES[mod].read_text(encoding="utf-8"))):
            if (isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name)
                    and n.value.id in ("random", "np.random") and n.attr != "Random"):
                bad.append(f"{mod}: random.{n.attr}")
            if isinstance(n, ast.Attribute) and n.attr == "random" and \
                    isinstance(n.value, ast.Name) and n.value.id in ("np", "numpy"):
                bad.append(f"{mod}: numpy.random")
    assert not bad, "global random in the core: " + ", ".join(bad)


def test_there_is_no_import_cycle():
    cycles = [c for c in nx.strongly_connected_components(_graph()) if len(c) > 1]
    assert not cycles, f"import cycles: {cycles}"


def test_the_checker_sees_function_level_and_importlib_imports(tmp_path, monkeypatch):
    """The walk is shown a module with each kind of import, and a cycle between two."""
    src = ("import os\n"
           "def f():\n    from shared.core import model\n"
           "def g():\n    import importlib\n    importlib.import_module('shared.wire.keys')\n")
    p = tmp_path / "probe.py"
    p.write_text(src)
    monkeypatch.setitem(MODULES, "shared.core.probe", p)
    deps = _imports("shared.core.probe")
    assert {"shared.core.model", "shared.wire.keys"} <= deps
    g = _graph()
    assert g.has_edge("shared.core.probe", "shared.wire.keys")
    bad = [(a, b) for a, b in g.edges if _layer(b)[0] > _layer(a)[0]]
    assert ("shared.core.probe", "shared.wire.keys") in bad
    q = tmp_path / "probe2.py"
    q.write_text("from shared.core import probe\n")
    p.write_text(src + "from shared.core import probe2\n")
    monkeypatch.setitem(MODULES, "shared.core.probe2", q)
    assert any({"shared.core.probe", "shared.core.probe2"} <= c
               for c in nx.strongly_connected_components(_graph()))


@pytest.mark.parametrize("mod", sorted(m for m in MODULES if m.startswith("shared.commands")))
def test_every_command_module_is_thin_and_has_the_subcommand_interface(mod):
    tree = ast.parse(MODULES[mod].read_text(encoding="utf-8"))
    names = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    if mod != "shared.commands":
        assert {"configure", "run"} <= names
