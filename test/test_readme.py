"""The README stays true: every parameter, subcommand, topic and replay key it must document."""
import re

from conftest import REPO
from decel_drag_ros.cli import SUBCOMMANDS
from decel_drag_ros.parameters import PARAMETERS
from decel_drag_ros.replay import SUMMARY_KEYS
from decel_drag_ros.ros_messages import OUTPUT_TYPES

README = (REPO / 'README.md').read_text()


def test_readme_shows_the_two_commands():
    assert 'make demo' in README and 'make test' in README


def test_every_parameter_is_in_the_parameter_table():
    table = set(re.findall(r'^\| `([a-z_]+)` \|', README, flags=re.M))
    assert set(PARAMETERS) <= table, sorted(set(PARAMETERS) - table)


def test_every_subcommand_and_output_topic_is_documented():
    for name in SUBCOMMANDS:
        assert f'decel-drag {name}' in README, name
    for topic, msgtype in OUTPUT_TYPES.items():
        assert f'`{topic}`' in README and f'`{msgtype}`' in README, topic


def test_replay_json_keys_are_listed():
    for key in SUMMARY_KEYS:
        assert f'`{key}`' in README, key
