"""
``make mutate``'s mutations still apply.

Each anchor matches exactly one place of today's code and changes it (a refactoring that moves the
mutated line must move its mutation too).
"""
import shutil

import pytest

from conftest import REPO
from mutate import MUTATIONS, apply

pytestmark = pytest.mark.unit


@pytest.mark.parametrize('mutation', MUTATIONS, ids=[m.name for m in MUTATIONS])
def test_the_mutation_applies_to_one_place(mutation, tmp_path):
    target = tmp_path / mutation.path
    target.parent.mkdir(parents=True)
    shutil.copy(REPO / mutation.path, target)
    line = apply(mutation, tmp_path)
    assert line.startswith(f'{mutation.path}:')
    assert target.read_text() != (REPO / mutation.path).read_text()
