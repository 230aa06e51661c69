"""
The ROS linters run as tests, as in ROS packages: ament_flake8 and ament_pep257.

Each runs with its own configuration over the package, the launch files, the tests and the
benchmarks: ament_flake8 at 99 columns (pycodestyle and pyflakes, the ament ignore list),
ament_pep257 with the ament convention (PEP 257 with the summary on the line after the opening
quotes, D213; no D100-D107 missing-docstring checks).
"""
import contextlib
import io

import pytest
from ament_flake8.main import main_with_errors
from ament_pep257.main import _ament_ignore, generate_pep257_report

from conftest import REPO

pytestmark = pytest.mark.unit

LINTED = [REPO / name for name in ('decel_drag_ros', 'launch', 'test', 'bench')
          if (REPO / name).is_dir()]


@pytest.mark.flake8
def test_flake8():
    report = io.TextIOWrapper(io.BytesIO(), encoding='utf-8')
    with contextlib.redirect_stdout(report):   # ament_flake8's per-file listing and statistics
        rc, errors = main_with_errors(argv=[str(path) for path in LINTED])
    assert rc == 0, f'{len(errors)} flake8 violations:\n' + '\n'.join(errors)


@pytest.mark.pep257
def test_pep257():
    listing = io.StringIO()
    with contextlib.redirect_stdout(listing), contextlib.redirect_stderr(listing):
        report = generate_pep257_report([str(path) for path in LINTED], [],
                                        ','.join(_ament_ignore), '', 'ament', '', '')
    errors = [f'{name}:{e["linenumber"]}: {e["category"]} {e["message"]}'
              for name, found in report for e in found]
    assert errors == [], f'{len(errors)} pep257 violations:\n' + '\n'.join(errors)
