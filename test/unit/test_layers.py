"""The layering of docs/architecture.md §1, checked on the source: no upward import, no cycle,
rclpy only in the ROS layers.

Every import in every module counts, also those inside functions: a lazy
import is still a dependency.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "catheter_control"

#: Each layer and the layers it may import (besides itself).
ALLOWED = {
    "model": set(),
    "sensing": {"model"},
    "control": {"model"},
    "identify": {"model", "sensing"},
    # sim/ builds on drive/'s protocol (drive/cia402.py) and servo parameters (drive/spool.py),
    # never the reverse
    "sim": {"model", "drive"},
    "drive": {"model"},
    "ros": {"model", "sensing", "control", "identify", "drive"},
    "nodes": {"model", "sensing", "control", "identify", "sim", "drive", "ros"},
    "tools": {"model", "sensing", "control", "identify", "sim", "drive", "ros", "nodes"},
}
#: Modules allowed one more layer than their own: the simulated backend is the drive layer's one
#: way into sim/.
EXCEPTIONS = {"catheter_control.drive.sim": {"sim"}}
ROS_LAYERS = {"ros", "nodes", "tools"}
ROS_MODULES = (
    "rclpy",
    "rcl_interfaces",
    "std_msgs",
    "sensor_msgs",
    "geometry_msgs",
    "nav_msgs",
    "std_srvs",
    "diagnostic_msgs",
    "visualization_msgs",
    "builtin_interfaces",
    "lifecycle_msgs",
)


def _modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _imports(module: str, path: Path) -> set[str]:
    """Absolute names of everything ``module`` imports."""
    tree = ast.parse(path.read_text(), str(path))
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            names.add(prefix)
            names.update(f"{prefix}.{alias.name}" for alias in node.names)
    return names


MODULES = _modules()


def _internal(names: set[str]) -> set[str]:
    """The project modules among ``names`` (``from x import name`` of a non-module maps to x)."""
    return {n for n in names if n in MODULES}


def _layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _layer(m) in ALLOWED))
def test_no_module_imports_a_layer_above_its_own(module):
    layer = _layer(module)
    bad = sorted(
        n
        for n in _internal(_imports(module, MODULES[module]))
        if _layer(n) not in (None, layer)
        and _layer(n) not in ALLOWED[layer] | EXCEPTIONS.get(module, set())
    )
    may = sorted(ALLOWED[layer]) or 'nothing'
    assert not bad, f"{module} ({layer}) imports {bad}; {layer} may import {may}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _layer(m) not in ROS_LAYERS))
def test_only_the_ros_layers_import_ros(module):
    bad = sorted(n for n in _imports(module, MODULES[module]) if n.split(".")[0] in ROS_MODULES)
    assert (
        not bad
    ), f"{module} imports {bad}: only {sorted(ROS_LAYERS)} may (docs/architecture.md §1)"


def test_every_layer_is_known():
    assert {_layer(m) for m in MODULES} - {None} <= set(
        ALLOWED
    ), "a new layer needs its place in ALLOWED"


def test_no_import_cycle():
    graph = {m: _internal(_imports(m, p)) - {m} for m, p in MODULES.items()}
    # a package imports its own submodules through __init__; a submodule importing its package is
    # not a cycle
    for m in graph:
        graph[m] = {n for n in graph[m] if not m.startswith(n + ".")}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                cycle = stack[stack.index(n) :] + [n]
                pytest.fail(f"import cycle: {' -> '.join(cycle)}")
            if n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_no_private_name_is_imported_across_modules():
    bad = []
    for module, path in MODULES.items():
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                bad += [
                    f"{module}: from {'.' * node.level}{node.module or ''} import {a.name}"
                    for a in node.names
                    if a.name.startswith("_") and a.name != "__version__"
                ]
    assert not bad, "\n".join(bad)
