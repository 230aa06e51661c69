"""
The Foxglove layout, layouts/decel_drag.foxglove.json, against the node's topics.

Every topic a panel reads is one the node subscribes or publishes (at the root namespace),
every message path names fields of that topic's type, and setup.py installs the layout to
share/decel_drag_ros/layouts.
"""
import importlib
import json
import re

import pytest
from conftest import REPO
from decel_drag_ros.estimation.estimator import ESTIMATE_STATUS
from decel_drag_ros.ros.parameters import (AIRSPEED_TOPIC, AIRSPEED_TYPE, RISER_LOAD_PREFIX,
                                           RISER_LOAD_TYPE)
from decel_drag_ros.ros.ros_messages import (DIAGNOSTICS_TOPIC, FORECAST_POINTS_TOPIC,
                                             FORECAST_QUANTITIES, OUTPUT_TYPES)

pytestmark = pytest.mark.unit

LAYOUT = REPO / 'layouts' / 'decel_drag.foxglove.json'


def layout():
    return json.loads(LAYOUT.read_text())


def node_topic_type(topic):
    """Return the type of ``topic`` when the node subscribes or publishes it, else None."""
    if topic == AIRSPEED_TOPIC:
        return AIRSPEED_TYPE
    if (topic.startswith(RISER_LOAD_PREFIX)
            and re.fullmatch(r'\w+', topic[len(RISER_LOAD_PREFIX):])):
        return RISER_LOAD_TYPE
    return OUTPUT_TYPES.get(topic)


def message_paths():
    """(panel id, message path) of every path the layout's panels read."""
    found = []
    for panel, config in layout()['configById'].items():
        for series in config.get('paths', []):
            found.append((panel, series['value']))
        if 'xAxisPath' in config:
            found.append((panel, config['xAxisPath']['value']))
        for key in ('topicPath', 'topicToRender'):
            if key in config:
                found.append((panel, config[key]))
    return found


def message_class(msgtype):
    package, *_, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


def check_fields(msgtype, fields, path):
    """
    Walk ``fields`` (names, each optionally followed by [..] / {field==...}) through ``msgtype``.

    The message class the path ends on, None if it ends on a primitive.
    """
    cls = message_class(msgtype)
    for i, part in enumerate(fields):
        name = re.match(r'\w+', part).group(0)
        types = cls.get_fields_and_field_types()
        assert name in types, f'{path}: {cls.__name__} has no field {name!r}'
        kind = types[name]
        sequence = re.fullmatch(r'sequence<(.+)>', kind)
        element = sequence.group(1) if sequence else kind
        if '[' in part:
            assert sequence or kind.endswith(']'), f'{path}: {name} is not an array'
        if '/' not in element:   # a primitive: the path must end here
            assert i == len(fields) - 1, f'{path}: {name} is a {kind}'
            return None
        cls = message_class(element)
        for field in re.findall(r'\{(\w+)==', part):
            assert field in cls.get_fields_and_field_types(), f'{path}: no field {field!r}'
    return cls


@pytest.mark.parametrize('panel,path', message_paths())
def test_every_path_is_a_node_topic_and_its_fields(panel, path):
    # topic, then .field (a filter {name=="..."} may hold dots of its own)
    match = re.match(r'(/[\w/]+)((?:\.\w+(?:\[[^\]]*\]|\{[^}]*\})*)*)$', path)
    assert match, f'{panel}: malformed message path {path}'
    topic, rest = match.groups()
    msgtype = node_topic_type(topic)
    assert msgtype, f'{panel}: {topic} is neither subscribed nor published by the node'
    fields = re.findall(r'\.(\w+(?:\[[^\]]*\]|\{[^}]*\})*)', rest)
    end = check_fields(msgtype, fields, path) if fields else message_class(msgtype)
    if panel.startswith('Plot!'):
        # a plotted path ends on a number, or on a builtin_interfaces Time or Duration,
        # which the Plot panel reads as seconds
        assert end is None or (end.__module__.startswith('builtin_interfaces.')
                               and end.__name__ in ('Time', 'Duration')), \
            f'{panel}: {path} ends on a {end.__name__} message'


def test_the_layout_shows_drag_riser_load_forecast_speed_and_diagnostics():
    topics = {re.match(r'/[\w/]+', path).group(0) for _, path in message_paths()}
    assert {'/decel_drag/drag', '/decel_drag/forecast', '/decel_drag/trajectory',
            AIRSPEED_TOPIC, DIAGNOSTICS_TOPIC} <= topics
    assert any(t.startswith(RISER_LOAD_PREFIX) for t in topics)
    configs = layout()['configById']
    # the estimate status the panels select is the one the node publishes
    selected = [c['selectedName'] for c in configs.values() if 'selectedName' in c]
    assert selected == [ESTIMATE_STATUS]
    assert all(f'"{ESTIMATE_STATUS}"' in c['topicPath'] for c in configs.values()
               if 'topicPath' in c and '{name==' in c['topicPath'])


def test_every_forecast_quantity_is_plotted_against_the_forecast_time():
    points = f'{FORECAST_POINTS_TOPIC}.points[:]'
    plotted = set()
    for config in layout()['configById'].values():
        if config.get('xAxisPath', {}).get('value') == f'{points}.time_from_start':
            assert config['xAxisVal'] == 'currentCustom'
            plotted |= {int(m.group(1)) for series in config['paths']
                        for m in [re.fullmatch(re.escape(points) + r'\.positions\[(\d+)\]',
                                               series['value'])] if m}
    assert plotted == set(range(len(FORECAST_QUANTITIES)))


def test_every_panel_is_placed_in_the_layout():
    def leaves(node):
        if isinstance(node, str):
            return [node]
        return leaves(node['first']) + leaves(node['second'])
    data = layout()
    assert sorted(leaves(data['layout'])) == sorted(data['configById'])


def test_setup_installs_the_layout():
    installed = ("(f'share/{PACKAGE}/layouts', "
                 "sorted(glob('layouts/*.json') + glob('layouts/*.xml')))")
    assert installed in (REPO / 'setup.py').read_text()
