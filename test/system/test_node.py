"""
The ``decel_drag`` node's configuration and its callbacks.

Start-up errors run ``decel-drag-node`` as a process (exit status, one line on stderr); runtime
``set_parameters`` and the callbacks use a node in this process, in its own rclpy context.
"""
import math
import re

import numpy as np
import pytest
from rclpy.serialization import deserialize_message

import ros_helpers
from decel_drag_ros.ros import parameters
from decel_drag_ros.recording.cdr import encode_stamped6
from decel_drag_ros.events import FORECAST_COLUMNS
from synthetic_drop import DROP, motion

pytestmark = pytest.mark.system

DROP_ARGS = [f'{k}:={float(v)!r}' for k, v in DROP.to_metadata().items()]


def node_args(**overrides):
    values = dict(a.split(':=') for a in DROP_ARGS)
    values.update({k: str(v) for k, v in overrides.items()})
    args = ['--ros-args']
    for name, value in values.items():
        if value is not None and value != 'None':
            args += ['-p', f'{name}:={value}']
    return args


@pytest.mark.parametrize('overrides, expected', [
    ({'payload_mass': None}, 'missing parameter payload_mass (0 < payload_mass <= 100000 kg)'),
    ({'payload_mass': -45.0},
     'payload_mass=-45.0 is outside the allowed range 0 < payload_mass <= 100000 kg'),
    ({'canopy_area': 0.0},
     'canopy_area=0.0 is outside the allowed range 0 < canopy_area <= 10000 m^2'),
    ({'cd_steady': -1.0}, 'cd_steady=-1.0 is outside the allowed range 0 < cd_steady <= 10'),
    ({'air_density': 0.0},
     'air_density=0.0 is outside the allowed range 0 < air_density <= 2 kg/m^3'),
    ({'air_density': None}, 'air_density (0 < air_density <= 2 kg/m^3 or altitude)'),
    ({'input_reliability': 'sometimes'}, "input_reliability='sometimes' is not allowed"),
    ({'airspeed_topic': 'drop//x'}, "airspeed_topic: 'drop//x' is not a ROS topic name"),
    ({'forecast_rate': 5.0},
     'forecast_rate=5.0 is outside the allowed range 20 <= forecast_rate <= 1000 Hz'),
    ({'payload_mass': 'true'}, 'payload_mass=True is not a number'),
    ({'canopy_area': "'9.6'"}, "canopy_area='9.6' is not a number"),
    ({'forecast_rate': 'true'}, 'forecast_rate=True is not a number'),
    ({'airspeed_topic': '/drop/riser_load/r0'},
     'airspeed_topic: /drop/riser_load/r0 is a riser-load topic'),
])
def test_bad_configuration_stops_the_node_with_one_line(overrides, expected):
    result = ros_helpers.run('decel-drag-node', *node_args(**overrides), timeout=60)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith('decel-drag-node: error: ')
    assert expected in lines[0]


def _one_line(result, *fragments):
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith('decel-drag-node: error: ')
    for fragment in fragments:
        assert fragment in lines[0]


@pytest.mark.parametrize('value, expected', [
    ('true', 'payload_mass=True is not a number'),
    ('"45.3"', "payload_mass='45.3' is not a number"),
])
def test_params_file_value_of_the_wrong_type_stops_the_node(tmp_path, value, expected):
    path = tmp_path / 'typed.yaml'
    lines = [f'    {k}: {float(v)!r}' for k, v in DROP.to_metadata().items()
             if k != 'payload_mass']
    path.write_text('decel_drag:\n  ros__parameters:\n' + '\n'.join(lines)
                    + f'\n    payload_mass: {value}\n')
    _one_line(ros_helpers.run('decel-drag-node', '--ros-args', '--params-file', path, timeout=60),
              expected)


