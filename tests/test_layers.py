"""The import graph: no cycles, and no import against the layering.

The nodes are the product's packages (`usv_companion.control`, `usv_companion.mavlink`, ...,
and the `sitl` package as one node) and its few top-level modules: a module inside a package
stands for the package. Each node has a layer; a node imports only nodes of its own layer or
below, and the graph between nodes has no cycle. From the bottom: the typed configuration
sections and the compiled-or-plain switch; the one copy of the dynamics; the controller and
the target table (the functional core); the protocol core and the offline simulator; the
mission file and its settings; the one place that assembles the parts; the shells (service,
SITL); what reads a finished run, and the live page (a view of the service); the harnesses,
the demo and the benchmarks; the commands. Every node must have a layer, so a new package
is placed deliberately.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

#: Layers from the bottom; a node may import nodes of its layer or a lower one.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("usv_companion", "usv_companion.schema", "usv_companion.jit", "usv_companion.optional_import"),
    ("usv_companion.model",),
    ("usv_companion.control",),
    ("usv_companion.mavlink", "usv_companion.simulation"),
    ("usv_companion.settings",),
    ("usv_companion.assemble",),
    ("usv_companion.service", "sitl"),
    ("usv_companion.results", "usv_companion.live"),
    ("usv_companion.harness", "usv_companion.demo", "usv_companion.benchmarks"),
    ("usv_companion.commands",),
    ("usv_companion.cli", "usv_companion.__main__"),
)
LAYER = {node: i for i, nodes in enumerate(LAYERS) for node in nodes}


def modules() -> Iterator[tuple[str, Path]]:
    """(dotted name, path) of every module of the product."""
    for root in ("usv_companion", "sitl"):
        for path in sorted((REPO / root).rglob("*.py")):
            parts = path.relative_to(REPO).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            yield ".".join(parts), path


MODULES = dict(modules())


def node(module: str) -> str:
    """The graph node a module belongs to (see the module docstring)."""
    parts = module.split(".")
    if parts[0] == "sitl":
        return "sitl"
    return ".".join(parts[:2])


def imports(module: str, path: Path) -> set[str]:
    """Product modules that `module` imports (at any depth in the file)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out: set[str] = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.Import):
            out |= {a.name for a in n.names}
        elif isinstance(n, ast.ImportFrom):
            base = n.module or ""
            if n.level:
                up = package.split(".")[: len(package.split(".")) - (n.level - 1)]
                base = ".".join([*up, base] if base else up)
            for a in n.names:
                full = f"{base}.{a.name}"
                out.add(full if full in MODULES else base)
    return {m for m in out if m in MODULES}


def graph() -> dict[str, set[str]]:
    edges: dict[str, set[str]] = {}
    for module, path in MODULES.items():
        src = node(module)
        edges.setdefault(src, set())
        edges[src] |= {node(m) for m in imports(module, path)} - {src}
    return edges


def cycle(edges: dict[str, set[str]]) -> list[str]:
    """One cycle of the graph, or [] if it has none (depth-first search)."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str]:
        state[n] = 1
        stack.append(n)
        for m in sorted(edges.get(n, ())):
            if state.get(m) == 1:
                return [*stack[stack.index(m) :], m]
            if m not in state and (found := visit(m)):
                return found
        stack.pop()
        state[n] = 2
        return []

    for n in sorted(edges):
        if n not in state and (found := visit(n)):
            return found
    return []


def test_every_node_has_a_layer() -> None:
    assert not set(graph()) - set(LAYER), "place these in LAYERS"


def upward(modules: dict[str, Path]) -> list[str]:
    """Each import of `modules` that reaches a higher layer than its own."""
    return [
        f"{module} imports {other}"
        for module, path in modules.items()
        for other in imports(module, path)
        if LAYER.get(node(other), -1) > LAYER.get(node(module), -1)
    ]


def test_no_import_against_the_layering() -> None:
    wrong = upward(MODULES)
    assert not wrong, "\n".join(wrong)


def test_a_planted_upward_import_is_found(tmp_path: Path) -> None:
    planted = tmp_path / "planted.py"
    planted.write_text("from usv_companion.service.companion import Service\n")
    found = upward({**MODULES, "usv_companion.control.planted": planted})
    assert found == ["usv_companion.control.planted imports usv_companion.service.companion"]


def test_the_import_graph_has_no_cycle() -> None:
    found = cycle(graph())
    assert not found, " -> ".join(found)


def test_the_cycle_finder_finds_a_cycle() -> None:
    assert cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert cycle({"a": {"b"}, "b": {"c"}, "c": set()}) == []


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("from usv_companion import assemble", {"usv_companion.assemble"}),
        ("from usv_companion.control.barrier import TargetState",
         {"usv_companion.control.barrier"}),
        ("def f():\n    import sitl.launch", {"sitl.launch"}),
        ("from .autopilot import Message", {"sitl.autopilot"}),
    ],
)
def test_imports_are_resolved_to_modules(tmp_path: Path, text: str, expected: set[str]) -> None:
    sample = tmp_path / "sample.py"
    sample.write_text(text + "\n")
    assert imports("sitl.sample", sample) == expected
