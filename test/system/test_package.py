"""Packaging: the ament_python package builds with colcon and the core stays free of rclpy."""
import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest
from conftest import REPO

pytestmark = pytest.mark.system

PURE_CORE = ['drop', 'events', 'model', 'recording.cdr', 'physics.inflation', 'physics.forecast',
             'physics.trajectory', 'estimation.estimator', 'commands.simulate', 'sim.presets',
             'recording.bag']


#: a reference to the project's issue tracker ("issue 4", "issue #4", "issue-5")
ISSUE_REFERENCE = re.compile(r'issues?[\s#-]*[0-9]+', re.IGNORECASE)
SOURCES = sorted(str(p.relative_to(REPO / 'decel_drag_ros'))
                 for p in (REPO / 'decel_drag_ros').rglob('*.py'))


@pytest.mark.parametrize('name', SOURCES)
def test_code_says_what_it_does_not_its_history(name):
    text = (REPO / 'decel_drag_ros' / name).read_text()
    found = [f'{name}:{text.count(chr(10), 0, m.start()) + 1}: {m.group(0)}'
             for m in ISSUE_REFERENCE.finditer(text)]
    assert found == []


def test_help_texts_cite_no_issues():
    commands = [[], ['demo'], ['replay'], ['play'], ['record'], ['simulate'], ['report'],
                ['bench']]
    for args in commands:
        out = subprocess.run([sys.executable, '-m', 'decel_drag_ros.commands.cli', *args,
                              '--help'], capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, out.stderr
        assert ISSUE_REFERENCE.findall(out.stdout) == [], args


def test_package_xml_declares_format3_and_dependencies():
    root = ET.parse(REPO / 'package.xml').getroot()
    assert root.get('format') == '3'
    assert root.findtext('name') == 'decel_drag_ros'
    exec_deps = {e.text for e in root.findall('exec_depend')}
    assert {'rclpy', 'std_msgs', 'geometry_msgs', 'nav_msgs', 'diagnostic_msgs', 'rosgraph_msgs',
            'python3-numpy', 'python3-scipy'} <= exec_deps
    assert 'python3-pytest' in {e.text for e in root.findall('test_depend')}
    assert root.find('export/build_type').text == 'ament_python'


def test_every_requirement_is_pinned():
    lines = [ln.split('#')[0].strip()
             for ln in (REPO / 'requirements.txt').read_text().splitlines()]
    reqs = [ln for ln in lines if ln]
    assert any(r.startswith('ros-jazzy-rclpy[fastrtps]==') for r in reqs)
    assert any(r.startswith('ros-jazzy-common-interfaces==') for r in reqs)
    unpinned = [r for r in reqs if '==' not in r]
    assert unpinned == []


def test_pure_core_imports_no_rclpy():
    missing = [m for m in PURE_CORE
               if not (REPO / 'decel_drag_ros' / (m.replace('.', '/') + '.py')).exists()]
    assert missing == []
    code = ('import sys, importlib\n'
            f'for m in {PURE_CORE!r}:\n'
            '    importlib.import_module("decel_drag_ros." + m)\n'
            'bad = sorted(k for k in sys.modules if k.split(".")[0] == "rclpy")\n'
            'print(",".join(bad))\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == '', f'pure core imported {out.stdout.strip()}'


def test_installed_package_is_on_the_ament_index():
    from ament_index_python.packages import get_package_share_directory
    share = get_package_share_directory('decel_drag_ros')
    assert os.path.isfile(os.path.join(share, 'package.xml'))


def test_colcon_build_installs_an_ament_python_package(tmp_path):
    src = tmp_path / 'src' / 'decel_drag_ros'
    files = subprocess.run(['git', 'ls-files'], cwd=REPO, capture_output=True, text=True,
                           check=True).stdout.split()
    for name in files:
        if name.startswith('bags/'):
            continue  # recordings are data, not part of the build
        (src / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / name, src / name)
    colcon = os.path.join(os.path.dirname(sys.executable), 'colcon')
    env = dict(os.environ, COLCON_HOME=str(tmp_path / 'colcon_home'))
    result = subprocess.run([colcon, 'build', '--base-paths', 'src'], cwd=tmp_path, env=env,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    prefix = tmp_path / 'install' / 'decel_drag_ros'
    assert (prefix / 'share/ament_index/resource_index/packages/decel_drag_ros').is_file()
    assert (prefix / 'share/decel_drag_ros/package.xml').is_file()
    for script in ('decel-drag', 'decel-drag-node'):
        path = prefix / 'lib' / 'decel_drag_ros' / script
        assert path.is_file() and os.access(path, os.X_OK), script
    configs = sorted(p.name for p in (REPO / 'config').glob('*.yaml'))
    installed = (prefix / 'share/decel_drag_ros/config').glob('*.yaml')
    assert sorted(p.name for p in installed) == configs
    assert (prefix / 'share/decel_drag_ros/launch/decel_drag.launch.py').is_file()
    assert (prefix / 'share/decel_drag_ros/layouts/decel_drag.foxglove.json').is_file()
    # the forecast's compiled step loop (optional: built where there is a C compiler)
    if shutil.which('cc') or shutil.which('gcc'):
        assert list(prefix.glob('lib/python3*/site-packages/decel_drag_ros/physics/_dopri*.so'))