@pytest.mark.parametrize('content, expected', [
    (None, 'cannot read parameters file'),
    ('decel_drag:\n  ros__parameters:\n    payload_mass: [1\n', 'cannot read parameters file'),
    ('decel_drag:\n  ros__parameters: [1, 2]\n', 'parameters file'),
])
def test_missing_or_malformed_params_file_is_one_line(tmp_path, content, expected):
    path = tmp_path / 'params.yaml'
    if content is not None:
        path.write_text(content)
    result = ros_helpers.run('decel-drag-node', '--ros-args', '--params-file', path, timeout=60)
    _one_line(result, expected, str(path))
    assert 'Traceback' not in result.stderr


def test_params_file_integer_and_altitude_accepted():
    settings = parameters.resolve({**parameters.metadata_values(DROP.to_metadata()),
                                   'payload_mass': 45, 'air_density': None, 'altitude': 335.0})
    assert settings.drop.payload_mass == 45.0
    # ISA troposphere at 335 m (the paper's drop altitude): rho0 (T/T0)^(g/(R L) - 1)
    h = 6356766.0 * 335.0 / (6356766.0 + 335.0)
    isa = 1.225 * ((288.15 - 0.0065 * h) / 288.15) ** (9.80665 / (287.05287 * 0.0065) - 1.0)
    assert settings.drop.air_density == pytest.approx(isa, rel=1e-4)


def test_every_estimator_knob_is_a_parameter():
    from dataclasses import fields
    from decel_drag_ros.estimation.estimator import EstimatorConfig
    knobs = {f.name for f in fields(EstimatorConfig)} - {'riser_cells', 'forecast_period'}
    assert knobs <= set(parameters.PARAMETERS)
    assert parameters.resolve({**parameters.metadata_values(DROP.to_metadata()),
                              'forecast_rate': 50.0}).config.forecast_period == 0.02


@pytest.fixture
def node():
    """Yield a DecelDragNode in its own context (not spun: callbacks are called directly)."""
    import rclpy
    from decel_drag_ros.ros.node import DecelDragNode
    context = rclpy.Context()
    rclpy.init(context=context, args=node_args())
    instance = DecelDragNode(context=context)
    yield instance
    instance.destroy_node()
    rclpy.try_shutdown(context=context)


def test_runtime_bad_value_is_refused_and_nothing_changes(node):
    from rclpy.parameter import Parameter
    estimator = node.pipeline.estimator
    results = node.set_parameters([Parameter('payload_mass', value=0.0)])
    assert not results[0].successful
    assert ('payload_mass=0.0 is outside the allowed range 0 < payload_mass <= 100000 kg'
            in results[0].reason)
    assert node.get_parameter('payload_mass').value == DROP.payload_mass
    assert node.pipeline.estimator is estimator and node.settings.drop == DROP
    # atomically: one bad value refuses the whole set
    results = node.set_parameters_atomically([Parameter('canopy_area', value=5.0),
                                              Parameter('max_load', value=-1.0)])
    assert not results.successful and 'max_load' in results.reason
    assert node.get_parameter('canopy_area').value == DROP.canopy_area


def test_runtime_good_value_rebuilds_the_estimator(node):
    from rclpy.parameter import Parameter
    node._subscribe('/drop/riser_load/r0')   # as if discovered on the graph
    estimator = node.pipeline.estimator
    results = node.set_parameters([Parameter('payload_mass', value=60)])
    assert results[0].successful
    assert node.settings.drop.payload_mass == 60.0
    assert node.pipeline.estimator is not estimator
    assert node.pipeline.estimator.drop.payload_mass == 60.0
    # the discovered cell still feeds the new estimator
    _feed(node, '/drop/riser_load/r0', encode_stamped6(100_000_000_000, 'p', (0, 0, 5.0, 0, 0, 0)))
    _feed(node, '/drop/riser_load/r0', encode_stamped6(100_002_000_000, 'p', (0, 0, 5.0, 0, 0, 0)))
    _published(node, node.pipeline.flush)   # (held for ordering until the airspeed is heard from)
    assert '/drop/riser_load/r0' in node.pipeline.estimator.monitor.topics


