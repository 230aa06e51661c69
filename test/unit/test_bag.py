"""
decel_drag_ros.recording.bag: the recording contract written exactly, read fast.

Damage is answered clearly.
"""
import math
import struct
import tracemalloc

import pytest
import yaml
from mcap.reader import make_reader

from decel_drag_ros.recording.bag import (Recording, RecordingError, RecordingWriter,
                                          offered_qos_profiles, schema_text, type_hash)
from decel_drag_ros.contract import AIRSPEED_TOPIC, AIRSPEED_TYPE, RISER_LOAD_TYPE
from decel_drag_ros.recording.cdr import encode_stamped6
from decel_drag_ros.events import AirspeedSample, RiserLoadSample

pytestmark = pytest.mark.unit

T0 = 1_750_000_000 * 10**9
DROP = {'payload_mass': '45.359237', 'canopy_area': '16.4', 'canopy_diameter': '4.572',
        'chute_air_volume': '7.5', 'cd_steady': '1.016', 'air_density': '1.186'}
SEPARATOR = '\n' + '=' * 80 + '\n'


def write_drop(path, n=3000, compression='zstd', cells=('r0', 'r1'), airspeed_type=AIRSPEED_TYPE,
               metadata=True, chunk_size=1 << 16):
    """Return a small contract recording: n cell sample times at 500 Hz, airspeed every 10th."""
    with RecordingWriter(path, compression=compression, chunk_size=chunk_size) as w:
        w.add_channel(AIRSPEED_TOPIC, airspeed_type)
        for c in cells:
            w.add_channel(f'/drop/riser_load/{c}', RISER_LOAD_TYPE)
        w.add_channel('/truth/drag', RISER_LOAD_TYPE)
        if metadata:
            w.add_metadata('drop', DROP)
            w.add_metadata('truth', {'c_init': '3.17', 'beta': '5.99'})
        for i in range(n):
            t = T0 + i * 2_000_000
            for j, c in enumerate(cells):
                data = encode_stamped6(t, 'cell', (3.0, 0.0, 4.0 * (i + j), 0, 0, 0))
                w.write(f'/drop/riser_load/{c}', t, data)
            if i % 10 == 0:
                data = encode_stamped6(t, 'level', (50.0 - i * 0.01, 0.0, -2.0, 0, 0, 0))
                w.write(AIRSPEED_TOPIC, t, data)
    return path


@pytest.fixture
def drop_file(tmp_path):
    return write_drop(tmp_path / 'drop.mcap')


# ---------------------------------------------------------------------------- the contract

def test_schema_text_is_rosbag2s_layout():
    text = schema_text(RISER_LOAD_TYPE)
    parts = text.split(SEPARATOR)
    assert parts[0].startswith('# A wrench with reference coordinate frame and timestamp')
    # rosbag2_storage_mcap: depth first, each definition's field types in sorted order
    names = [p.split('\n', 1)[0] for p in parts[1:]]
    assert names == ['MSG: geometry_msgs/Wrench', 'MSG: geometry_msgs/Vector3',
                     'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']
    assert 'float64 x' in parts[2] and 'uint32 nanosec' in parts[4]
    twist = schema_text(AIRSPEED_TYPE).split(SEPARATOR)
    assert [p.split('\n', 1)[0] for p in twist[1:3]] == ['MSG: geometry_msgs/Twist',
                                                         'MSG: geometry_msgs/Vector3']


@pytest.mark.parametrize('msgtype', ['nav_msgs/msg/Path', 'diagnostic_msgs/msg/DiagnosticArray',
                                     'std_msgs/msg/Float64MultiArray', 'rosgraph_msgs/msg/Clock'])
