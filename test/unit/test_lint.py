"""The ROS linters run as tests, as in ROS packages: ament_flake8 with its own configuration
(99 columns, pycodestyle and pyflakes, the ament ignore list) over the package, the launch
files, the tests and the benchmarks."""
import contextlib
import io

import pytest
from ament_flake8.main import main_with_errors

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
