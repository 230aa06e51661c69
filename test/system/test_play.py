"""
``decel-drag play``.

Raw messages of their recorded types, paced by log time, ``/clock`` at each message's log time;
one-line errors for bad input and damaged recordings.
"""
import threading
import time

import pytest

import ros_helpers
from decel_drag_ros.recording.bag import Recording
from synthetic_drop import write_recording

pytestmark = pytest.mark.system


class RawCounter:
    """Raw subscriptions (own context) to /clock and the recording's topics."""

    def __init__(self, recording, domain):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from decel_drag_ros.ros.play import message_class
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node('decel_drag_test_counter', context=self.context)
        qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
        self.received = {}
        topics = {'/clock': Clock, **{t: message_class(m) for t, m in recording.channels.items()}}
        for topic, msgtype in topics.items():
            self.received[topic] = []
            self.node.create_subscription(
                msgtype, topic, self.received[topic].append, qos, raw=True)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        try:
            self.executor.spin()
        except Exception:
            pass

    def close(self):
        import rclpy
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def clock_ns(raw):
    sec = int.from_bytes(raw[4:8], 'little', signed=True)
    return sec * 1_000_000_000 + int.from_bytes(raw[8:12], 'little')


@pytest.fixture(scope='module')
def domain():
    """Return a domain no other run is using (the counts must be ours alone)."""
    return ros_helpers.quiet_domain()


@pytest.fixture(scope='module')
def short_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('play') / 'short.mcap'
    write_recording(path, duration=1.0)
    return path


def play_and_count(bag, domain, *args, settle=3.0):
    recording = Recording(bag)
    counter = RawCounter(recording, domain)
    try:
        started = time.monotonic()
        result = ros_helpers.run('decel-drag', 'play', bag, *args, timeout=60, domain=domain)
        elapsed = time.monotonic() - started
        deadline = time.monotonic() + settle
        expected = sum(1 for _ in recording.messages())
        while time.monotonic() < deadline and sum(
                len(v) for k, v in counter.received.items() if k != '/clock') < expected:
            time.sleep(0.05)
        time.sleep(0.2)
        received = {k: list(v) for k, v in counter.received.items()}
    finally:
        counter.close()
    return result, received, elapsed


def test_play_publishes_every_message_raw_with_the_clock(short_bag, domain):
    result, received, _ = play_and_count(short_bag, domain, '--clock')
    assert result.returncode == 0, result.stderr
    recording = Recording(short_bag)
    expected = {}
    for message in recording.messages():
        expected.setdefault(message.topic, []).append(bytes(message.data))
    for topic, messages in expected.items():
        assert received[topic] == messages, topic   # byte-identical, in order
    log_times = [m.log_time_ns for m in recording.messages()]
    clocks = [clock_ns(raw) for raw in received['/clock']]
    assert len(clocks) == len(log_times)           # one /clock per message
    assert sorted(clocks) == sorted(log_times)


def test_topics_start_offset_and_rate(short_bag, domain):
    result, received, elapsed = play_and_count(
        short_bag, domain, '--topics', '/drop/airspeed', '--start-offset', '0.5', '--rate', '2')
    assert result.returncode == 0, result.stderr
    recording = Recording(short_bag)
    times = [m.log_time_ns for m in recording.messages(['/drop/airspeed'])]
    kept = [t for t in times if t >= times[0] + 500_000_000]
    assert len(received['/drop/airspeed']) == len(kept)
    assert not received['/clock'] and not received['/drop/riser_load/r0']
    # paced: the remaining ~0.5 s of log time at rate 2 cannot take less than ~0.25 s
    assert elapsed >= (kept[-1] - kept[0]) * 1e-9 / 2


def test_loop_replays_with_the_clock_jumping_back(short_bag, domain):
    recording = Recording(short_bag)
    counter = RawCounter(recording, domain)
    try:
        process = ros_helpers.start('decel-drag', 'play', short_bag, '--clock', '--loop',
                                    '--topics', '/drop/airspeed', '--rate', '4', domain=domain)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and len(counter.received['/drop/airspeed']) < 150:
            time.sleep(0.1)
        status, _, err = ros_helpers.stop(process)
        clocks = [clock_ns(raw) for raw in counter.received['/clock']]
    finally:
        counter.close()
    assert 'Traceback' not in err
    assert any(b < a for a, b in zip(clocks, clocks[1:])), 'the clock never went back'


@pytest.mark.parametrize('args, fragment', [
    (['--rate', '0'], '--rate must be a finite number > 0 (got 0.0)'),
    (['--rate', '-2'], '--rate must be a finite number > 0 (got -2.0)'),
    (['--rate', 'nan'], '--rate must be a finite number > 0 (got nan)'),
    (['--rate', 'inf'], '--rate must be a finite number > 0 (got inf)'),
    (['--start-offset', 'inf'], '--start-offset must be a finite number >= 0 s (got inf)'),
    (['--start-offset', 'nan'], '--start-offset must be a finite number >= 0 s (got nan)'),
    (['--start-offset', '-1'], '--start-offset must be a finite number >= 0 s (got -1.0)'),
    (['--start-offset', '1e300'], '--start-offset 1e+300 s is beyond the end of the recording'),
    (['--start-offset', '5'], '--start-offset 5 s is beyond the end of the recording'),
    (['--topics', '/nope'], 'topic(s) not in the recording: /nope'),
])
def test_bad_arguments(short_bag, args, fragment):
    result = ros_helpers.run('decel-drag', 'play', short_bag, *args, timeout=30)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('decel-drag play: error: '), result.stderr
    assert fragment in lines[0]


def test_damaged_recording_is_refused_before_publishing(short_bag, tmp_path):
    from synthetic_drop import chunk_spans
    data = bytearray(short_bag.read_bytes())
    start, end = chunk_spans(short_bag)[1]
    data[(start + end) // 2:(start + end) // 2 + 64] = bytes(64)
    path = tmp_path / 'corrupt.mcap'
    path.write_bytes(bytes(data))
    started = time.monotonic()
    result = ros_helpers.run('decel-drag', 'play', path, timeout=30)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert (len(lines) == 1 and lines[0].startswith('decel-drag play: error: ')
            and 'corrupt' in lines[0])
    assert time.monotonic() - started < 8   # no wait for subscribers