def test_schema_dependencies_match_rosbags(msgtype):
    from rosbags.typesys import Stores, get_typestore
    ours = schema_text(msgtype).split(SEPARATOR)[1:]
    msgdef, _ = get_typestore(Stores.ROS2_JAZZY).generate_msgdef(msgtype, ros_version=2)
    theirs = msgdef.split('=' * 80 + '\n')[1:]
    assert sorted(p.split('\n', 1)[0] for p in ours) == sorted(p.split('\n', 1)[0] for p in theirs)


def test_schema_text_unknown_type():
    with pytest.raises(RecordingError, match='no_such_msgs/msg/Foo'):
        schema_text('no_such_msgs/msg/Foo')


def test_type_hash_matches_rosbags_rihs01():
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    for msgtype in (RISER_LOAD_TYPE, AIRSPEED_TYPE):
        assert type_hash(msgtype) == store.hash_rihs01(msgtype)


def test_offered_qos_profiles_yaml():
    (profile,) = yaml.safe_load(offered_qos_profiles('best_effort'))
    assert profile['reliability'] == 'best_effort' and profile['durability'] == 'volatile'
    assert profile['deadline'] == {'sec': 9223372036, 'nsec': 854775807}
    assert profile['avoid_ros_namespace_conventions'] is False
    with pytest.raises(ValueError, match='reliability'):
        offered_qos_profiles('sometimes')


