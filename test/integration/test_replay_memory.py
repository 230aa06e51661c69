"""
Replay memory stays bounded for any chunk layout.

Chunks overlapping in log time are merged holding only the chunks that overlap the current time
(target: <= 200 MB peak RSS for a 10-minute recording).
"""
import subprocess
import sys

import pytest

import ros_helpers
from decel_drag_ros.recording.bag import Recording, RecordingWriter
from decel_drag_ros.bench.bench_publisher import load_input_stream
from decel_drag_ros.recording.cdr import encode_stamped6
from synthetic_drop import DROP, chunk_spans, write_recording

pytestmark = pytest.mark.integration

#: the requirement: peak RSS of a replay of a 10-minute recording with overlapping chunks, MB
TEN_MINUTE_LIMIT_MB = 200.0
#: log-time lag of the airspeed messages behind the loads written beside them: every chunk
#: reaches that far into the next one's log time
AIRSPEED_LAG_NS = 300_000_000


def write_overlapping(path, seconds, source):
    """
    ``seconds`` of the drop in ``source`` looped.

    (stamps continuing), the airspeed logged :data:`AIRSPEED_LAG_NS` late beside the loads: each 64
    KiB chunk overlaps the next in log time (as from a recorder receiving one topic late).
    """
    stream = load_input_stream(source)
    names = [topic for topic, _ in stream.topics]
    airspeed = names.index('/drop/airspeed')
    copies = int(seconds * 1e9 // stream.period_ns) + 1
    with RecordingWriter(path, chunk_size=1 << 16) as writer:
        for topic, msgtype in stream.topics:
            writer.add_channel(topic, msgtype)
        writer.add_metadata('drop', DROP.to_metadata())
        for j in range(copies):
            shift = j * stream.period_ns
            for index, offset_ns, stamp_ns, frame_id, values in stream.entries:
                lag = AIRSPEED_LAG_NS if index == airspeed else 0
                writer.write(names[index], stream.log_start_ns + offset_ns + shift + lag,
                             encode_stamped6(stamp_ns + shift, frame_id, values))
    return copies * stream.period_ns * 1e-9


@pytest.fixture(scope='module')
def source(tmp_path_factory):
    path = tmp_path_factory.mktemp('memory') / 'drop.mcap'
    write_recording(path)
    return path


#: ``decel-drag ARGS`` (the console script's ``cli.main``) in a fresh interpreter that writes its
#: own peak RSS (``VmHWM``) at exit: the child's ``ru_maxrss`` would include the high-water mark
#: of the test process it was forked from
_MEASURED = """
import atexit, sys
def report(path=sys.argv[1]):
    with open('/proc/self/status') as status, open(path, 'w') as out:
        out.write(next(line for line in status if line.startswith('VmHWM:')).split()[1])
atexit.register(report)
from decel_drag_ros.commands.cli import main
sys.exit(main(sys.argv[2:]))
"""


def peak_rss_mb(tmp_path, *args):
    """Peak RSS (MB) and exit status of ``decel-drag ARGS`` run as a child process."""
    report = tmp_path / 'vmhwm.txt'
    result = subprocess.run([sys.executable, '-c', _MEASURED, str(report)]
                            + [str(a) for a in args], env=ros_helpers.env(), capture_output=True,
                            text=True, timeout=300)
    return int(report.read_text()) / 1024.0, result.returncode


def test_overlapping_chunks_keep_replay_memory_bounded(source, tmp_path):
    short, long = tmp_path / 'short.mcap', tmp_path / 'long.mcap'
    short_s = write_overlapping(short, 30.0, source)
    long_s = write_overlapping(long, 150.0, source)
    for path in (short, long):
        chunks = Recording(path)._chunks
        assert sum(b.start_ns < a.end_ns for a, b in zip(chunks, chunks[1:])) > len(chunks) // 2
    rss_short, status = peak_rss_mb(tmp_path, 'replay', short, '--json')
    assert status == 0
    rss_long, status = peak_rss_mb(tmp_path, 'replay', long, '--json')
    assert status == 0
    per_minute = max(rss_long - rss_short, 0.0) / ((long_s - short_s) / 60.0)
    ten_minutes = rss_long + per_minute * (10.0 - long_s / 60.0)
    # (a merge of the whole file grew ~57 MB per recorded minute: ~650 MB at 10 minutes)
    assert per_minute <= 5.0, (rss_short, rss_long, per_minute)
    assert ten_minutes <= TEN_MINUTE_LIMIT_MB, (rss_short, rss_long, ten_minutes)


def _reference(path):
    """(log time, topic, data) of every message in log-time order, by the ``mcap`` library."""
    from mcap.reader import make_reader
    with open(path, 'rb') as f:
        return [(m.log_time, c.topic, bytes(m.data))
                for _, c, m in make_reader(f).iter_messages(log_time_order=True)]


def test_overlapping_chunks_are_read_in_log_time_order(source, tmp_path):
    path = tmp_path / 'overlapping.mcap'
    write_overlapping(path, 12.0, source)
    messages = [(m.log_time_ns, m.topic, bytes(m.data)) for m in Recording(path).messages()]
    reference = _reference(path)
    assert [m[0] for m in messages] == [m[0] for m in reference]
    assert sorted(messages) == sorted(reference)
    # a chosen topic alone, too
    airspeed = [m.log_time_ns for m in Recording(path).messages(['/drop/airspeed'])]
    assert airspeed == [m[0] for m in reference if m[1] == '/drop/airspeed']


def test_a_truncated_file_with_overlapping_chunks_is_read_up_to_the_damage(source, tmp_path):
    path = tmp_path / 'overlapping.mcap'
    write_overlapping(path, 12.0, source)
    spans = chunk_spans(path)
    start, end = spans[len(spans) // 2]
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(path.read_bytes()[:(start + end) // 2])
    recording = Recording(cut)
    assert recording.truncated
    times = [m.log_time_ns for m in recording.messages()]
    assert times == sorted(times)
    assert 0 < len(times) < len(_reference(path))
    assert len(times) == sum(recording.message_counts().values())


def test_out_of_order_chunks_without_a_chunk_index_are_merged(tmp_path):
    """A summary without chunk indexes: the chunks' spans come from their own headers."""
    from mcap.writer import CompressionType, IndexType, Writer
    path = tmp_path / 'no_index.mcap'
    with open(path, 'wb') as f:
        writer = Writer(f, chunk_size=1 << 10, compression=CompressionType.NONE,
                        index_types=IndexType.NONE)
        writer.start(profile='ros2', library='test')
        schema = writer.register_schema('geometry_msgs/msg/TwistStamped', 'ros2msg', b'')
        channel = writer.register_channel('/drop/airspeed', 'cdr', schema)
        stamps = [t for block in range(10) for t in range(block * 10 + 9, block * 10 - 1, -1)]
        stamps = stamps[50:] + stamps[:50]   # the later half of the recording written first
        for t in stamps:
            writer.add_message(channel, t * 1_000_000,
                               encode_stamped6(t * 1_000_000, '', (1,) * 6), t * 1_000_000)
        writer.finish()
    recording = Recording(path)
    assert len(recording._chunks) > 2
    times = [m.log_time_ns for m in recording.messages()]
    assert times == sorted(times) and len(times) == 100
