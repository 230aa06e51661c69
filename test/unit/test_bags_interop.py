"""Interoperability of the recordings with an independent reader and writer (rosbags)."""
import math

import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from conftest import BAGS
from decel_drag_ros.recording.bag import Recording
from decel_drag_ros.contract import AIRSPEED_TOPIC, AIRSPEED_TYPE, RISER_LOAD_TYPE
from decel_drag_ros.contract import GNSS_VELOCITY_TOPIC, IMU_TOPIC, IMU_TYPE
from decel_drag_ros.events import AirspeedSample, RiserLoadSample
from decel_drag_ros.sim.presets import BAG_PRESETS, FIELD_BAG_PRESETS
from decel_drag_ros.commands.simulate import simulate_drop

pytestmark = pytest.mark.unit

STORE = get_typestore(Stores.ROS2_JAZZY)
BAG_FILES = sorted(BAGS.glob('*.mcap'))
#: the bags with riser-load cells and an airspeed sensor
CELL_BAG_FILES = [p for p in BAG_FILES if p.stem not in FIELD_BAG_PRESETS]


def test_every_preset_has_a_bag():
    assert {p.stem for p in BAG_FILES} >= set(BAG_PRESETS)


def _check_connections(reader, rec):
    """Check that rosbags sees the recording's channels, message counts and QoS (reliable, 0)."""
    assert {c.topic: c.msgtype for c in reader.connections} == rec.channels
    assert {c.topic: c.msgcount for c in reader.connections} == rec.message_counts()
    for conn in reader.connections:
        (qos,) = conn.ext.offered_qos_profiles
        assert qos.reliability.name == 'RELIABLE' and qos.depth == 0


def _vector(v):
    return (v.x, v.y, v.z)


@pytest.mark.parametrize('name', list(FIELD_BAG_PRESETS))
def test_rosbags_decodes_the_imu_and_gnss_messages_we_wrote(name):
    """
    Each Imu and TwistStamped message of the bundled IMU + GNSS drop is the simulator's.

    Decoded by rosbags: log time, stamp, frame, specific force, angular rate, velocity.
    """
    path = BAGS / f'{name}.mcap'
    written = sorted(m for m in simulate_drop(name).messages
                     if m[2] in (IMU_TOPIC, GNSS_VELOCITY_TOPIC))
    theirs = []
    with AnyReader([path], default_typestore=STORE) as reader:
        _check_connections(reader, Recording(path))
        assert {c.topic: c.msgtype for c in reader.connections}[IMU_TOPIC] == IMU_TYPE
        fields = [c for c in reader.connections if c.topic in (IMU_TOPIC, GNSS_VELOCITY_TOPIC)]
        for conn, log_ns, raw in reader.messages(connections=fields):
            msg = reader.deserialize(raw, conn.msgtype)
            stamp_ns = msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec
            if conn.msgtype == IMU_TYPE:
                values = _vector(msg.linear_acceleration) + _vector(msg.angular_velocity)
            else:
                values = _vector(msg.twist.linear) + _vector(msg.twist.angular)
            theirs.append((log_ns, stamp_ns, conn.topic, values, msg.header.frame_id))
    counts = {topic: sum(m[2] == topic for m in theirs) for topic in (IMU_TOPIC,
                                                                      GNSS_VELOCITY_TOPIC)}
    assert counts == {IMU_TOPIC: 1029, GNSS_VELOCITY_TOPIC: 26}    # 5.1 s at 200 Hz and 5 Hz
    assert sorted(theirs) == written


@pytest.mark.parametrize('path', CELL_BAG_FILES, ids=lambda p: p.stem)
def test_rosbags_reads_what_recording_reads(path):
    rec = Recording(path)
    ours = list(rec.events())
    theirs = []
    with AnyReader([path], default_typestore=STORE) as reader:
        _check_connections(reader, rec)
        contract = [c for c in reader.connections if c.topic == AIRSPEED_TOPIC
                    or c.topic.startswith('/drop/riser_load/')]
        for conn, _, raw in reader.messages(connections=contract):
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            if conn.msgtype == AIRSPEED_TYPE:
                v = msg.twist.linear
                theirs.append(AirspeedSample(conn.topic, stamp,
                              v.x, v.y, v.z, msg.header.frame_id))
            else:
                f = msg.wrench.force
                tension = math.copysign(math.sqrt(f.x ** 2 + f.y ** 2 + f.z ** 2), f.z)
                theirs.append(RiserLoadSample(conn.topic, stamp,
                              conn.topic.rsplit('/', 1)[1], tension))
    assert len(theirs) == len(ours) > 5000
    assert sorted(theirs) == sorted(ours)


def test_recording_reads_a_rosbags_written_bag(tmp_path):
    from rosbags.typesys.stores.ros2_jazzy import (
        builtin_interfaces__msg__Time as Time, geometry_msgs__msg__Twist as Twist,
        geometry_msgs__msg__TwistStamped as TwistStamped, geometry_msgs__msg__Vector3 as Vector3,
        geometry_msgs__msg__Wrench as Wrench, geometry_msgs__msg__WrenchStamped as WrenchStamped,
        std_msgs__msg__Header as Header)
    out = tmp_path / 'rosbags_drop'
    t0 = 1_760_000_000 * 10 ** 9
    expected = []
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        air = writer.add_connection(AIRSPEED_TOPIC, AIRSPEED_TYPE, typestore=STORE)
        cells = [writer.add_connection(f'/drop/riser_load/c{i}', RISER_LOAD_TYPE, typestore=STORE)
                 for i in range(3)]
        for k in range(200):
            t = t0 + k * 2_000_000
            stamp = Time(sec=t // 10 ** 9, nanosec=t % 10 ** 9)
            seconds = t // 10 ** 9 + (t % 10 ** 9) * 1e-9
            for i, conn in enumerate(cells):
                msg = WrenchStamped(header=Header(stamp=stamp, frame_id='cell'),
                                    wrench=Wrench(force=Vector3(x=0.0, y=0.0, z=10.0 * i + k),
                                                  torque=Vector3(x=0.0, y=0.0, z=0.0)))
                writer.write(conn, t, STORE.serialize_cdr(msg, RISER_LOAD_TYPE))
                expected.append(RiserLoadSample(conn.topic, seconds, f'c{i}', 10.0 * i + k))
            if k % 10 == 0:
                msg = TwistStamped(header=Header(stamp=stamp, frame_id='level'),
                                   twist=Twist(linear=Vector3(x=40.0 - k * 0.1, y=0.0, z=-1.0),
                                               angular=Vector3(x=0.0, y=0.0, z=0.0)))
                writer.write(air, t, STORE.serialize_cdr(msg, AIRSPEED_TYPE))
                expected.append(AirspeedSample(AIRSPEED_TOPIC, seconds,
                                40.0 - k * 0.1, 0.0, -1.0, 'level'))
    (mcap_file,) = out.glob('*.mcap')
    assert Recording(out).path == mcap_file     # the bag directory works too
    rec = Recording(mcap_file)
    assert rec.warnings == []
    assert rec.channels[AIRSPEED_TOPIC] == AIRSPEED_TYPE
    assert rec.message_counts() == {AIRSPEED_TOPIC: 20,
                                    **{f'/drop/riser_load/c{i}': 200 for i in range(3)}}
    assert sorted(rec.events()) == sorted(expected)
    assert 'drop' not in rec.metadata
    with pytest.raises(Exception, match='no "drop" metadata'):
        rec.drop_parameters()