def test_written_file_in_contract_per_mcap_reader(drop_file):
    reader = make_reader(open(drop_file, 'rb'))
    header = reader.get_header()
    summary = reader.get_summary()
    assert header.profile == 'ros2'
    assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
    assert {s.name for s in summary.schemas.values()} == {AIRSPEED_TYPE, RISER_LOAD_TYPE}
    for ch in summary.channels.values():
        assert ch.message_encoding == 'cdr'
        assert set(ch.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
        assert ch.metadata['topic_type_hash'].startswith('RIHS01_')
    assert {c.compression for c in summary.chunk_indexes} == {'zstd'}
    schema = next(s for s in summary.schemas.values() if s.name == RISER_LOAD_TYPE)
    assert schema.data.decode() == schema_text(RISER_LOAD_TYPE)


def test_writer_is_deterministic(tmp_path):
    a = write_drop(tmp_path / 'a.mcap').read_bytes()
    b = write_drop(tmp_path / 'b.mcap').read_bytes()
    assert a == b


def test_writer_rejects_unknown_channel(tmp_path):
    with RecordingWriter(tmp_path / 'x.mcap') as w:
        with pytest.raises(ValueError, match='/nope'):
            w.write('/nope', 0, b'')
        w.add_channel('/a', RISER_LOAD_TYPE)
        with pytest.raises(ValueError, match='already'):
            w.add_channel('/a', RISER_LOAD_TYPE)
    with pytest.raises(ValueError, match='compression'):
        RecordingWriter(tmp_path / 'y.mcap', compression='bz2')


# ---------------------------------------------------------------------------- reading

@pytest.mark.parametrize('compression', ['zstd', 'lz4', 'none'])
def test_round_trip(tmp_path, compression):
    rec = Recording(write_drop(tmp_path / 'd.mcap', n=500, compression=compression))
    assert rec.channels == {AIRSPEED_TOPIC: AIRSPEED_TYPE, '/drop/riser_load/r0': RISER_LOAD_TYPE,
                            '/drop/riser_load/r1': RISER_LOAD_TYPE, '/truth/drag': RISER_LOAD_TYPE}
    assert rec.message_counts() == {AIRSPEED_TOPIC: 50, '/drop/riser_load/r0': 500,
                                    '/drop/riser_load/r1': 500, '/truth/drag': 0}
    assert rec.warnings == []
    events = list(rec.events())
    assert len(events) == 1050
    first = events[:3]
    assert first[0] == RiserLoadSample(
        '/drop/riser_load/r0', 1_750_000_000.0, 'r0', 3.0)  # |(3, 0, 0)|
    assert first[1] == RiserLoadSample(
        '/drop/riser_load/r1', 1_750_000_000.0, 'r1', 5.0)  # |(3, 0, 4)|
    assert first[2] == AirspeedSample(AIRSPEED_TOPIC, 1_750_000_000.0, 50.0, 0.0, -2.0, 'level')
    last = [e for e in events if e.topic == '/drop/riser_load/r1'][-1]
    assert last.stamp == pytest.approx(1_750_000_000 + 499 * 0.002, abs=1e-6)
    assert last.tension == pytest.approx(math.hypot(3.0, 4.0 * 500))
    stamps = [e.stamp for e in events]
    assert stamps == sorted(stamps)


def test_messages_raw_and_filtered(drop_file):
    rec = Recording(drop_file)
    raws = list(rec.messages([AIRSPEED_TOPIC]))
    assert len(raws) == 300
    assert raws[1].topic == AIRSPEED_TOPIC and raws[1].msgtype == AIRSPEED_TYPE
    assert raws[1].log_time_ns == raws[1].publish_time_ns == T0 + 10 * 2_000_000
    assert bytes(raws[1].data) == encode_stamped6(
        T0 + 20_000_000, 'level', (49.9, 0.0, -2.0, 0, 0, 0))
    assert sum(1 for _ in rec.messages()) == 6300


def test_messages_out_of_order_file_come_in_log_time_order(tmp_path):
    path = tmp_path / 'o.mcap'
    with RecordingWriter(path, chunk_size=200) as w:
        w.add_channel('/drop/riser_load/r0', RISER_LOAD_TYPE)
        for i in (5, 3, 9, 1, 7, 0, 8, 2, 6, 4):
            t = T0 + i * 1000
            w.write('/drop/riser_load/r0', t, encode_stamped6(t, '', (0, 0, float(i), 0, 0, 0)))
    assert [e.tension for e in Recording(path).events()] == list(range(10))


def test_metadata_truth_and_drop_parameters(drop_file):
    rec = Recording(drop_file)
    assert rec.metadata['drop'] == DROP
    assert rec.truth() == {'c_init': 3.17, 'beta': 5.99}
    params = rec.drop_parameters()
    assert params.payload_mass == 45.359237 and params.chute_air_volume == 7.5
    assert rec.drop_parameters({'payload_mass': 50.0, 'cd_steady': None}).payload_mass == 50.0
    with pytest.raises(RecordingError, match='payload_mass'):
        rec.drop_parameters({'payload_mass': -1.0})


# ---------------------------------------------------------------------------- damaged recordings

def test_missing_drop_metadata(tmp_path):
    rec = Recording(write_drop(tmp_path / 'm.mcap', n=50, metadata=False))
    assert rec.truth() is None
    with pytest.raises(RecordingError, match='no "drop" metadata') as err:
        rec.drop_parameters()
    assert '\n' not in str(err.value)
    assert rec.drop_parameters({k: float(v) for k, v in DROP.items()}).canopy_area == 16.4


def test_not_mcap(tmp_path):
    path = tmp_path / 'notes.mcap'
    path.write_text('just text, not a recording\n')
    with pytest.raises(RecordingError, match='not an MCAP file'):
        Recording(path)
    with pytest.raises(RecordingError, match='cannot read'):
        Recording(tmp_path / 'absent.mcap')
    bag_dir = tmp_path / 'bag'
    bag_dir.mkdir()
    (bag_dir / 'a.mcap').write_bytes(b'')
    (bag_dir / 'b.mcap').write_bytes(b'')
    with pytest.raises(RecordingError, match='directory with 2 .mcap files'):
        Recording(bag_dir)


def test_truncated_mid_chunk_is_read_up_to_the_damage(tmp_path, drop_file):
    data = drop_file.read_bytes()
    full = list(Recording(drop_file).events())
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:int(len(data) * 0.6)])
    rec = Recording(cut)
    assert len(rec.warnings) == 1 and rec.warnings[0].startswith('truncated: read ')
    assert f'read {int(len(data) * 0.6)} of ' in rec.warnings[0]
    events = list(rec.events())
    assert 0.3 * len(full) < len(events) < 0.9 * len(full)
    assert events == full[:len(events)]
    assert sum(rec.message_counts().values()) == len(events)
    assert rec.drop_parameters().payload_mass == 45.359237   # metadata before the damage survives


