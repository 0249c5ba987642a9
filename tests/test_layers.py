"""The import graph of ``src/ipcontrol``: every import of an ``ipcontrol`` module (at
module level, inside functions and under ``TYPE_CHECKING``) goes to the importer's own
layer or below (:data:`ipcontrol._layers.LAYERS`), and no modules import each other in
a cycle of imports that run (module level or inside functions; an import under
``TYPE_CHECKING`` never runs, so it names a type without closing a cycle)."""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

import ipcontrol
from ipcontrol._layers import LAYERS, layer_of

SRC = Path(ipcontrol.__file__).resolve().parent


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(SRC.rglob("*.py"))}


def _type_checking_nodes(tree: ast.Module) -> set[int]:
    """Ids of the import statements under an ``if TYPE_CHECKING:`` block."""
    out: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If):
            test = node.test
            name = test.id if isinstance(test, ast.Name) else test.attr if isinstance(test, ast.Attribute) else ""
            if name == "TYPE_CHECKING":
                for stmt in node.body:
                    out.update(id(n) for n in ast.walk(stmt))
    return out


def _imports(name: str, path: Path, modules: dict[str, Path], *, runtime_only: bool = False) -> Iterator[str]:
    """Every ``ipcontrol`` module ``name`` imports (``from pkg import sub`` names the
    submodule; ``from pkg import attr`` the package); ``runtime_only``: leave out the
    imports under ``TYPE_CHECKING``."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    skip = _type_checking_nodes(tree) if runtime_only else set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "ipcontrol":
                    yield alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "ipcontrol":
                continue
            attrs = [a.name for a in node.names if f"{target}.{a.name}" not in modules]
            if attrs:
                yield target
            for alias in node.names:
                if f"{target}.{alias.name}" in modules:
                    yield f"{target}.{alias.name}"


def _graph(*, runtime_only: bool = False) -> dict[str, set[str]]:
    modules = _modules()
    return {name: set(_imports(name, path, modules, runtime_only=runtime_only)) for name, path in modules.items()}


def test_every_module_has_a_layer() -> None:
    missing = [m for m in _modules() if _layer_or_none(m) is None]
    assert not missing, f"modules of no layer (add them to ipcontrol._layers.LAYERS): {missing}"


def _layer_or_none(module: str) -> int | None:
    try:
        return layer_of(module)
    except KeyError:
        return None


def test_imports_go_to_the_same_layer_or_below() -> None:
    names = [layer for layer, _, _ in LAYERS]
    bad = []
    for src, targets in sorted(_graph().items()):
        for dst in sorted(targets):
            a, b = layer_of(src), layer_of(dst)
            if b > a:
                bad.append(f"{src} ({names[a]}) imports {dst} ({names[b]})")
    assert not bad, "imports of a higher layer:\n" + "\n".join(bad)


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    counter = 0

    def visit(v: str) -> None:
        nonlocal counter
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in graph:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles() -> None:
    cycles = _cycles(_graph(runtime_only=True))
    assert not cycles, "modules that import each other in a cycle:\n" + "\n".join(" <-> ".join(c) for c in cycles)


def test_the_checks_catch_an_upward_import_and_a_cycle() -> None:
    assert layer_of("ipcontrol.sim.runner") > layer_of("ipcontrol.policies.base")
    assert layer_of("ipcontrol") == len(LAYERS) - 1
    with pytest.raises(KeyError):
        layer_of("ipcontrol.nowhere")
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_the_graph_sees_function_level_and_type_checking_imports(tmp_path: Path) -> None:
    code = (
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    from ipcontrol.sim.config import TrialConfig\n"
        "def f():\n    from ipcontrol import _compiled\n    import ipcontrol.world.world\n"
        "from . import base\n"
    )
    path = tmp_path / "ipcontrol" / "policies" / "x.py"
    path.parent.mkdir(parents=True)
    path.write_text(code)
    modules = {"ipcontrol._compiled": path, "ipcontrol.policies.base": path}
    found = set(_imports("ipcontrol.policies.x", path, modules))
    assert found == {"ipcontrol.sim.config", "ipcontrol._compiled", "ipcontrol.world.world", "ipcontrol.policies.base"}
    running = set(_imports("ipcontrol.policies.x", path, modules, runtime_only=True))
    assert running == found - {"ipcontrol.sim.config"}


def test_the_simulation_imports_no_registry_and_no_task() -> None:
    """``ipcontrol.sim`` is handed its controller: it sits above the tasks and the
    registry in the layer order, yet imports neither."""
    bad = [
        f"{src} imports {dst}"
        for src, targets in sorted(_graph().items())
        if src == "ipcontrol.sim" or src.startswith("ipcontrol.sim.")
        for dst in sorted(targets)
        if dst.split(".")[1] in ("controllers", "tasks", "cascade")
    ]
    assert not bad, "\n".join(bad)
