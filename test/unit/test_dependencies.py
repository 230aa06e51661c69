"""
package.xml is complete.

Every third-party module the package, its launch files and its tests import has its rosdep key
(exec_depend for the package, test_depend or exec_depend for the tests), and the node does not load
the MCAP stack.
"""
import ast
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from conftest import REPO

pytestmark = pytest.mark.unit

#: top-level module -> rosdep key (None: no rosdep key; installed with pip from requirements.txt,
#: and named in a package.xml comment)
MODULE_KEYS = {
    'numpy': 'python3-numpy',
    'scipy': 'python3-scipy',
    'yaml': 'python3-yaml',
    'zstandard': 'python3-zstandard',
    'lz4': 'python3-lz4',
    'matplotlib': 'python3-matplotlib',
    'mcap': None,
    'rosbags': None,
    'pytest': 'python3-pytest',
    'hypothesis': 'python3-hypothesis',
    **{name: name for name in (
        'rclpy', 'rcl_interfaces', 'builtin_interfaces', 'std_msgs', 'geometry_msgs', 'nav_msgs',
        'diagnostic_msgs', 'rosgraph_msgs', 'std_srvs', 'lifecycle_msgs', 'sensor_msgs',
        'ament_index_python',
        'launch', 'launch_ros', 'ament_flake8', 'ament_pep257')},
}
#: PyPI distribution of each pip-only module (as pinned in requirements.txt)
PIP_DISTRIBUTIONS = {'mcap': 'mcap', 'rosbags': 'rosbags'}
#: the tests' own helper modules
LOCAL = {'decel_drag_ros', 'conftest', 'ros_helpers', 'synthetic_drop', 'mutate'}


def imported_modules(paths):
    """
    {top-level module.

    Sorted files importing it} for absolute imports in ``paths`` (every import statement, at module
    level or inside a function).
    """
    found = {}
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split('.')[0]
                if top in sys.stdlib_module_names or top in LOCAL or top.startswith('test_'):
                    continue
                found.setdefault(top, set()).add(str(path.relative_to(REPO)))
    return {k: sorted(v) for k, v in found.items()}


def package_files():
    return sorted((REPO / 'decel_drag_ros').rglob('*.py')) + sorted((REPO / 'launch').glob('*.py'))


def suite_files():
    return sorted((REPO / 'test').rglob('*.py')) + sorted((REPO / 'bench').glob('*.py'))


def declared(*kinds):
    root = ET.parse(REPO / 'package.xml').getroot()
    return {e.text.strip() for kind in kinds for e in root.findall(kind)}


def message_packages():
    """
    Return the packages of the message types the node and the recordings use by name.

    They are imported dynamically: ``importlib`` / ``__import__`` of ``<package>.msg``.
    """
    from decel_drag_ros.ros.parameters import AIRSPEED_TYPE, RISER_LOAD_TYPE
    from decel_drag_ros.ros.ros_messages import OUTPUT_TYPES
    types = [AIRSPEED_TYPE, RISER_LOAD_TYPE, 'rosgraph_msgs/msg/Clock', *OUTPUT_TYPES.values()]
    return {t.split('/')[0] for t in types}


def _key_check(modules, keys):
    unknown = {m: files for m, files in modules.items() if m not in MODULE_KEYS}
    assert unknown == {}, f'modules without a known rosdep key (add to MODULE_KEYS): {unknown}'
    missing = {m: MODULE_KEYS[m] for m in modules
               if MODULE_KEYS[m] is not None and MODULE_KEYS[m] not in keys}
    assert missing == {}, f'package.xml lacks these keys: {missing}'


def test_every_package_import_has_an_exec_depend():
    modules = imported_modules(package_files())
    assert {'rclpy', 'numpy', 'mcap'} <= set(modules)   # the walk sees the package
    _key_check(modules, declared('exec_depend', 'depend'))


def test_every_test_import_has_a_test_or_exec_depend():
    _key_check(imported_modules(suite_files()), declared('exec_depend', 'depend', 'test_depend'))


def test_message_packages_used_by_name_are_exec_depends():
    assert message_packages() - declared('exec_depend', 'depend') == set()


def test_pip_only_modules_are_named_and_pinned():
    text = (REPO / 'package.xml').read_text()
    comments = ' '.join(part.split('-->')[0] for part in text.split('<!--')[1:])
    pins = {line.split('==')[0].strip().lower() for line in
            (REPO / 'requirements.txt').read_text().splitlines() if '==' in line}
    used = set(imported_modules(package_files() + suite_files()))
    for module in sorted(m for m in used if MODULE_KEYS.get(m, '') is None):
        assert module in comments, f'{module}: no package.xml comment says how it is installed'
        assert PIP_DISTRIBUTIONS[module] in pins, f'{module}: not pinned in requirements.txt'


def test_importing_the_node_does_not_load_the_mcap_stack():
    code = ('import sys\n'
            'import decel_drag_ros.ros.node\n'
            'print(",".join(sorted(k for k in sys.modules\n'
            '                      if k.split(".")[0] in ("mcap", "lz4", "zstandard"))))\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == '', f'importing the node loaded {out.stdout.strip()}'
