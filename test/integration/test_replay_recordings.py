"""
``decel-drag replay`` on careless recordings.

Undecodable payloads, duplicated messages, and a truncated file that lost its ``drop`` metadata.
"""
import json

import pytest

import ros_helpers
from decel_drag_ros.recording.bag import Recording, RecordingWriter
from decel_drag_ros.recording.cdr import CDR_LE_HEADER
from decel_drag_ros.commands.replay import replay_recording
from decel_drag_ros.ros.ros_messages import DRAG_TOPIC
from decel_drag_ros.recording.cdr import decode_stamped6
from synthetic_drop import DROP, write_params_file, write_recording

pytestmark = pytest.mark.integration

AIRSPEED = '/drop/airspeed'


@pytest.fixture(scope='module')
def synthetic(tmp_path_factory):
    path = tmp_path_factory.mktemp('recordings') / 'synthetic.mcap'
    write_recording(path)
    return path


def rewrite(source, target, transform, metadata_last=False, chunk_size=1 << 16):
    """
    Copy ``source`` to ``target`` with each message replaced by ``transform(message)``.

    (a list of (log_ns, data)); the ``drop`` metadata first, or last with ``metadata_last``.
    """
    recording = Recording(source)
    with RecordingWriter(target, chunk_size=chunk_size) as writer:
        for topic, msgtype in sorted(recording.channels.items()):
            writer.add_channel(topic, msgtype)
        if not metadata_last:
            writer.add_metadata('drop', recording.metadata['drop'])
        for message in recording.messages():
            for log_ns, data in transform(message):
                writer.write(message.topic, log_ns, bytes(data))
        if metadata_last:
            writer.add_metadata('drop', recording.metadata['drop'])
    return target


def _garbled(message):
    """Airspeed payloads cut to their CDR header and stamp (no vector): undecodable."""
    data = bytes(message.data)
    return [(message.log_time_ns, data[:12] if message.topic == AIRSPEED else data)]


def test_every_airspeed_payload_undecodable_is_one_line_and_a_non_zero_exit(synthetic, tmp_path):
    bag = rewrite(synthetic, tmp_path / 'garbled.mcap', _garbled)
    airspeed = Recording(bag).message_counts()[AIRSPEED]
    result = ros_helpers.run('decel-drag', 'replay', bag, '--json', timeout=60)
    assert result.returncode != 0, result.stdout
    assert 'Traceback' not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert AIRSPEED in lines[0] and f'{airspeed} of {airspeed}' in lines[0], lines[0]
    assert 'undecodable' in lines[0]


def test_some_undecodable_payloads_are_a_warning_naming_the_topic_and_count(synthetic, tmp_path):
    state = {'n': 0}

    def every_tenth_riser_garbled(message):
        data = bytes(message.data)
        if message.topic == '/drop/riser_load/r1':
            state['n'] += 1
            if state['n'] % 10 == 0:
                data = CDR_LE_HEADER + b'\x01'
        return [(message.log_time_ns, data)]

    bag = rewrite(synthetic, tmp_path / 'some.mcap', every_tenth_riser_garbled)
    bad, total = state['n'] // 10, state['n']
    result = ros_helpers.run('decel-drag', 'replay', bag, '--json', timeout=60)
    assert result.returncode == 0, result.stderr
    warnings = [line for line in result.stderr.splitlines() if 'undecodable' in line]
    assert len(warnings) == 1, result.stderr
    assert '/drop/riser_load/r1' in warnings[0] and f'{bad} of {total}' in warnings[0]
    assert json.loads(result.stdout)['messages_in'] == sum(
        Recording(bag).message_counts().values())


def _drag_stamps(result_path):
    return [decode_stamped6(m.data)[0] for m in Recording(result_path).messages([DRAG_TOPIC])]


def test_a_duplicated_airspeed_message_makes_one_drag_output(synthetic, tmp_path):
    def airspeed_twice(message):
        copies = 2 if message.topic == AIRSPEED else 1
        return [(message.log_time_ns, message.data)] * copies

    bag = rewrite(synthetic, tmp_path / 'twice.mcap', airspeed_twice)
    counts = Recording(bag).message_counts()
    assert counts[AIRSPEED] == 2 * Recording(synthetic).message_counts()[AIRSPEED]
    replay_recording(synthetic, output=tmp_path / 'once_out.mcap')
    replay_recording(bag, output=tmp_path / 'twice_out.mcap')
    once = _drag_stamps(tmp_path / 'once_out.mcap')
    twice = _drag_stamps(tmp_path / 'twice_out.mcap')
    assert len(once) > 100
    assert len(twice) == len(set(twice)), 'a drag output published twice for one airspeed stamp'
    assert abs(len(twice) - len(once)) <= 2


def test_a_truncated_file_that_lost_its_drop_metadata_says_it_is_truncated(synthetic, tmp_path):
    # metadata written after the messages (as rosbag2 writes its own at the end), then cut off
    full = rewrite(synthetic, tmp_path / 'meta_last.mcap', lambda m: [(m.log_time_ns, m.data)],
                   metadata_last=True)
    data = full.read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:int(len(data) * 0.6)])
    assert 'drop' not in Recording(cut).metadata
    result = ros_helpers.run('decel-drag', 'replay', cut, '--json', timeout=60)
    assert result.returncode != 0 and 'Traceback' not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert 'truncated' in lines[0] and 'drop' in lines[0] and '--params-file' in lines[0], lines[0]
    # with the parameters given it is replayed up to the damage, with the truncation warning
    params = write_params_file(tmp_path / 'drop.yaml', DROP)
    result = ros_helpers.run('decel-drag', 'replay', cut, '--json',
                             '--params-file', params, timeout=60)
    assert result.returncode == 0, result.stderr
    assert any('truncated' in line for line in result.stderr.splitlines())
