"""The layering rules of the package, read from the source: what each layer may import."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "flock_mj"
LAYERS = ("env", "safety", "agent", "baselines", "adapters", "evaluation", "viz", "commands")
FORBIDDEN = {
    "env": {"safety", "agent", "baselines", "adapters", "evaluation", "viz", "policies",
            "policy_api", "cli", "commands"},
    "safety": {"agent", "baselines", "adapters", "evaluation", "viz", "policies", "cli",
               "commands"},
    "agent": {"baselines", "adapters", "evaluation", "viz", "policies", "cli", "commands"},
    "baselines": {"agent", "adapters", "evaluation", "viz", "policies", "cli", "commands"},
    "adapters": {"evaluation", "viz", "policies", "cli", "commands"},
    "evaluation": {"viz", "cli", "commands"},
    "viz": {"commands"},
    "cli": {"commands"},
    "config": {"commands"},
    "errors": {"commands"},
    "policies": {"evaluation", "viz", "cli", "commands"},
    "policy_api": {"env", "safety", "agent", "baselines", "adapters", "evaluation", "viz",
                   "policies", "cli", "commands", "config", "errors"},
}
"""Layer (or top-level module) -> the flock_mj subpackages and top-level modules it must not
import. `commands` (the user commands) is the top layer: only `flock_mj.__main__` imports it."""
LAZY_ONLY = {("adapters", "viz")}
"""(layer, layer above) pairs allowed inside a function only: adapters' render() frames."""
RANK = {"errors": 0, "policy_api": 0, "config": 1, "cli": 2,
        "env": 3, "safety": 4, "agent": 5, "baselines": 5, "adapters": 6, "policies": 7,
        "evaluation": 8, "viz": 9, "commands": 10, "__main__": 11}
"""Package level, bottom to top: env < safety < agent, baselines < adapters < evaluation < viz
< commands (safety, the barrier filter on observations, sits under both the training loop that
shields its exploration with it and the controllers wrapped in it). The top-level modules sit
where they belong: errors, policy_api (the policy contract), config and cli (flag parsing)
below every layer, policies (`load_policy`, which builds the controllers of baselines, agent
and adapters) between adapters and evaluation,
__main__ on top. Every import, lazy ones inside functions included, points strictly down
(agent and baselines never import each other), except the LAZY_ONLY allowances."""
GL_OR_PLOTS = ("matplotlib", "OpenGL", "mujoco.egl", "mujoco.osmesa", "mujoco.glfw",
               "dm_control._render")


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _imports(path: Path, top_level_only: bool = False) -> list[tuple[str, list[str]]]:
    """Every import in the file, module-level or lazy: (module, names imported from it)."""
    tree = ast.parse(path.read_text())
    out = []
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    for node in nodes:
        if isinstance(node, ast.Import):
            out += [(alias.name, []) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.module, [alias.name for alias in node.names]))
    return out


def _targets(module: str, names: list[str]) -> list[str]:
    """flock_mj modules an import statement loads (`from flock_mj.env import task` -> task)."""
    if not module.startswith("flock_mj"):
        return []
    found = [f"{module}.{n}" for n in names if f"{module}.{n}" in MODULES]
    return found or ([module] if module in MODULES else [])


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_the_tree_has_every_layer() -> None:
    for layer in LAYERS:
        assert f"flock_mj.{layer}" in MODULES, f"missing subpackage flock_mj/{layer}/"
    flat = sorted(m for m in MODULES if m.count(".") == 1 and _layer(m) not in LAYERS)
    assert flat == ["flock_mj.__main__", "flock_mj.cli", "flock_mj.config", "flock_mj.errors",
                    "flock_mj.policies", "flock_mj.policy_api"]


def test_only_the_entry_point_imports_the_commands() -> None:
    for module, path in MODULES.items():
        if _layer(module) == "commands" or module == "flock_mj.__main__":
            continue
        for imported, names in _imports(path):
            targets = _targets(imported, names)
            assert not any(_layer(t) == "commands" for t in targets), f"{module} imports {targets}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_layer_imports_a_layer_above_it(module: str) -> None:
    layer = _layer(module)
    banned = FORBIDDEN.get(layer, set())
    top = {t for i, n in _imports(MODULES[module], top_level_only=True) for t in _targets(i, n)}
    for imported, names in _imports(MODULES[module]):
        for target in _targets(imported, names):
            lazy_ok = (layer, _layer(target)) in LAZY_ONLY and target not in top
            assert lazy_ok or _layer(target) not in banned, f"{module} imports {target}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_only_viz_imports_plots_or_gl(module: str) -> None:
    if _layer(module) == "viz":
        return
    for imported, _ in _imports(MODULES[module]):
        assert not imported.startswith(GL_OR_PLOTS), f"{module} imports {imported}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _layer(m) == "viz"))
