"""
Test-wide set-up: DDS on loopback, a ROS domain of this run's own, the venv on the ament index.

The tests are sorted by kind into ``unit/``, ``integration/`` and ``system/``; this file sits
above them, so pytest puts ``test/`` on ``sys.path`` and every test file imports the shared
helpers (``conftest``, ``ros_helpers``, ``synthetic_drop``, ``mutate``) by name; the three
folders are on ``sys.path`` too, for the test modules that import one another. A test without a
kind marker of its own gets its folder's.
"""
import os
import sys
from pathlib import Path

# Before anything imports rclpy: discovery must never leave loopback, and concurrent
# test runs must not see each other's nodes.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)

import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

# Property-based tests are reproducible: the same examples on every run (derandomized, no
# example database), a fixed number of them where a test does not set its own, no deadline
# (timings vary between machines). HYPOTHESIS_PROFILE=explore draws new random examples.
settings.register_profile('ci', derandomize=True, database=None, max_examples=50,
                          deadline=None, print_blob=True)
settings.register_profile('explore', max_examples=500, deadline=None)
settings.load_profile(os.environ.get('HYPOTHESIS_PROFILE', 'ci'))

REPO = Path(__file__).resolve().parent.parent
BAGS = REPO / 'bags'
CONFIG = REPO / 'config'
#: the test kinds: each a pytest marker (setup.cfg) and a folder of test/
KINDS = ('unit', 'integration', 'system')
# test modules that share a helper across kinds (test_truth_paths' requirements, test_live's
# session) import each other by name, whatever ran first
sys.path[1:1] = [str(Path(__file__).resolve().parent / kind) for kind in KINDS]


def pytest_collection_modifyitems(items):
    """Mark each test that has no kind marker with the kind of its folder."""
    for item in items:
        folder = Path(item.fspath).parent.name
        if folder in KINDS and not any(item.get_closest_marker(kind) for kind in KINDS):
            item.add_marker(folder)


@pytest.fixture
def repo() -> Path:
    """Return the repository root."""
    return REPO
