"""The fixed-layout CDR codecs against rclpy's own serializer, and drop-parameter validation."""
import math

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped, WrenchStamped
from nav_msgs.msg import Path
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray

from decel_drag_ros.recording.cdr import (CdrError, decode_stamped6, encode_clock,
                                          encode_float64_array, encode_path, encode_stamped6)
from decel_drag_ros.drop import DropParameters

pytestmark = pytest.mark.unit


@pytest.mark.parametrize('frame_id', ['', 'a', 'abc', 'abcd', 'payload', 'local_level_frame'])
def test_decode_matches_rclpy_serialization(frame_id):
    msg = WrenchStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1_750_000_012, 345_678_901
    msg.header.frame_id = frame_id
    msg.wrench.force.x, msg.wrench.force.z, msg.wrench.torque.y = 1.5, -3.25, 7.0
    stamp, fid, *values = decode_stamped6(serialize_message(msg))
    assert fid == frame_id
    assert stamp == pytest.approx(1_750_000_012.345678901, abs=1e-6)
    assert values == [1.5, 0.0, -3.25, 0.0, 7.0, 0.0]


@pytest.mark.parametrize('frame_id', ['', 'xy', 'map'])
def test_encode_is_read_back_by_rclpy(frame_id):
    raw = encode_stamped6(1_750_000_001_000_000_002, frame_id, (10.0, -2.0, 0.5, 0, 0, 0))
    msg = deserialize_message(raw, TwistStamped)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1_750_000_001, 2)
    assert msg.header.frame_id == frame_id
    assert (msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z) == (10.0, -2.0, 0.5)
    clock = deserialize_message(encode_clock(5_000_000_001), Clock)
    assert (clock.clock.sec, clock.clock.nanosec) == (5, 1)


@pytest.mark.parametrize('label', ['p', 'points', 'abc'])
@pytest.mark.parametrize('rows', [0, 1, 3, 7])
def test_float64_array_is_read_back_by_rclpy(label, rows):
    data = np.random.default_rng(rows).normal(size=(rows, 6))
    raw = encode_float64_array([(label, rows, 6 * rows), ('t,V,F_r', 6, 6)], data, data_offset=2)
    msg = deserialize_message(raw, Float64MultiArray)
    assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == \
        [(label, rows, 6 * rows), ('t,V,F_r', 6, 6)]
    assert msg.layout.data_offset == 2
    assert np.array_equal(np.asarray(msg.data), data.ravel())
    assert len(raw) == len(serialize_message(msg))   # same layout, padding included


@pytest.mark.parametrize('frame_id', ['', 'a', 'abc', 'abcd', 'map', 'local_level_frame'])
@pytest.mark.parametrize('count', [0, 1, 2, 5])
def test_path_is_read_back_by_rclpy(frame_id, count):
    stamps = 1_750_000_000_123_456_789 + 20_000_000 * np.arange(count)
    poses = np.random.default_rng(count).normal(size=(count, 7))
    raw = encode_path(5_000_000_007, frame_id, stamps, poses)
    msg = deserialize_message(raw, Path)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == \
        (5, 7, frame_id)
    assert len(msg.poses) == count
    for pose, stamp, values in zip(msg.poses, stamps, poses):
        assert pose.header.frame_id == frame_id
        assert pose.header.stamp.sec * 1_000_000_000 + pose.header.stamp.nanosec == stamp
        p, q = pose.pose.position, pose.pose.orientation
        assert [p.x, p.y, p.z, q.x, q.y, q.z, q.w] == values.tolist()
    assert len(raw) == len(serialize_message(msg))


def test_truncated_buffer_is_a_cdr_error():
    raw = encode_stamped6(0, 'frame', (1, 2, 3, 4, 5, 6))
    with pytest.raises(CdrError):
        decode_stamped6(raw[:30])


def _c9(**changes):
    values = dict(payload_mass=45.4, canopy_area=16.4, canopy_diameter=4.57, chute_air_volume=10.0,
                  cd_steady=1.0, air_density=1.186)
    values.update(changes)
    return values


def test_drop_parameters_round_trip_through_metadata():
    drop = DropParameters.from_mapping(_c9())
    meta = drop.to_metadata()
    assert all(isinstance(v, str) for v in meta.values())
    assert DropParameters.from_mapping(meta) == drop
    assert drop.weight == pytest.approx(45.4 * 9.80665)


@pytest.mark.parametrize('name,value', [('payload_mass', 0.0), ('canopy_area', -1.0),
                                        ('cd_steady', math.nan), ('air_density', math.inf),
                                        ('chute_air_volume', -0.5)])
def test_non_physical_parameter_is_named_with_its_range(name, value):
    with pytest.raises(ValueError, match=rf'^{name}=.* outside the allowed range .*{name}'):
        DropParameters.from_mapping(_c9(**{name: value}))


def test_missing_and_non_numeric_parameters_are_named():
    values = _c9()
    del values['cd_steady']
    with pytest.raises(ValueError, match='missing drop parameter.*cd_steady'):
        DropParameters.from_mapping(values)
    with pytest.raises(ValueError, match="payload_mass='heavy' is not a number"):
        DropParameters.from_mapping(_c9(payload_mass='heavy'))
