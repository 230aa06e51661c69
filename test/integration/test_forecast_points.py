"""
The forecast as ``/decel_drag/forecast_points`` and as ``/decel_drag/forecast_samples``.

``/decel_drag/forecast_points``: the forecast per quantity as a
``trajectory_msgs/msg/JointTrajectory``, each quantity against ``time_from_start``; its CDR
decodes to the forecast rows, the replay records one per forecast, and it costs little more
than the forecast array. ``/decel_drag/forecast_samples``: one ``sensor_msgs/msg/JointState``
per forecast row, stamped at the row's time, recorded at the forecast's input time.
"""
import contextlib
import importlib
import io
import time

import numpy as np
import pytest
from conftest import BAGS, CONFIG
from decel_drag_ros.commands import cli
from decel_drag_ros.recording.bag import Recording
from decel_drag_ros.recording.cdr import encode_joint_states, encode_joint_trajectory
from decel_drag_ros.events import FORECAST_COLUMNS, ForecastOutput
from decel_drag_ros.ros.ros_messages import (FORECAST_POINTS_TOPIC, FORECAST_QUANTITIES,
                                             FORECAST_SAMPLES_TOPIC, FORECAST_TOPIC,
                                             MAX_FORECAST_SAMPLES, OUTPUT_TYPES, forecast_message,
                                             forecast_points_message, forecast_sample_rows,
                                             forecast_samples_messages, trajectory_message)

pytestmark = pytest.mark.integration

BAG = BAGS / 'half_scale_c9.mcap'
PARAMS = CONFIG / 'half_scale_c9.yaml'
#: the forecast points may cost at most this many times the forecast array (a copy of the
#: rows) to encode, and less than the trajectory
MAX_COST_RATIO = 10.0


def message_class(msgtype):
    package, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


def decode(raw, msgtype):
    from rclpy.serialization import deserialize_message
    return deserialize_message(bytes(raw), message_class(msgtype))


def duration_ns(duration):
    return duration.sec * 1_000_000_000 + duration.nanosec


def assert_points_match(msg, points, frame_id):
    """``msg`` (a decoded JointTrajectory) holds ``points`` (N x 6 forecast rows) exactly."""
    start = int(round(points[0, 0] * 1e9)) if len(points) else None
    if start is not None:
        assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == start
    assert msg.header.frame_id == frame_id
    assert list(msg.joint_names) == list(FORECAST_QUANTITIES) == list(FORECAST_COLUMNS[1:])
    assert len(msg.points) == len(points)
    for point, row in zip(msg.points, points):
        assert np.array_equal(np.asarray(point.positions), row[1:])
        assert duration_ns(point.time_from_start) == int(np.rint(row[0] * 1e9)) - start
        assert abs(duration_ns(point.time_from_start) * 1e-9 - (row[0] - points[0, 0])) < 1e-6
        assert len(point.velocities) == len(point.accelerations) == len(point.effort) == 0


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """Return the replay's output recording of the bundled half-scale C-9 drop."""
    out = tmp_path_factory.mktemp('forecast_points') / 'out.mcap'
    with contextlib.redirect_stdout(io.StringIO()):
        status = cli.main(['replay', str(BAG), '--params-file', str(PARAMS), '-o', str(out)])
    assert status == 0
    return Recording(out)


def forecasts(recording):
    """
    Pair each forecast with the forecast points of the same input time.

    Returns [(forecast rows N x 10, decoded forecast points)].
    """
    arrays, trajectories = {}, {}
    for message in recording.messages(topics=[FORECAST_TOPIC, FORECAST_POINTS_TOPIC]):
        if message.topic == FORECAST_TOPIC:
            msg = decode(message.data, OUTPUT_TYPES[FORECAST_TOPIC])
            arrays[message.log_time_ns] = np.asarray(msg.data).reshape(-1, len(FORECAST_COLUMNS))
        else:
            trajectories[message.log_time_ns] = decode(message.data,
                                                       OUTPUT_TYPES[FORECAST_POINTS_TOPIC])
    assert sorted(arrays) == sorted(trajectories)
    return [(arrays[t], trajectories[t]) for t in sorted(arrays)]


