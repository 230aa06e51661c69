"""
rosbag2 bag directories.

A recording split over several .mcap files and rosbag2's sqlite3 storage (.db3), written by an
independent writer (rosbags), read as the single file they came from; rosbag2's ``rosbag2``
metadata record in the recordings the package writes.
"""
import csv
import json
import shutil
import subprocess
import sys

import pytest
import yaml
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

import ros_helpers
from conftest import BAGS, CONFIG, REPO
from decel_drag_ros.recording.bag import (ROSBAG2_RECORD, Recording, RecordingError,
                                          RecordingWriter, bag_files, is_bag_directory)
from decel_drag_ros.contract import AIRSPEED_TOPIC, AIRSPEED_TYPE

pytestmark = pytest.mark.integration

STORE = get_typestore(Stores.ROS2_JAZZY)
NAME = 'half_scale_c9'
SOURCE = BAGS / f'{NAME}.mcap'
PARAMS = CONFIG / f'{NAME}.yaml'
#: this test module's ROS domains (play, record)
PLAY_DOMAIN, RECORD_DOMAIN = 120, 121


def _stored(recording):
    """Every message as (topic, log time ns, CDR bytes), in the order read."""
    return [(m.topic, m.log_time_ns, bytes(m.data)) for m in recording.messages()]


