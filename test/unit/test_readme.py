"""
README.md and docs/ stay true.

Every parameter, subcommand, topic and replay key documented where it belongs, the README short,
and every relative link pointing at a file that exists.
"""
import re
import unicodedata

import pytest
from conftest import REPO
from decel_drag_ros.commands.cli import SUBCOMMANDS
from decel_drag_ros.ros.parameters import PARAMETERS
from decel_drag_ros.commands.replay import SUMMARY_KEYS
from decel_drag_ros.ros.ros_messages import OUTPUT_TYPES

pytestmark = pytest.mark.unit

README_PATH = REPO / 'README.md'
README = README_PATH.read_text()
DOCS = REPO / 'docs'
PARAMETERS_DOC = (DOCS / 'parameters.md').read_text()
#: the Markdown files whose links are checked
LINKED = [README_PATH, REPO / 'CHANGELOG.md', *sorted(DOCS.glob('*.md'))]
README_LIMIT = 16384   # bytes

_LINK = re.compile(r'!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+"[^"]*")?\s*\)')
_CODE = re.compile(r'```.*?```|`[^`\n]*`', flags=re.S)


def _links(text: str):
    """Targets of the Markdown links and images in ``text`` (code spans and blocks skipped)."""
    return _LINK.findall(_CODE.sub('', text))


def _anchor(heading: str) -> str:
    """Return GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = unicodedata.normalize('NFC', heading.strip().lower())
    text = ''.join(c for c in text if c in ' -_' or unicodedata.category(c)[0] in 'LN')
    return text.replace(' ', '-')


def _anchors(path) -> set:
    text = re.sub(r'```.*?```', '', path.read_text(), flags=re.S)
    return {_anchor(h) for h in re.findall(r'^#{1,6}\s+(.*?)\s*#*\s*$', text, flags=re.M)}


def test_readme_shows_the_two_commands():
    assert 'make demo' in README and 'make test' in README


def test_readme_is_at_most_16_kb():
    size = README_PATH.stat().st_size
    assert size <= README_LIMIT, f'README.md is {size} bytes (limit {README_LIMIT})'


def test_every_parameter_is_in_the_parameter_table():
    table = set(re.findall(r'^\| `([a-z_]+)` \|', PARAMETERS_DOC, flags=re.M))
    assert set(PARAMETERS) <= table, sorted(set(PARAMETERS) - table)


def test_the_parameter_table_is_the_one_made_from_the_parameters():
    from decel_drag_ros.ros.parameters import parameter_table
    rows = [line for line in PARAMETERS_DOC.splitlines() if line.startswith('|')]
    table = parameter_table()
    start = rows.index(table[0])
    assert rows[start:start + len(table)] == table, \
        'docs/parameters.md: regenerate the table from parameters.parameter_table()'


def test_the_parameter_table_names_no_parameter_the_node_lacks():
    table = set(re.findall(r'^\| `([a-z_]+)` \|', PARAMETERS_DOC, flags=re.M))
    assert table <= set(PARAMETERS), sorted(table - set(PARAMETERS))


def test_readme_links_the_parameter_table():
    assert 'docs/parameters.md' in _links(README) or any(
        t.startswith('docs/parameters.md#') for t in _links(README))


def test_every_subcommand_and_output_topic_is_documented():
    for name in SUBCOMMANDS:
        assert f'decel-drag {name}' in README, name
    for topic, msgtype in OUTPUT_TYPES.items():
        assert f'`{topic}`' in README and f'`{msgtype}`' in README, topic


def test_replay_json_keys_are_listed():
    for key in SUMMARY_KEYS:
        assert f'`{key}`' in README, key


@pytest.mark.parametrize('path', LINKED, ids=lambda p: str(p.relative_to(REPO)))
def test_every_relative_link_points_to_an_existing_file(path):
    if not path.exists():
        pytest.skip(f'{path.name} not written')
    broken = []
    for target in _links(path.read_text()):
        if re.match(r'^[a-z][a-z0-9+.-]*:', target):   # http:, https:, mailto:, ...
            continue
        file, _, anchor = target.partition('#')
        resolved = (path.parent / file).resolve() if file else path
        if not resolved.exists():
            broken.append(target)
            continue
        if anchor and resolved.suffix == '.md' and anchor not in _anchors(resolved):
            broken.append(target)
    assert not broken, f'{path.relative_to(REPO)}: broken links {broken}'


def test_the_docs_the_readme_promises_exist():
    for name in ('parameters', 'estimation', 'recordings', 'performance', 'failure-behaviour',
                 'development'):
        assert (DOCS / f'{name}.md').exists(), name
        assert f'docs/{name}.md' in README, name