@pytest.mark.parametrize('name, value, expected', [
    ('payload_mass', True, 'payload_mass=True is not a number'),
    ('payload_mass', '45.3', "payload_mass='45.3' is not a number"),
    ('diagnostics_period', False, 'diagnostics_period=False is not a number'),
    ('airspeed_topic', '/drop/riser_load/r1',
     'airspeed_topic: /drop/riser_load/r1 is a riser-load topic'),
])
def test_runtime_value_of_the_wrong_type_is_refused(node, name, value, expected):
    from rclpy.parameter import Parameter
    estimator, before = node.pipeline.estimator, node.get_parameter(name).value
    result = node.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful and expected in result.reason
    assert node.get_parameter(name).value == before and node.pipeline.estimator is estimator


def _drop_through(node, until):
    """Feed the synthetic drop's cell r0 and airspeed to ``node`` up to time ``until``."""
    node._subscribe('/drop/riser_load/r0')
    for i, (t, v, theta, load) in enumerate(motion(until - 100.0)):
        ns = int(round(t * 1e9))
        if i % 2 == 0:
            _feed(node, '/drop/riser_load/r0', encode_stamped6(ns, 'p', (0, 0, load, 0, 0, 0)))
        if i % 20 == 0:
            _feed(node, '/drop/airspeed', encode_stamped6(
                ns, 'l', (v * math.sin(theta), 0, -v * math.cos(theta), 0, 0, 0)))


REPORTING = {'diagnostics_period': 0.2, 'stale_timeout': 2.0, 'forecast_rate': 50.0,
             'forecast_output_dt': 0.05, 'forecast_horizon': 10.0, 'topic_poll_period': 1.0,
             'fault_hold': 3.0}


def test_runtime_change_of_reporting_parameters_keeps_the_estimate(node):
    from rclpy.parameter import Parameter
    _drop_through(node, 101.5)
    estimator = node.pipeline.estimator
    c_init, cells = estimator.estimate.c_init, estimator.config.riser_cells
    assert c_init is not None
    for name, value in REPORTING.items():
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert result.successful, (name, result.reason)
        assert node.pipeline.estimator is estimator, name
        assert estimator.estimate.c_init == c_init, name
    config = estimator.config
    assert (config.diagnostics_period, config.stale_timeout, config.forecast_period,
            config.forecast_output_dt, config.forecast_horizon, config.fault_hold) == (
        0.2, 2.0, 0.02, 0.05, 10.0, 3.0)
    assert (estimator.monitor.stale_timeout, estimator.monitor.hold) == (2.0, 3.0)
    assert config.riser_cells == cells
    # used at once: a forecast at the new spacing and horizon, diagnostics at the new period
    outputs = []
    for i, (t, v, theta, load) in enumerate(motion(2.6)):
        if t <= 101.5:
            continue
        ns = int(round(t * 1e9))
        if i % 2 == 0:
            outputs += _feed(node, '/drop/riser_load/r0',
                             encode_stamped6(ns, 'p', (0, 0, load, 0, 0, 0)))
        if i % 20 == 0:
            outputs += _feed(node, '/drop/airspeed', encode_stamped6(
                ns, 'l', (v * math.sin(theta), 0, -v * math.cos(theta), 0, 0, 0)))
    forecasts = [m for t, m in outputs if t == '/decel_drag/forecast']
    assert forecasts
    rows = np.array(forecasts[-1].data).reshape(-1, len(FORECAST_COLUMNS))
    assert np.diff(rows[:, 0]) == pytest.approx(0.05, abs=1e-9)
    stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
              for t, m in outputs if t == '/diagnostics']
    assert len(stamps) >= 2 and np.diff(stamps) == pytest.approx(0.2, abs=0.01)
    assert estimator.estimate.c_init is not None
    # a physics parameter still rebuilds the estimator
    assert node.set_parameters([Parameter('cd_steady', value=0.9)])[0].successful
    assert node.pipeline.estimator is not estimator
    assert node.pipeline.estimator.config.diagnostics_period == 0.2