def _rosbags_bag(out, messages, channels, storage):
    """Return a one-file rosbag2 bag written by rosbags at ``out`` (its metadata.yaml and file)."""
    with Writer(out, version=9, storage_plugin=storage) as writer:
        connections = {topic: writer.add_connection(topic, msgtype, typestore=STORE)
                       for topic, msgtype in sorted(channels.items())}
        for topic, log_ns, data in messages:
            writer.write(connections[topic], log_ns, data)
    return yaml.safe_load((out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']


def _split_bag(tmp, name, parts, channels):
    """
    Return a bag directory ``tmp/name`` with one .mcap file per message list in ``parts``.

    Its metadata.yaml lists them as ``ros2 bag record --max-bag-size`` leaves it: every file
    declares every topic.
    """
    bag = tmp / name
    bag.mkdir()
    information, counts, files = None, {}, []
    for k, messages in enumerate(parts):
        info = _rosbags_bag(tmp / f'{name}_part{k}', messages, channels, StoragePlugin.MCAP)
        shutil.move(tmp / f'{name}_part{k}' / f'{name}_part{k}.mcap', bag / f'{name}_{k}.mcap')
        for entry in info['topics_with_message_count']:
            counts[entry['topic_metadata']['name']] = \
                counts.get(entry['topic_metadata']['name'], 0) + entry['message_count']
        information = information or info
        files.append(dict(info['files'][0], path=f'{name}_{k}.mcap'))
    information['files'] = files
    information['relative_file_paths'] = [f'{name}_{k}.mcap' for k in range(len(parts))]
    information['message_count'] = sum(counts.values())
    for entry in information['topics_with_message_count']:
        entry['message_count'] = counts[entry['topic_metadata']['name']]
    (bag / 'metadata.yaml').write_text(
        yaml.safe_dump({'rosbag2_bagfile_information': information}))
    return bag


@pytest.fixture(scope='module')
def single():
    return Recording(SOURCE)


@pytest.fixture(scope='module')
def bags(tmp_path_factory, single):
    """{'split': 2-file .mcap bag directory, 'db3': sqlite3 bag directory} of ``SOURCE``."""
    tmp = tmp_path_factory.mktemp('bags')
    messages = _stored(single)
    half = len(messages) // 2
    split = _split_bag(tmp, 'split', [messages[:half], messages[half:]], single.channels)
    _rosbags_bag(tmp / 'db3', messages, single.channels, StoragePlugin.SQLITE3)
    return {'split': split, 'db3': tmp / 'db3'}


def _cli(*args, timeout=120):
    return subprocess.run([sys.executable, '-m', 'decel_drag_ros.commands.cli', *map(str, args)],
                          capture_output=True, text=True, timeout=timeout,
                          env=ros_helpers.env(), cwd=REPO)


# ----------------------------------------------------------------------------- reading

def test_split_directory_reads_as_the_single_file(bags, single):
    split = bags['split']
    assert bag_files(split) == ('mcap', [split / 'split_0.mcap', split / 'split_1.mcap'])
    rec = Recording(split)
    assert rec.path == split and is_bag_directory(split)
    assert rec.channels == single.channels
    assert rec.message_counts() == single.message_counts()
    assert sum(rec.message_counts().values()) == 9860
    assert _stored(rec) == _stored(single)
    assert list(rec.events()) == list(single.events())
    assert [m.topic for m in rec.messages(topics=[AIRSPEED_TOPIC])] == [AIRSPEED_TOPIC] * 210
    assert rec.riser_topics() == single.riser_topics()
    assert 'drop' not in rec.metadata and ROSBAG2_RECORD in rec.metadata
    assert rec.warnings == [] and rec.truncated is None
    with AnyReader([split], default_typestore=STORE) as reader:   # rosbags reads it alike
        assert {c.topic: c.msgcount for c in reader.connections} == rec.message_counts()


@pytest.mark.parametrize('form', ['directory', 'file'])
def test_sqlite3_bag_reads_as_the_single_file(bags, single, form):
    (db3,) = bags['db3'].glob('*.db3')
    rec = Recording(bags['db3'] if form == 'directory' else db3)
    assert rec.path == (bags['db3'] if form == 'directory' else db3)
    assert rec.channels == single.channels
    assert rec.message_counts() == single.message_counts()
    assert _stored(rec) == _stored(single)
    assert list(rec.events()) == list(single.events())
    assert {m.publish_time_ns - m.log_time_ns for m in rec.messages()} == {0}
    # no MCAP metadata records: the drop parameters come from a parameters file
    assert 'drop' not in rec.metadata and rec.truth() is None
    with pytest.raises(RecordingError, match='no "drop" metadata; give them as parameters'):
        rec.drop_parameters()
    assert rec.drop_parameters(yaml.safe_load(PARAMS.read_text())['/**']['ros__parameters']) \
        == single.drop_parameters()


def test_files_overlapping_in_log_time_are_merged(tmp_path, single):
    """Files holding different topics over the same time span come out in log-time order."""
    messages = _stored(single)
    bag = _split_bag(tmp_path, 'by_topic',
                     [[m for m in messages if m[0] == AIRSPEED_TOPIC],
                      [m for m in messages if m[0] != AIRSPEED_TOPIC]], single.channels)
    merged = _stored(Recording(bag))
    times = [t for _, t, _ in merged]
    assert times == sorted(times) and len(merged) == len(messages) == 9860
    assert sorted(merged) == sorted(messages)


def test_a_truncated_file_of_a_split_bag_is_read_up_to_the_damage(tmp_path, single):
    messages = _stored(single)
    half = len(messages) // 2
    bag = _split_bag(tmp_path, 'cut', [messages[:half], messages[half:]], single.channels)
    data = (bag / 'cut_1.mcap').read_bytes()
    (bag / 'cut_1.mcap').write_bytes(data[:len(data) // 2])
    rec = Recording(bag)
    read = _stored(rec)
    assert read[:half] == messages[:half] and half < len(read) < len(messages)
    assert sum(rec.message_counts().values()) == len(read)
    assert len(rec.warnings) == 1 and rec.warnings[0].startswith('cut_1.mcap: truncated: ')
    assert rec.truncated.endswith('(cut_1.mcap)')


def test_a_topic_whose_type_differs_between_files_is_an_error(tmp_path, single):
    messages = [m for m in _stored(single) if m[0] == AIRSPEED_TOPIC]
    retyped = dict(single.channels, **{AIRSPEED_TOPIC: 'geometry_msgs/msg/WrenchStamped'})
    first = _split_bag(tmp_path, 'typed', [messages[:10]], single.channels)
    second = _split_bag(tmp_path, 'retyped', [messages[10:]], retyped)
    shutil.move(second / 'retyped_0.mcap', first / 'typed_1.mcap')
    _metadata(first, relative_file_paths=['typed_0.mcap', 'typed_1.mcap'])
    with pytest.raises(RecordingError, match=r'typed: topic /drop/airspeed has type '
                       r'geometry_msgs/msg/TwistStamped in one file and '
                       r'geometry_msgs/msg/WrenchStamped in typed_1.mcap'):
        Recording(first)


# ----------------------------------------------------------------------------- commands

@pytest.fixture(scope='module')
def replays(bags):
    """``replay --params-file --json`` of the single file and each bag, run concurrently."""
    targets = {'single': SOURCE, **bags}
    procs = {key: subprocess.Popen(
        [sys.executable, '-m', 'decel_drag_ros.commands.cli', 'replay', str(path),
         '--params-file', str(PARAMS), '--json'],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ros_helpers.env(),
        cwd=REPO) for key, path in targets.items()}
    out = {}
    for key, proc in procs.items():
        stdout, stderr = proc.communicate(timeout=180)
        assert proc.returncode == 0, stderr
        out[key] = json.loads(stdout)
    return out


@pytest.mark.parametrize('kind', ['split', 'db3'])
def test_replay_of_a_bag_directory_equals_the_single_file(replays, kind):
    single, bag = replays['single'], replays[kind]
    for key in ('c_init', 'beta', 'v_i'):
        assert single[key] is not None and bag[key] == single[key], key
    assert bag['messages_in'] == single['messages_in'] == 8600
    assert bag == single


def test_report_takes_a_bag_directory_as_one_recording(tmp_path, single):
    """
    A bag directory split by the package's own writer is one row of the report.

    Each file carries the drop metadata; the row has the single file's values.
    """
    bag = tmp_path / 'written_split'
    bag.mkdir()
    messages = list(single.messages())
    half = len(messages) // 2
    names = []
    for k, part in enumerate((messages[:half], messages[half:])):
        names.append(f'written_split_{k}.mcap')
        with RecordingWriter(bag / names[-1], ros_distro='jazzy') as writer:
            for topic, msgtype in single.channels.items():
                writer.add_channel(topic, msgtype)
            for name, values in single.metadata.items():
                writer.add_metadata(name, values)
            for m in part:
                writer.write(m.topic, m.log_time_ns, bytes(m.data), m.publish_time_ns)
    (bag / 'metadata.yaml').write_text(yaml.safe_dump({'rosbag2_bagfile_information': {
        'version': 9, 'storage_identifier': 'mcap', 'relative_file_paths': names}}))
    out = tmp_path / 'report'
    proc = _cli('report', SOURCE, bag, '-o', out, '-q')
    assert proc.returncode == 0, proc.stderr
    with open(out / 'table3.csv', newline='', encoding='utf-8') as f:
        rows = {row['recording']: row for row in csv.DictReader(f)}
    assert set(rows) == {NAME, 'written_split'}
    first, second = rows[NAME], rows['written_split']
    assert first['status'] == second['status'] == 'ok'
    assert second['path'] == str(bag) and second['c_init'] and second['beta']
    for key in set(first) - {'recording', 'path', 'parachute'}:
        if not key.startswith('paper_'):   # the paper's row is found by the preset's name
            assert first[key] == second[key], key


@pytest.mark.system
@pytest.mark.parametrize('kind', ['split', 'db3'])
def test_play_publishes_every_message_of_a_bag_directory(bags, kind):
    proc = ros_helpers.run('decel-drag', 'play', bags[kind], '--rate', '5', '--topics',
                           AIRSPEED_TOPIC, '/drop/riser_load/r0', timeout=90,
                           domain=PLAY_DOMAIN + (kind == 'db3'))
    assert proc.returncode == 0, proc.stderr
    assert f'decel-drag play: {210 + 2098} messages published from {bags[kind].name}' \
        in proc.stderr


# ----------------------------------------------------------------------------- errors

def _metadata(bag, **information):
    bag.mkdir(exist_ok=True)
    (bag / 'metadata.yaml').write_text(yaml.safe_dump({'rosbag2_bagfile_information': {
        'version': 9, 'storage_identifier': 'mcap', 'relative_file_paths': ['a_0.mcap'],
        **information}}))
    return bag


@pytest.mark.parametrize('case, message', [
    ('empty', r'is a directory with 0 .mcap files and 0 .db3 files and no metadata.yaml: '
              r'give one recording file or a rosbag2 bag directory'),
    ('two_mcap', r'is a directory with 2 .mcap files and 0 .db3 files and no metadata.yaml'),
    ('missing_file', r'metadata.yaml: lists a_1.mcap, which is not in '),
    ('unknown_storage', r"metadata.yaml: storage_identifier 'rosbag1' is not read "
                        r'\(known: mcap, sqlite3\)'),
    ('not_rosbag2', r'metadata.yaml: not a rosbag2 bag metadata file'),
    ('not_sqlite', r'x.db3: not rosbag2 sqlite3 storage'),
])
def test_bad_bag_directories_are_one_line_errors(tmp_path, case, message):
    bag = tmp_path / case
    bag.mkdir()
    if case == 'two_mcap':
        for k in range(2):
            shutil.copy(SOURCE, bag / f'{k}.mcap')
    elif case == 'missing_file':
        shutil.copy(SOURCE, bag / 'a_0.mcap')
        _metadata(bag, relative_file_paths=['a_0.mcap', 'a_1.mcap'])
    elif case == 'unknown_storage':
        _metadata(bag, storage_identifier='rosbag1')
    elif case == 'not_rosbag2':
        (bag / 'metadata.yaml').write_text('something: else\n')
    elif case == 'not_sqlite':
        (bag / 'x.db3').write_bytes(b'not a database' * 100)
    with pytest.raises(RecordingError, match=message):
        Recording(bag)
    proc = _cli('replay', bag, '--params-file', PARAMS, timeout=60)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert lines[0].startswith('decel-drag replay: error: ') and 'Traceback' not in proc.stderr


# ----------------------------------------------------------------------------- writing

def test_written_recordings_carry_the_rosbag2_record(tmp_path, single):
    path = tmp_path / 'written.mcap'
    airspeed = list(single.messages(topics=[AIRSPEED_TOPIC]))
    with RecordingWriter(path, ros_distro='jazzy') as writer:
        writer.add_channel(AIRSPEED_TOPIC, AIRSPEED_TYPE)
        writer.add_channel('/drop/riser_load/r0', 'geometry_msgs/msg/WrenchStamped',
                           reliability='best_effort')
        for m in airspeed:
            writer.write(m.topic, m.log_time_ns, bytes(m.data))
    rec = Recording(path)
    assert set(rec.metadata[ROSBAG2_RECORD]) == {'serialized_metadata'}
    info = yaml.safe_load(rec.metadata[ROSBAG2_RECORD]['serialized_metadata'])
    first, last = airspeed[0].log_time_ns, airspeed[-1].log_time_ns
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == 'jazzy' and info['relative_file_paths'] == ['written.mcap']
    assert info['message_count'] == 210
    assert info['starting_time'] == {'nanoseconds_since_epoch': first}
    assert info['duration'] == {'nanoseconds': last - first}
    assert info['files'] == [{'path': 'written.mcap', 'duration': {'nanoseconds': last - first},
                              'starting_time': {'nanoseconds_since_epoch': first},
                              'message_count': 210}]
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert topics[AIRSPEED_TOPIC]['message_count'] == 210
    assert topics['/drop/riser_load/r0']['message_count'] == 0
    qos = topics['/drop/riser_load/r0']['topic_metadata']['offered_qos_profiles']
    assert qos[0]['reliability'] == 'best_effort' and qos[0]['history'] == 'unknown'
    assert topics[AIRSPEED_TOPIC]['topic_metadata']['type_description_hash'].startswith(
        'RIHS01_')
    with AnyReader([path], default_typestore=STORE) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == {
            AIRSPEED_TOPIC: 210, '/drop/riser_load/r0': 0}
        assert len(list(reader.messages())) == 210
    # without a distribution: no record (the bundled bags' bytes stay as committed)
    with RecordingWriter(tmp_path / 'plain.mcap') as writer:
        writer.add_channel(AIRSPEED_TOPIC, AIRSPEED_TYPE)
    assert ROSBAG2_RECORD not in Recording(tmp_path / 'plain.mcap').metadata


@pytest.mark.system
def test_record_writes_the_rosbag2_record(tmp_path):
    out = tmp_path / 'recorded.mcap'
    proc = ros_helpers.run('decel-drag', 'record', '-o', out, '--duration', '1', timeout=60,
                           domain=RECORD_DOMAIN)
    assert proc.returncode == 0, proc.stderr
    info = yaml.safe_load(Recording(out).metadata[ROSBAG2_RECORD]['serialized_metadata'])
    assert info['ros_distro'] == 'jazzy' and info['message_count'] == 0
    assert info['relative_file_paths'] == ['recorded.mcap']
