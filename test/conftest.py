"""Test-wide set-up: DDS on loopback, a ROS domain of this run's own, the venv on the ament
index."""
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


@pytest.fixture
def repo() -> Path:
    """The repository root."""
    return REPO