def test_the_topic_is_a_joint_trajectory_output():
    assert OUTPUT_TYPES[FORECAST_POINTS_TOPIC] == 'trajectory_msgs/msg/JointTrajectory'


def test_replay_records_one_forecast_points_message_per_forecast(recorded):
    counts = recorded.message_counts()
    assert recorded.channels[FORECAST_POINTS_TOPIC] == 'trajectory_msgs/msg/JointTrajectory'
    assert counts[FORECAST_POINTS_TOPIC] == counts[FORECAST_TOPIC] > 10


def test_every_recorded_forecast_decodes_to_the_forecast_rows(recorded):
    pairs = forecasts(recorded)
    assert len(pairs) > 10
    frame_id = recorded_frame(recorded)
    assert max(len(points) for points, _ in pairs) > 50
    for points, msg in pairs:
        assert_points_match(msg, points, frame_id)


def recorded_frame(recording):
    """frame_id of the recording's first trajectory (the airspeed input's frame)."""
    (message, *_) = recording.messages(topics=['/decel_drag/trajectory'])
    return decode(message.data, OUTPUT_TYPES['/decel_drag/trajectory']).header.frame_id


@pytest.mark.parametrize('frame_id', ['', 'a', 'abc', 'odom', 'payload_ned'])
@pytest.mark.parametrize('n', [0, 1, 2, 7])
def test_encoding_decodes_exactly_for_every_alignment(frame_id, n):
    # frame ids of each length modulo 8 move the points' start on and off the 8-byte grid
    rng = np.random.default_rng(n + len(frame_id))
    t = 1750000000.25 + np.cumsum(rng.uniform(0.001, 0.01, n))
    points = np.column_stack((t, rng.normal(scale=1e3, size=(n, len(FORECAST_COLUMNS) - 1))))
    output = ForecastOutput(stamp=float(t[0]) if n else 0.0, points=points,
                            downrange=np.zeros(n), frame_id=frame_id)
    msg = decode(forecast_points_message(output), OUTPUT_TYPES[FORECAST_POINTS_TOPIC])
    assert_points_match(msg, points, frame_id)


def test_encoder_joint_names_of_any_length():
    names = ('x', 'yy', 'zzz')
    values = np.arange(6.0).reshape(2, 3) * 0.1
    msg = decode(encode_joint_trajectory(stamp_ns=3_000_000_001, frame_id='f', joint_names=names,
                                         times_ns=[0, 1_500_000_000], positions=values),
                 'trajectory_msgs/msg/JointTrajectory')
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (3, 1)
    assert list(msg.joint_names) == list(names)
    assert [list(p.positions) for p in msg.points] == values.tolist()
    assert [(p.time_from_start.sec, p.time_from_start.nanosec) for p in msg.points] == \
        [(0, 0), (1, 500_000_000)]


def best_time(function, output, repeats=200):
    """Least wall time (s) of ``function(output)`` over ``repeats`` calls."""
    best = float('inf')
    for _ in range(repeats):
        start = time.perf_counter()
        function(output)
        best = min(best, time.perf_counter() - start)
    return best


def long_forecast(n=3000, step=0.005):
    """Return a forecast of ``n`` points ``step`` s apart (a long horizon at a fine step)."""
    rng = np.random.default_rng(3)
    t = 1750000000.0 + step * np.arange(n)
    points = np.column_stack((t, rng.uniform(1.0, 2e3, size=(n, len(FORECAST_COLUMNS) - 1))))
    return points


@pytest.mark.parametrize('which', ['largest recorded', 'long'])
def test_encode_cost_is_a_small_multiple_of_the_forecast_array(recorded, which):
    if which == 'long':
        points = long_forecast()
    else:
        points, _ = max(forecasts(recorded), key=lambda pair: len(pair[0]))
    output = ForecastOutput(stamp=float(points[0, 0]), points=points,
                            downrange=np.zeros(len(points)), frame_id='odom')
    cost = best_time(forecast_points_message, output)
    ratio = cost / best_time(forecast_message, output)
    path_ratio = cost / best_time(trajectory_message, output)
    print(f'{len(points)} points: forecast points {cost * 1e6:.1f} us, {ratio:.2f} x the '
          f'forecast array, {path_ratio:.2f} x the trajectory')
    assert ratio < MAX_COST_RATIO
    assert path_ratio < 1.0


