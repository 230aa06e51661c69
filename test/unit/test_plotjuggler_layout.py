"""
The PlotJuggler layout, layouts/decel_drag.plotjuggler.xml, against the node's topics.

Every curve is a series PlotJuggler's ROS 2 parser makes from a topic the node publishes (a
``sensor_msgs/JointState`` becomes ``<topic>/<name>/position`` per joint name), every
forecast quantity is plotted, and the ROS 2 subscriber puts each message at its
``header.stamp`` (the forecast time).
"""
import xml.etree.ElementTree as ElementTree

import pytest
from conftest import REPO
from decel_drag_ros.ros.ros_messages import (FORECAST_QUANTITIES, FORECAST_SAMPLES_TOPIC,
                                             OUTPUT_TYPES)

pytestmark = pytest.mark.unit

LAYOUT = REPO / 'layouts' / 'decel_drag.plotjuggler.xml'
SUBSCRIBER = 'ROS2 Topic Subscriber'
#: the joint names each JointState output publishes
JOINT_NAMES = {FORECAST_SAMPLES_TOPIC: FORECAST_QUANTITIES}


def root():
    return ElementTree.parse(LAYOUT).getroot()


def curve_names():
    return [curve.get('name') for curve in root().iter('curve')]


def series_source(name):
    """
    Return (topic, joint name) of a PlotJuggler JointState series ``<topic>/<joint>/position``.

    The topic must be one the node publishes; fails for any other series.
    """
    topic, joint, field = name.rsplit('/', 2)
    assert OUTPUT_TYPES.get(topic) == 'sensor_msgs/msg/JointState', \
        f'{name}: {topic} is not a JointState topic the node publishes'
    assert field == 'position', f'{name}: the node publishes positions only'
    assert joint in JOINT_NAMES[topic], f'{name}: {topic} has no joint named {joint!r}'
    return topic, joint


@pytest.mark.parametrize('name', curve_names())
def test_every_curve_is_a_series_of_a_published_topic(name):
    series_source(name)


def test_every_forecast_quantity_is_plotted_once_against_time():
    plotted = [series_source(name)[1] for name in curve_names()]
    assert sorted(plotted) == sorted(FORECAST_QUANTITIES)
    assert {plot.get('mode') for plot in root().iter('plot')} == {'TimeSeries'}


def test_the_subscriber_takes_each_sample_at_its_header_stamp():
    (plugin,) = [p for p in root().iter('plugin') if p.get('ID') == SUBSCRIBER]
    assert plugin.find('use_header_stamp').get('value') == 'true'
    topics = [t.get('name') for t in plugin.iter('topic')]
    assert topics == [FORECAST_SAMPLES_TOPIC]
    assert root().find('previouslyLoaded_Streamer').get('name') == SUBSCRIBER
