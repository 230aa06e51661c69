"""
Diagnostics as diagnostic_updater gives them.

One status per input topic with its own ``hardware_id`` (each load cell its own), STALE for an
input that has gone silent; the ``decel_drag: estimate`` and ``decel_drag: inputs`` statuses are
kept.
"""
import pytest

from decel_drag_ros.recording.cdr import encode_stamped6
from decel_drag_ros.estimation.estimator import ESTIMATE_STATUS, DropEstimator
from decel_drag_ros.events import OK, STALE, AirspeedSample, RiserLoadSample
from decel_drag_ros.estimation.input_monitor import INPUTS_STATUS, TOPIC_STATUS_PREFIX
from synthetic_drop import CELLS, DROP, motion
from test_node import _feed, _published, node_args

pytestmark = pytest.mark.system

AIRSPEED = '/drop/airspeed'
RISERS = [f'/drop/riser_load/{cell}' for cell in CELLS]


def _samples(until, silent_cell_after=None):
    """
    Yield the synthetic drop's samples up to ``until`` (s from its start).

    The last cell stops publishing after ``silent_cell_after``.
    """
    for i, (t, v, theta, load) in enumerate(motion(until)):
        if i % 2 == 0:
            for topic in RISERS:
                if topic == RISERS[-1] and silent_cell_after is not None and \
                        t - 100.0 > silent_cell_after:
                    continue
                yield topic, t, (0.0, 0.0, load / len(RISERS))
        if i % 20 == 0:
            import math
            yield AIRSPEED, t, (v * math.sin(theta), 0.0, -v * math.cos(theta))


def test_monitor_gives_each_topic_its_status_and_stale_when_silent():
    estimator = DropEstimator(DROP)
    last = None
    for topic, t, (x, y, z) in _samples(1.5, silent_cell_after=0.5):
        if topic == AIRSPEED:
            estimator.push(AirspeedSample(topic, t, x, y, z, 'level'))
        else:
            estimator.push(RiserLoadSample(topic, t, topic.rsplit('/', 1)[-1], z))
        last = t
    monitor = estimator.monitor
    monitor.status(last)
    statuses = {s.hardware_id: s for s in monitor.topic_statuses(last, expected=['/drop/other'])}
    assert set(statuses) == {AIRSPEED, *RISERS, '/drop/other'}
    for topic, status in statuses.items():
        assert status.name == TOPIC_STATUS_PREFIX + topic
        assert status.values['topic'] == topic
    for topic in [AIRSPEED, *RISERS[:-1]]:
        assert statuses[topic].level == OK, statuses[topic]
        assert float(statuses[topic].values['rate']) > 0
    silent = statuses[RISERS[-1]]
    assert silent.level == STALE and 'stale, no message for' in silent.message
    assert statuses['/drop/other'].level == STALE
    assert statuses['/drop/other'].message == 'no message received'


@pytest.fixture
def node():
    """
    Yield a DecelDragNode with the four cells configured.

    (own context, callbacks called directly).
    """
    import rclpy
    from decel_drag_ros.ros.node import DecelDragNode
    context = rclpy.Context()
    rclpy.init(context=context, args=node_args(riser_load_topics='[' + ','.join(RISERS) + ']'))
    instance = DecelDragNode(context=context)
    yield instance
    instance.destroy_node()
    rclpy.try_shutdown(context=context)


def test_node_publishes_one_status_per_input_with_its_hardware_id(node):
    last_stamp = None
    for topic, t, vector in _samples(2.0, silent_cell_after=0.6):
        _feed(node, topic, encode_stamped6(int(round(t * 1e9)), 'p', (*vector, 0.0, 0.0, 0.0)))
        last_stamp = t
    _published(node, node.pipeline.flush)   # the samples held for ordering
    published = _published(node, lambda: node.pipeline.diagnostics(last_stamp))
    arrays = [msg for topic, msg in published if topic == '/diagnostics']
    assert len(arrays) == 1
    statuses = arrays[0].status
    by_name = {s.name: s for s in statuses}
    # the node's own statuses are kept, with their names
    assert ESTIMATE_STATUS in by_name and INPUTS_STATUS in by_name
    inputs = {s.hardware_id: s for s in statuses if s.name.startswith(TOPIC_STATUS_PREFIX)}
    assert set(inputs) == {AIRSPEED, *RISERS}
    assert len([s for s in statuses if s.name.startswith(TOPIC_STATUS_PREFIX)]) == len(inputs)
    for topic, status in inputs.items():
        assert status.name == TOPIC_STATUS_PREFIX + topic
        assert {kv.key: kv.value for kv in status.values}['topic'] == topic
    assert inputs[RISERS[-1]].level[0] == STALE, inputs[RISERS[-1]]
    assert all(inputs[t].level[0] != STALE for t in [AIRSPEED, *RISERS[:-1]])
    # idle for a second: every input is STALE
    idle = _published(node, lambda: node.pipeline.diagnostics(last_stamp + 1.0))
    stale = [s for topic, msg in idle if topic == '/diagnostics' for s in msg.status
             if s.name.startswith(TOPIC_STATUS_PREFIX)]
    assert len(stale) == 1 + len(RISERS) and all(s.level[0] == STALE for s in stale)