def test_viz_builds_no_environment(module: str) -> None:
    for imported, names in _imports(MODULES[module]):
        assert not (imported == "flock_mj.env.suite" and "load" in names), module
        assert imported != "flock_mj.env.vector", module
    tree = ast.parse(MODULES[module].read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            owner = node.func.value
            if isinstance(owner, ast.Name) and owner.id in ("suite", "flock_mj"):
                assert node.func.attr not in ("load", "load_vector"), \
                    f"{module} builds an environment ({owner.id}.{node.func.attr})"


def test_no_import_cycle() -> None:
    graph = {m: set() for m in MODULES}
    for module, path in MODULES.items():
        for imported, names in _imports(path):
            for target in _targets(imported, names):
                if target != module and not module.startswith(target + "."):
                    graph[module].add(target)
    # The package's own __init__ re-exports from below; it is not part of any layer.
    graph.pop("flock_mj")
    for edges in graph.values():
        edges.discard("flock_mj")
    state: dict[str, int] = {}

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                cycle = [*stack[stack.index(nxt):], nxt] if nxt in stack else [node, nxt]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt, [*stack, nxt])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])


def _package(module: str) -> str:
    """The package-level node of a module: its subpackage ("evaluation") or, for a top-level
    module, its own name ("policies")."""
    return module.split(".")[1]


def _package_graph() -> dict[str, dict[str, list[str]]]:
    """Package -> package it imports -> the module-level imports behind that edge ("a.b ->
    c.d"), lazy imports inside functions included, the LAZY_ONLY allowances left out. The
    package root (`flock_mj/__init__.py`, which re-exports lazily from below) is no node."""
    graph: dict[str, dict[str, list[str]]] = {}
    for module, path in MODULES.items():
        if module == "flock_mj":
            continue
        source = _package(module)
        top = {t for i, n in _imports(path, top_level_only=True) for t in _targets(i, n)}
        edges = graph.setdefault(source, {})
        for imported, names in _imports(path):
            for target in _targets(imported, names):
                if target == "flock_mj":
                    continue
                dest = _package(target)
                if dest == source or ((source, dest) in LAZY_ONLY and target not in top):
                    continue
                edges.setdefault(dest, []).append(f"{module} -> {target}")
    return graph


def test_every_package_has_a_rank() -> None:
    assert set(_package_graph()) <= set(RANK)
    assert set(RANK) - {"__main__"} <= {_package(m) for m in MODULES if m != "flock_mj"}


def test_package_imports_point_only_down() -> None:
    for source, edges in _package_graph().items():
        for dest, why in edges.items():
            assert RANK[dest] < RANK[source], (
                f"package {source} (rank {RANK[source]}) imports {dest} (rank {RANK[dest]}): "
                f"{why[:3]}")


def test_no_package_import_cycle() -> None:
    graph = {source: set(edges) for source, edges in _package_graph().items()}
    state: dict[str, int] = {}

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                raise AssertionError("package import cycle: "
                                     + " -> ".join([*stack[stack.index(nxt):], nxt]))
            if nxt not in state:
                visit(nxt, [*stack, nxt])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])


def test_the_package_graph_sees_lazy_imports(tmp_path: Path) -> None:
    """A function-level import counts: the check catches the cycle the module check missed
    (policies -> evaluation at module level, evaluation -> policies inside functions)."""
    lazy = tmp_path / "lazy.py"
    lazy.write_text("def f():\n    from flock_mj.policies import load_policy\n")
    assert _imports(lazy) == [("flock_mj.policies", ["load_policy"])]
    assert _imports(lazy, top_level_only=True) == []
    graph = _package_graph()
    assert "policies" in graph["evaluation"]
    assert "evaluation" not in graph["policies"]


POLICY_PROBES = re.compile(r"\b(getattr|hasattr)\(\s*(self\.)?(policy|inner|loaded|wrapped)\b")
"""A policy's capabilities guessed instead of declared (`policy_api.Policy`)."""


@pytest.mark.parametrize("path", sorted(PACKAGE.rglob("*.py")),
                         ids=lambda p: str(p.relative_to(PACKAGE.parent)))
def test_no_module_probes_a_policy(path: Path) -> None:
    found = [f"line {i}: {line.strip()}" for i, line in
             enumerate(path.read_text().splitlines(), 1) if POLICY_PROBES.search(line)]
    assert found == [], "declare the capability on the policy class instead"


FOREIGN_INTEROP = frozenset({"_address", "_linear_pointwise"})
"""Underscored names of other libraries that are their interface: MuJoCo's bindings give the
mjModel/mjData pointer for C interop only as `_address` (flock_mj.env.rays), and torch names its
oneDNN linear op only `torch.ops.mkldnn._linear_pointwise` (flock_mj.agent.products' opt-in
path; the default, torch.mm, never calls it)."""


def _private_reads(path: Path) -> list[str]:
    """`from x import _name` from flock_mj, and `obj._name` where obj is not self/cls (other
    than FOREIGN_INTEROP)."""
    tree = ast.parse(path.read_text())
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("flock_mj"):
            found += [f"from {node.module} import {a.name}" for a in node.names
                      if a.name.startswith("_") and not a.name.startswith("__")]
        elif isinstance(node, ast.Attribute) and node.attr.startswith("_") \
                and not node.attr.startswith("__") and node.attr not in FOREIGN_INTEROP:
            owner = node.value
            if not (isinstance(owner, ast.Name) and owner.id in ("self", "cls")):
                found.append(f"line {node.lineno}: .{node.attr}")
    return found


SOURCES = sorted([*PACKAGE.rglob("*.py"), *PACKAGE.parent.joinpath("tests").glob("*.py"),
                  *PACKAGE.parent.joinpath("scripts").glob("*.py")])


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(PACKAGE.parent)))
def test_no_module_reads_private_names(path: Path) -> None:
    assert _private_reads(path) == []
