"""Imports only go downward: every module's imports (module level and inside functions) against
the layer table ``decel_drag_ros.layers.LAYERS``, no import cycles, rclpy only in the ROS shell,
and the layer map in docs/development.md shows the same table."""
import ast
import re

import pytest

from conftest import REPO

from decel_drag_ros.layers import LAYERS, PURE_LAYERS, RCLPY_LAYERS

pytestmark = pytest.mark.unit

PACKAGE = 'decel_drag_ros'
SOURCE = REPO / PACKAGE
LAYER_OF = {module: layer for layer, modules in LAYERS.items() for module in modules}
RANK = {layer: i for i, layer in enumerate(LAYERS)}
#: third-party packages the pure layers must not import
FORBIDDEN_IN_PURE = ('rclpy', 'mcap')


def modules():
    return sorted(p.stem for p in SOURCE.glob('*.py'))


def imports(name):
    """[(line, imported)] for ``decel_drag_ros.<name>``: each ``imported`` is the name of a
    package module (``model``) or a top-level third-party package (``rclpy``)."""
    found = []
    tree = ast.parse((SOURCE / f'{name}.py').read_text(), filename=f'{name}.py')
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
            candidates = [[]] * len(targets)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                targets = ['.'.join([PACKAGE] + ([node.module] if node.module else []))]
            else:
                targets = [node.module or '']
            candidates = [[alias.name for alias in node.names]]
        else:
            continue
        for target, names in zip(targets, candidates):
            parts = target.split('.')
            if parts[0] != PACKAGE:
                found.append((node.lineno, parts[0]))
            elif len(parts) > 1:
                found.append((node.lineno, parts[1]))
            else:  # ``from . import model``, ``from decel_drag_ros import forecast``
                found.extend((node.lineno, n) for n in names if n in LAYER_OF)
    return found


def graph():
    """{module: {imported package module: first line}} without self-imports."""
    out = {}
    for name in modules():
        edges = out.setdefault(name, {})
        for line, target in imports(name):
            if target in LAYER_OF and target != name:
                edges.setdefault(target, line)
    return out


def test_every_module_has_one_layer():
    listed = [m for ms in LAYERS.values() for m in ms]
    assert len(listed) == len(set(listed)), 'a module is listed in two layers'
    assert sorted(set(modules()) - set(listed)) == [], 'modules missing from LAYERS'
    present = set(modules()) | {p.name.split('.')[0] for p in SOURCE.glob('*.c')}
    assert sorted(set(listed) - present) == [], 'LAYERS lists modules that do not exist'


def test_imports_go_only_downward():
    upward = [f'{name}.py:{line}: {LAYER_OF[name]} imports {target} ({LAYER_OF[target]})'
              for name, edges in graph().items() for target, line in edges.items()
              if RANK[LAYER_OF[target]] > RANK[LAYER_OF[name]]]
    assert not upward, '\n'.join(upward)


def test_no_import_cycles():
    edges = graph()
    cycles, state = [], {}

    def visit(name, path):
        state[name] = 'open'
        for target in sorted(edges.get(name, ())):
            if state.get(target) == 'open':
                cycles.append(' -> '.join(path[path.index(target):] + [target]))
            elif target not in state:
                visit(target, path + [target])
        state[name] = 'done'

    for name in sorted(edges):
        if name not in state:
            visit(name, [name])
    assert not cycles, '\n'.join(cycles)


def test_pure_layers_import_no_rclpy_mcap_or_commands():
    bad = [f'{name}.py:{line}: {target}'
           for name in modules() if LAYER_OF.get(name) in PURE_LAYERS
           for line, target in imports(name)
           if target in FORBIDDEN_IN_PURE or LAYER_OF.get(target) == 'commands']
    assert not bad, '\n'.join(bad)


def test_only_the_ros_shell_imports_rclpy():
    bad = [f'{name}.py:{line} ({LAYER_OF.get(name)})'
           for name in modules() if LAYER_OF.get(name) not in RCLPY_LAYERS
           for line, target in imports(name) if target == 'rclpy']
    assert not bad, '\n'.join(bad)


def test_the_checker_sees_imports_inside_functions_and_from_the_package():
    # inflation imports the trajectory; the estimator ``from . import forecast``
    assert 'trajectory' in graph()['inflation']
    assert 'forecast' in graph()['estimator']
    assert 'rclpy' in {target for _, target in imports('play')}  # imported inside run()


def test_the_development_guide_shows_the_same_layers():
    text = (REPO / 'docs' / 'development.md').read_text()
    rows = re.findall(r'^\| (\w[\w ]*) \| ((?:`\w+`(?:, )?)+) \|', text, re.MULTILINE)
    documented = {layer.strip(): tuple(re.findall(r'`(\w+)`', mods)) for layer, mods in rows}
    assert documented == LAYERS