def test_idle_diagnostics_compare_input_time_with_input_time(node):
    """
    Stamps from a recording (1970 here) and no use_sim_time.

    The idle diagnostics judge a silent topic by the time since its last message arrived, not wall
    clock minus stamp.
    """
    import time
    node._subscribe('/drop/riser_load/r0')
    for ns in (100_000_000_000, 100_002_000_000):
        _feed(node, '/drop/riser_load/r0', encode_stamped6(ns, 'p', (0, 0, 5.0, 0, 0, 0)))
    _feed(node, '/drop/airspeed', encode_stamped6(100_002_000_000, 'l', (0, 0, -40.0, 0, 0, 0)))
    _published(node, node._keep_diagnostics)      # the first tick only notes the count
    _published(node, node._keep_diagnostics)      # idle once: the held samples stay held
    time.sleep(0.8)                               # > stale_timeout (0.5 s) of silence
    published = _published(node, node._keep_diagnostics)   # idle twice (1 s): released
    diagnostics = [m for t, m in published if t == '/diagnostics']
    assert len(diagnostics) == 1
    inputs = next(s for s in diagnostics[0].status if s.name == 'decel_drag: inputs')
    found = re.findall(r'(/drop/[a-z_/0-9]+): stale, no message for ([0-9.]+) s', inputs.message)
    assert {topic for topic, _ in found} == {
        '/drop/airspeed', '/drop/riser_load/r0'}, inputs.message
    for _, silent in found:
        assert 0.7 <= float(silent) <= 5.0, inputs.message


def test_descriptors_carry_ranges_and_descriptions(node):
    descriptor = node.describe_parameter('payload_mass')
    assert 'total suspended mass' in descriptor.description
    assert descriptor.floating_point_range[0].to_value == 1.0e5
    assert node.describe_parameter('input_queue_depth').integer_range[0].from_value == 1


def _published(node, action):
    """
    Run ``action()``.

    Returns the (topic, message) pairs the node published meanwhile (serialized ones read back as a
    subscriber would).
    """
    published = []
    original = {t: p.publish for t, p in node._publishers_by_topic.items()}

    def record(msg, topic, msg_type):
        published.append((topic, deserialize_message(msg, msg_type)
                         if isinstance(msg, bytes) else msg))
    for topic_name, publisher in node._publishers_by_topic.items():
        publisher.publish = lambda msg, t=topic_name, c=publisher.msg_type: record(msg, t, c)
    try:
        action()
    finally:
        for topic_name, publisher in node._publishers_by_topic.items():
            publisher.publish = original[topic_name]
    return published


def _feed(node, topic, raw):
    """
    Call the subscription callback of ``topic`` as the executor would.

    Returns what it published.
    """
    return _published(node, lambda: node._inputs[topic].callback(raw))


def test_callbacks_never_raise_and_never_publish_non_finite(node):
    node.pipeline.add_riser_topic('/drop/riser_load/r0')
    node._subscribe('/drop/riser_load/r0')
    outputs = []
    for i, (t, v, theta, load) in enumerate(motion(2.0)):
        ns = int(t * 1e9)
        if i % 2 == 0:
            value = math.nan if i == 700 else (1e9 if i == 702 else load)
            outputs += _feed(node, '/drop/riser_load/r0',
                             encode_stamped6(ns, 'p', (0, 0, value, 0, 0, 0)))
        if i % 20 == 0:
            vx = math.inf if i == 800 else v * math.sin(theta)
            outputs += _feed(node, '/drop/airspeed', encode_stamped6(ns,
                             'l', (vx, 0, -v * math.cos(theta), 0, 0, 0)))
    outputs += _feed(node, '/drop/airspeed', b'\x00\x01\x00\x00garbage')
    outputs += _published(node, lambda: node.pipeline.diagnostics(200.0))
    drags = [m for t, m in outputs if t == '/decel_drag/drag']
    assert drags
    for msg in drags:
        assert all(math.isfinite(c)
                   for c in (msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z))
    for t, msg in outputs:
        if t == '/decel_drag/forecast':
            assert all(math.isfinite(x) for x in msg.data)
    diagnostics = [m for t, m in outputs if t == '/diagnostics'][-1]
    inputs = next(s for s in diagnostics.status if s.name == 'decel_drag: inputs')
    values = {kv.key: kv.value for kv in inputs.values}
    assert inputs.level[0] == 2 and 'undecodable' in values['/drop/airspeed problem']
    assert values['/drop/riser_load/r0 received'] == '1000'
    assert values['/drop/airspeed undecodable'] == '1'
    # recovery: the next diagnostics no longer report it as a current problem
    again = _published(node, lambda: node.pipeline.diagnostics(201.0))[-1][1]
    inputs = next(s for s in again.status if s.name == 'decel_drag: inputs')
    values = {kv.key: kv.value for kv in inputs.values}
    assert '/drop/airspeed problem' not in values and values['/drop/airspeed undecodable'] == '1'


