"""The architecture the tree shows, checked.

- The algorithm modules are ROS-free: importing them loads no ROS module (only ``gpc_ros.nodes``
  imports rclpy; ``gpc_ros.cli`` may load it lazily for ``gpc-ros run`` and ``bag play``).
- The import direction is one way, by sub-package: ``core`` <- ``control`` <- ``estimation`` <-
  ``supervision`` <- ``sim`` (with ``plant_sim``) <- ``scenario`` <- ``bag`` <- ``nodes`` <-
  ``cli``. A module imports only its own layer and those below it; lazy imports inside functions
  count too.
- No import cycles between modules.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ('gpc_ros', 'plant_sim')


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix('').parts)
    if parts[-1] == '__init__':
        parts.pop()
    return '.'.join(parts)


MODULE_FILES: dict[str, Path] = {
    _module_name(p): p for package in PACKAGES for p in sorted((ROOT / package).rglob('*.py'))
}
ALGORITHM_MODULES = sorted(
    name
    for name in MODULE_FILES
    if name not in {'gpc_ros', 'gpc_ros.__main__'}
    and not name.startswith(('gpc_ros.nodes', 'gpc_ros.cli'))
)
ROS_PREFIXES = (
    'rclpy',
    'rcl_interfaces',
    'std_msgs',
    'rosgraph_msgs',
    'builtin_interfaces',
    'rpyutils',
    'rosidl',
)

# Sub-package -> its layer: a module may import modules of its own layer and of lower ones.
LAYERS: dict[str, int] = {
    'gpc_ros.core': 0,
    'gpc_ros.control': 1,
    'gpc_ros.estimation': 2,
    'gpc_ros.supervision': 3,
    'gpc_ros.sim': 4,
    'plant_sim': 4,
    'gpc_ros.scenario': 5,
    'gpc_ros.bag': 6,
    'gpc_ros.nodes': 7,
    'gpc_ros.cli': 8,
    'gpc_ros.__main__': 9,
}


def _layer(module: str) -> int | None:
    for package, layer in LAYERS.items():
        if module == package or module.startswith(package + '.'):
            return layer
    return None


def _imports(module: str) -> set[str]:
    """The gpc_ros and plant_sim modules ``module`` imports, at any depth of its code."""
    path = MODULE_FILES[module]
    tree = ast.parse(path.read_text(), filename=str(path))
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            # ``from pkg import sub`` imports the module pkg.sub when there is one.
            names = [
                f'{node.module}.{alias.name}'
                if f'{node.module}.{alias.name}' in MODULE_FILES
                else node.module
                for alias in node.names
            ]
        else:
            continue
        found.update(n for n in names if n.split('.')[0] in PACKAGES and n in MODULE_FILES)
    found.discard(module)
    return found


IMPORTS: dict[str, set[str]] = {module: _imports(module) for module in MODULE_FILES}


@pytest.mark.parametrize('module', ALGORITHM_MODULES)
def test_algorithm_module_imports_no_ros(module: str) -> None:
    code = (
        f'import sys, importlib; importlib.import_module({module!r}); '
        f'bad = [m for m in sys.modules if m.split(".")[0] in {ROS_PREFIXES!r}]; '
        'print(",".join(bad)); sys.exit(1 if bad else 0)'
    )
    result = subprocess.run(
        [sys.executable, '-c', code], capture_output=True, text=True, check=False, cwd=ROOT
    )
    assert result.returncode == 0, f'{module} imports ROS modules: {result.stdout}{result.stderr}'


def test_the_boundary_list_is_not_empty() -> None:
    assert 'gpc_ros.control.gpc' in ALGORITHM_MODULES and 'gpc_ros.core.poly' in ALGORITHM_MODULES


def test_every_module_has_a_layer() -> None:
    unplaced = [m for m in MODULE_FILES if m != 'gpc_ros' and _layer(m) is None]
    assert not unplaced, f'modules outside every sub-package layer: {unplaced}'


def test_imports_go_one_way_down_the_layers() -> None:
    upward = [
        f'{module} (layer {_layer(module)}) imports {target} (layer {_layer(target)})'
        for module, targets in sorted(IMPORTS.items())
        for target in sorted(targets)
        if module != 'gpc_ros' and (_layer(target) or 0) > (_layer(module) or 0)
    ]
    assert not upward, 'imports against the layer order:\n' + '\n'.join(upward)


def test_the_import_graph_sees_imports() -> None:
    # So that the direction and cycle checks below are not vacuous: a top-level and a lazy import.
    assert 'gpc_ros.core.poly' in IMPORTS['gpc_ros.control.gpc']
    assert 'gpc_ros.bag.play' in IMPORTS['gpc_ros.nodes.player_node']
    assert 'gpc_ros.nodes.launcher' in IMPORTS['gpc_ros.cli.run']


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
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


def test_the_cycle_finder_finds_a_cycle() -> None:
    assert _cycles({'a': {'b'}, 'b': {'c'}, 'c': {'a'}, 'd': {'a'}}) == [['a', 'b', 'c']]


def test_no_import_cycles() -> None:
    assert _cycles(IMPORTS) == []
