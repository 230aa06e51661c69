"""
Imports only go downward, checked against the layer table ``decel_drag_ros.layers``.

Every module's imports (module level and inside functions) are read from its source: each
module sits in the sub-package of its layer, no import cycles, rclpy only in the ROS shell and
the benchmarks, and the layer map in docs/development.md shows the same table.
"""
import ast
import re

import pytest

from conftest import REPO

from decel_drag_ros.layers import FACES, LAYERS, PURE_LAYERS, RCLPY_LAYERS

pytestmark = pytest.mark.unit

PACKAGE = 'decel_drag_ros'
SOURCE = REPO / PACKAGE
CORE = 'core'
#: third-party packages the pure layers must not import
FORBIDDEN_IN_PURE = ('rclpy', 'mcap')


def module_name(layer, name):
    """
    Return the dotted name below the package of a listed module.

    ``errors``, ``physics.model``.
    """
    return name if layer == CORE else f'{layer}.{name}'


#: listed module (dotted, below the package) -> its layer; each sub-package's ``__init__`` and
#: the faces included
LAYER_OF = {module_name(layer, name): layer for layer, names in LAYERS.items() for name in names}
LAYER_OF.update({f'{layer}.__init__': layer for layer in LAYERS if layer != CORE})
LAYER_OF.update(FACES)
RANK = {layer: i for i, layer in enumerate(LAYERS)}


def modules():
    """Every Python module of the package, dotted below it: ``errors``, ``physics.model``."""
    return sorted('.'.join(p.relative_to(SOURCE).with_suffix('').parts)
                  for p in SOURCE.rglob('*.py'))


def path(name):
    """Return the source path of a module below the package: ``physics/model.py``."""
    return name.replace('.', '/') + '.py'


def resolve(name, level, target):
    """
    Return the dotted name below the package that ``from <level dots><target>`` means.

    In the module ``name``; None outside the package.
    """
    package = name.split('.')[:-1]
    if level:
        base = package[:len(package) - (level - 1)]
        return '.'.join(base + ([target] if target else []))
    parts = target.split('.')
    return '.'.join(parts[1:]) if parts[0] == PACKAGE else None


def imports(name):
    """
    List [(line, imported)] for ``decel_drag_ros.<name>``.

    Each ``imported`` is the dotted name of a package module (``physics.model``) or a
    top-level third-party package (``rclpy``).
    """
    found = []
    path = SOURCE.joinpath(*name.split('.')).with_suffix('.py')
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            pairs = [(0, alias.name, []) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            pairs = [(node.level, node.module or '', [alias.name for alias in node.names])]
        else:
            continue
        for level, target, names in pairs:
            inside = resolve(name, level, target)
            if inside is None:
                found.append((node.lineno, target.split('.')[0]))
                continue
            # ``from . import model``, ``from ..physics import forecast``: imported modules
            subs = [f'{inside}.{n}' if inside else n for n in names]
            listed = [s for s in subs if s in LAYER_OF]
            if listed:
                found.extend((node.lineno, s) for s in listed)
            elif inside:
                found.append((node.lineno, inside))
    return found


def graph():
    """Map {module: {imported package module: first line}} without self-imports."""
    out = {}
    for name in modules():
        edges = out.setdefault(name, {})
        for line, target in imports(name):
            if target in LAYER_OF and target != name:
                edges.setdefault(target, line)
    return out


def test_every_module_sits_in_the_sub_package_of_its_layer():
    listed = [module_name(layer, n) for layer, names in LAYERS.items() for n in names]
    assert len(listed) == len(set(listed)), 'a module is listed twice'
    assert sorted(set(modules()) - set(LAYER_OF)) == [], 'modules missing from LAYERS'
    present = set(modules()) | {'.'.join(p.relative_to(SOURCE).parts).split('.c')[0]
                                for p in SOURCE.rglob('*.c')}
    assert sorted(set(LAYER_OF) - present) == [], 'LAYERS lists modules that do not exist'
    for face, layer in FACES.items():
        assert module_name(layer, face) in LAYER_OF, f'{face} is the face of no module'


def test_every_sub_package_says_what_it_holds_and_may_import():
    for layer in LAYERS:
        if layer != CORE:
            doc = ast.get_docstring(ast.parse((SOURCE / layer / '__init__.py').read_text()))
            assert doc and 'Holds' in doc and 'import' in doc, layer


def upward(edges):
    """Return the imports of a graph that go to a higher layer, one line each."""
    return [f'{path(name)}:{line}: {LAYER_OF[name]} imports {target} ({LAYER_OF[target]})'
            for name, targets in edges.items() for target, line in targets.items()
            if RANK[LAYER_OF[target]] > RANK[LAYER_OF[name]]]


def test_imports_go_only_downward():
    bad = upward(graph())
    assert not bad, '\n'.join(bad)


def test_faces_import_only_their_own_layer():
    edges = graph()
    bad = [f'{face}: {target}' for face, layer in FACES.items() for target in edges[face]
           if LAYER_OF[target] != layer]
    assert not bad, '\n'.join(bad)


def cycles(edges):
    """Every import cycle of a graph, as ``a -> b -> a``."""
    found, state = [], {}

    def visit(name, path):
        state[name] = 'open'
        for target in sorted(edges.get(name, ())):
            if state.get(target) == 'open':
                found.append(' -> '.join(path[path.index(target):] + [target]))
            elif target not in state:
                visit(target, path + [target])
        state[name] = 'done'

    for name in sorted(edges):
        if name not in state:
            visit(name, [name])
    return found


def test_no_import_cycles():
    found = cycles(graph())
    assert not found, '\n'.join(found)


def test_pure_layers_import_no_rclpy_mcap_or_commands():
    bad = [f'{path(name)}:{line}: {target}'
           for name in modules() if LAYER_OF.get(name) in PURE_LAYERS
           for line, target in imports(name)
           if target in FORBIDDEN_IN_PURE or LAYER_OF.get(target) == 'commands']
    assert not bad, '\n'.join(bad)


def test_only_the_ros_shell_and_the_benchmarks_import_rclpy():
    bad = [f'{path(name)}:{line} ({LAYER_OF.get(name)})'
           for name in modules() if LAYER_OF.get(name) not in RCLPY_LAYERS
           for line, target in imports(name) if target == 'rclpy']
    assert not bad, '\n'.join(bad)


def test_the_checker_sees_imports_inside_functions_and_from_the_package():
    edges = graph()
    # inflation imports the trajectory; the estimator ``from ..physics import forecast``
    assert 'physics.trajectory' in edges['physics.inflation']
    assert 'physics.forecast' in edges['estimation.estimator']
    assert 'rclpy' in {target for _, target in imports('ros.play')}  # imported inside run()
    assert 'physics.model' in edges['model']


def test_the_checker_reports_an_upward_import_and_a_cycle():
    # physics importing the replay: an upward import, and a cycle through the replay's imports
    edges = graph()
    edges['physics.model'] = dict(edges['physics.model'], **{'commands.replay': 1})
    assert upward(edges) == ['physics/model.py:1: physics imports commands.replay (commands)']
    assert any('physics.model -> commands.replay' in c for c in cycles(edges))
    assert not cycles(graph())


def test_the_development_guide_shows_the_same_layers():
    text = (REPO / 'docs' / 'development.md').read_text()
    rows = re.findall(r'^\| (\w[\w ]*) \| ((?:`\w+`(?:, )?)+) \|', text, re.MULTILINE)
    documented = {layer.strip(): tuple(re.findall(r'`(\w+)`', mods)) for layer, mods in rows}
    assert documented == LAYERS