def stamp_ns(header):
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def assert_samples_match(messages, rows, frame_id):
    """``messages`` (decoded JointStates) hold ``rows`` (forecast rows) exactly, one each."""
    assert len(messages) == len(rows)
    for msg, row in zip(messages, rows):
        assert stamp_ns(msg.header) == int(np.rint(row[0] * 1e9))
        assert msg.header.frame_id == frame_id
        assert list(msg.name) == list(FORECAST_COLUMNS[1:])
        assert np.array_equal(np.asarray(msg.position), row[1:])
        assert len(msg.velocity) == len(msg.effort) == 0


def test_replay_records_every_forecast_row_as_a_sample_at_the_forecast_input_time(recorded):
    assert recorded.channels[FORECAST_SAMPLES_TOPIC] == 'sensor_msgs/msg/JointState'
    arrays, samples = {}, {}
    for message in recorded.messages(topics=[FORECAST_TOPIC, FORECAST_SAMPLES_TOPIC]):
        if message.topic == FORECAST_TOPIC:
            msg = decode(message.data, OUTPUT_TYPES[FORECAST_TOPIC])
            arrays[message.log_time_ns] = np.asarray(msg.data).reshape(-1, len(FORECAST_COLUMNS))
        else:
            samples.setdefault(message.log_time_ns, []).append(
                decode(message.data, OUTPUT_TYPES[FORECAST_SAMPLES_TOPIC]))
    assert sorted(samples) == sorted(arrays) and len(arrays) > 10
    # the bundled forecasts are all shorter than the thinning limit: every row is a sample
    assert 50 < max(len(rows) for rows in arrays.values()) <= MAX_FORECAST_SAMPLES
    frame_id = recorded_frame(recorded)
    for log_time_ns, rows in arrays.items():
        assert_samples_match(samples[log_time_ns], rows, frame_id)


@pytest.mark.parametrize('frame_id', ['', 'a', 'abc', 'odom', 'payload_ned'])
@pytest.mark.parametrize('joints', [1, 2, 5])
def test_joint_states_decode_exactly_for_every_alignment(frame_id, joints):
    # frame ids and names of each length modulo 8 move the positions on and off the 8-byte grid
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    names = [n * (i + 1) for i, n in enumerate('abcde'[:joints])]
    stamps = [0, 1, 1_999_999_999, 1_750_000_001_317_000_000]
    values = np.random.default_rng(joints).normal(scale=1e3, size=(len(stamps), joints))
    raw = encode_joint_states(stamps_ns=stamps, frame_id=frame_id, names=names, positions=values)
    decoded = [deserialize_message(m, JointState) for m in raw]
    assert [stamp_ns(m.header) for m in decoded] == stamps
    assert all(m.header.frame_id == frame_id and list(m.name) == names for m in decoded)
    assert [list(m.position) for m in decoded] == values.tolist()
    assert all(len(m.velocity) == len(m.effort) == 0 for m in decoded)


@pytest.mark.parametrize('n', [1, MAX_FORECAST_SAMPLES, MAX_FORECAST_SAMPLES + 1, 1501, 6001])
def test_a_long_forecast_is_thinned_evenly_to_at_most_the_limit(n):
    rows = forecast_sample_rows(n)
    assert rows[0] == 0 and rows[-1] == n - 1 and len(rows) <= MAX_FORECAST_SAMPLES
    if n <= MAX_FORECAST_SAMPLES:
        assert rows.tolist() == list(range(n))
    else:
        steps = set(np.diff(rows[:-1]).tolist())
        assert len(steps) == 1 and 0 < rows[-1] - rows[-2] <= steps.pop()
        assert len(rows) > MAX_FORECAST_SAMPLES // 2
    points = long_forecast(n)
    output = ForecastOutput(stamp=float(points[0, 0]), points=points, downrange=np.zeros(n),
                            frame_id='odom')
    decoded = [decode(m, OUTPUT_TYPES[FORECAST_SAMPLES_TOPIC])
               for m in forecast_samples_messages(output)]
    assert_samples_match(decoded, points[rows], 'odom')
