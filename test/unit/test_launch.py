"""
launch/decel_drag.launch.py (``launch`` is not installable from PyPI, so it is read, not run).

Every executable, parameters file and launch argument it names exists, and setup.py installs it to
share/decel_drag_ros/launch.
"""
import ast
import xml.etree.ElementTree as ET

import pytest

from conftest import CONFIG, REPO

pytestmark = pytest.mark.unit

LAUNCH = REPO / 'launch' / 'decel_drag.launch.py'
ARGUMENTS = {'config', 'namespace', 'use_sim_time', 'riser_load_topics'}


def tree():
    return ast.parse(LAUNCH.read_text(), filename=str(LAUNCH))


def constants():
    """Module-level NAME = 'string' assignments of the launch file."""
    found = {}
    for node in tree().body:
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant):
            for target in node.targets:
                if isinstance(target, ast.Name):
                    found[target.id] = node.value.value
    return found


def value(node, names):
    """Return a string argument: a constant, or a module constant by name."""
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, ast.Name):
        return names[node.id]
    raise AssertionError(f'not a literal: {ast.dump(node)}')


def calls(name):
    return [n for n in ast.walk(tree()) if isinstance(n, ast.Call)
            and getattr(n.func, 'id', getattr(n.func, 'attr', None)) == name]


def keywords(call, names):
    return {k.arg: k.value for k in call.keywords}


def console_scripts():
    """Return the console script names setup.py declares."""
    setup = ast.parse((REPO / 'setup.py').read_text())
    for node in ast.walk(setup):
        if isinstance(node, ast.Dict):
            for key, val in zip(node.keys, node.values):
                if isinstance(key, ast.Constant) and key.value == 'console_scripts':
                    return {ast.literal_eval(e).split('=')[0].strip() for e in val.elts}
    raise AssertionError('setup.py declares no console_scripts')


def test_the_node_it_starts_is_a_console_script_of_this_package():
    names = constants()
    nodes = calls('Node')
    assert len(nodes) == 1
    kw = keywords(nodes[0], names)
    package = ET.parse(REPO / 'package.xml').getroot().findtext('name')
    assert value(kw['package'], names) == package
    assert value(kw['executable'], names) in console_scripts()
    from decel_drag_ros.ros.parameters import NODE_NAME
    assert value(kw['name'], names) == NODE_NAME
    assert 'namespace' in kw and 'parameters' in kw


def test_its_arguments_are_declared_and_used():
    names = constants()
    declared = {value(c.args[0], names) for c in calls('DeclareLaunchArgument')}
    assert declared == ARGUMENTS
    used = {value(c.args[0], names) for c in calls('LaunchConfiguration')}
    assert used == declared
    for call in calls('DeclareLaunchArgument'):
        kw = keywords(call, names)
        assert 'default_value' in kw and 'description' in kw, ast.dump(call)


def test_its_parameters_file_exists():
    names = constants()
    joins = calls('PathJoinSubstitution')
    assert joins, 'the default config is a path in the package share'
    parts = joins[0].args[0].elts
    assert value(parts[1], names) == 'config'
    assert (CONFIG / value(parts[2], names)).is_file()
    # the share it is looked up in is this package's
    share = calls('FindPackageShare')[0]
    assert value(share.args[0], names) == ET.parse(REPO / 'package.xml').getroot().findtext('name')


def test_setup_installs_the_launch_files():
    setup = (REPO / 'setup.py').read_text()
    assert "(f'share/{PACKAGE}/launch', sorted(glob('launch/*.launch.py')))" in setup
    compile(LAUNCH.read_text(), str(LAUNCH), 'exec')