def test_truncated_inside_the_first_bytes(tmp_path, drop_file):
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(drop_file.read_bytes()[:12])
    rec = Recording(cut)
    assert rec.warnings and rec.channels == {}
    with pytest.raises(RecordingError, match='no riser load topics'):
        list(rec.events())


def test_corrupted_bytes_in_a_chunk(tmp_path, drop_file):
    data = bytearray(drop_file.read_bytes())
    middle = _first_chunk_offset(bytes(data)) + 400   # inside the compressed messages
    data[middle:middle + 64] = bytes(64)
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match='corrupted') as err:
        list(Recording(bad).events())
    assert '\n' not in str(err.value)


def test_wrong_type_on_a_contract_topic(tmp_path):
    rec = Recording(write_drop(tmp_path / 'w.mcap', n=20, airspeed_type=RISER_LOAD_TYPE))
    with pytest.raises(RecordingError,
                       match='/drop/airspeed has type geometry_msgs/msg/WrenchStamped'):
        next(rec.events())


def test_no_riser_topics(tmp_path):
    rec = Recording(write_drop(tmp_path / 'n.mcap', n=20, cells=()))
    with pytest.raises(RecordingError, match='no riser load topics'):
        next(rec.events())


def _first_chunk_offset(data: bytes) -> int:
    pos = 8
    while True:
        op, length = struct.unpack_from('<BQ', data, pos)
        if op == 6:
            return pos
        pos += 9 + length


def test_length_field_of_2_pow_62_keeps_memory_bounded(tmp_path, drop_file):
    data = bytearray(drop_file.read_bytes())
    offset = _first_chunk_offset(bytes(data))
    struct.pack_into('<Q', data, offset + 1, 2 ** 62)
    bad = tmp_path / 'huge.mcap'
    bad.write_bytes(bytes(data))
    tracemalloc.start()
    with pytest.raises(RecordingError, match='4611686018427387904') as err:
        list(Recording(bad).events())
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 20 * 2 ** 20
    assert '\n' not in str(err.value)


def test_uncompressed_size_of_2_pow_62_is_refused(tmp_path, drop_file):
    data = bytearray(drop_file.read_bytes())
    offset = _first_chunk_offset(bytes(data))
    struct.pack_into('<Q', data, offset + 9 + 16, 2 ** 62)   # chunk.uncompressed_size
    bad = tmp_path / 'huge2.mcap'
    bad.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match='corrupted chunk'):
        list(Recording(bad).events())


def test_undecodable_message_on_contract_topic(tmp_path):
    path = tmp_path / 'u.mcap'
    with RecordingWriter(path) as w:
        w.add_channel('/drop/riser_load/r0', RISER_LOAD_TYPE)
        w.write('/drop/riser_load/r0', T0, b'\x00\x01\x00\x00\x01')
    with pytest.raises(RecordingError, match='undecodable message on /drop/riser_load/r0'):
        list(Recording(path).events())


def test_negative_cell_reading_keeps_its_sign(tmp_path):
    path = tmp_path / 's.mcap'
    with RecordingWriter(path) as w:
        w.add_channel('/drop/riser_load/r0', RISER_LOAD_TYPE)
        w.write('/drop/riser_load/r0', T0, encode_stamped6(T0, '', (0, 0, -0.35, 0, 0, 0)))
        w.write('/drop/riser_load/r0', T0 + 1, encode_stamped6(T0 + 1, '', (0, 0, 0.35, 0, 0, 0)))
    assert [e.tension for e in Recording(path).events()] == [-0.35, 0.35]