IMPOSTOR = """
import sys, time, rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node('impostor')
node.create_publisher(String, '/drop/airspeed', 10)
print('ready', flush=True)
sys.stdin.read()
"""


def test_wrong_type_on_a_contract_topic_stops_the_node_at_start_up():
    import subprocess
    import sys
    impostor = subprocess.Popen([sys.executable, '-c', IMPOSTOR], env=ros_helpers.env(),
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert impostor.stdout.readline().strip() == 'ready'
        result = ros_helpers.run('decel-drag-node', *node_args(), timeout=30)
    finally:
        impostor.communicate('', timeout=10)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines()[-1] == (
        'decel-drag-node: error: topic /drop/airspeed has type std_msgs/msg/String, '
        'expected geometry_msgs/msg/TwistStamped')


def test_runtime_topic_parameter_naming_a_topic_of_another_type_is_refused(node):
    import time
    import rclpy
    from geometry_msgs.msg import TwistStamped, WrenchStamped
    from rclpy.parameter import Parameter
    context = rclpy.Context()
    rclpy.init(context=context)
    other = rclpy.create_node('other_sensors', context=context)
    other.create_publisher(WrenchStamped, '/test/wrench', 10)
    other.create_publisher(TwistStamped, '/test/twist', 10)
    try:
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not (
                node.get_publishers_info_by_topic('/test/wrench')
                and node.get_publishers_info_by_topic('/test/twist')):
            time.sleep(0.1)
        estimator = node.pipeline.estimator
        result = node.set_parameters([Parameter('airspeed_topic', value='/test/wrench')])[0]
        assert not result.successful
        assert result.reason == ('airspeed_topic: topic /test/wrench has type '
                                 'geometry_msgs/msg/WrenchStamped, expected '
                                 'geometry_msgs/msg/TwistStamped')
        result = node.set_parameters([Parameter('riser_load_topics', value=['/test/twist'])])[0]
        assert not result.successful
        assert result.reason == ('riser_load_topics: topic /test/twist has type '
                                 'geometry_msgs/msg/TwistStamped, expected '
                                 'geometry_msgs/msg/WrenchStamped')
        assert node.get_parameter('airspeed_topic').value == 'drop/airspeed'
        assert node.settings.airspeed_topic == '/drop/airspeed'
        assert node.pipeline.estimator is estimator
        # a topic of the right type is taken
        assert node.set_parameters(
            [Parameter('airspeed_topic', value='/test/twist')])[0].successful
        assert '/test/twist' in node._inputs
    finally:
        other.destroy_node()
        rclpy.try_shutdown(context=context)


def test_incompatible_qos_publisher_is_reported(node):
    import time
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    context = rclpy.Context()
    rclpy.init(context=context)
    sensor = rclpy.create_node('best_effort_sensor', context=context)
    sensor.create_publisher(TwistStamped, '/drop/airspeed',
                            QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and '/drop/airspeed' not in node.pipeline.problems:
            executor.spin_once(timeout_sec=0.1)
        node._poll_graph()   # the type check passes: it must not clear the QoS problem
    finally:
        executor.shutdown()
        sensor.destroy_node()
        rclpy.try_shutdown(context=context)
    level, reason = node.pipeline.problems['/drop/airspeed']
    assert level == 2 and 'RELIABILITY' in reason and 'input_reliability' in reason
