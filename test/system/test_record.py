"""
``decel-drag record`` over real DDS.

A drop played with ``decel-drag play`` and recorded live reads back, with the project's reader and
with rosbags, as the played contract topics byte for byte; the node's outputs are recorded when
present; SIGINT, SIGTERM and ``--duration`` each close the file cleanly with exit status 0.
"""
import math
import signal
import subprocess
import threading
import time

import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

import ros_helpers
from conftest import BAGS, CONFIG
from decel_drag_ros.commands import cli
from decel_drag_ros.recording.bag import Recording
from decel_drag_ros.contract import AIRSPEED_TOPIC, RISER_LOAD_PREFIX
from decel_drag_ros.ros.parameters import load_params_file

pytestmark = pytest.mark.system

STORE = get_typestore(Stores.ROS2_JAZZY)
DROP = 'half_scale_c9'          # 4.2 s, 8600 contract messages
RATE = 2.0                      # played twice as fast: 4100 messages/s
PICKED = ('/drop/riser_load/r0', '/drop/riser_load/r1')
NODE_OUTPUTS = {'/decel_drag/drag': 'geometry_msgs/msg/WrenchStamped',
                '/decel_drag/forecast': 'std_msgs/msg/Float64MultiArray',
                '/decel_drag/trajectory': 'nav_msgs/msg/Path',
                '/decel_drag/forecast_points': 'trajectory_msgs/msg/JointTrajectory',
                '/decel_drag/forecast_samples': 'sensor_msgs/msg/JointState',
                '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
                '/decel_drag/estimate': 'std_msgs/msg/Float64MultiArray',
                '/decel_drag/opening': 'std_msgs/msg/Float64MultiArray'}


class Recorder:
    """``decel-drag record ARGS`` as a process whose stderr is collected as it comes."""

    def __init__(self, *args):
        self.process = ros_helpers.start('decel-drag', 'record', *args)
        self.lines = []
        self._reader = threading.Thread(target=lambda: self.lines.extend(self.process.stderr),
                                        daemon=True)
        self._reader.start()

    def wait_for(self, *texts, timeout=20.0) -> bool:
        """Wait until every one of ``texts`` appeared in the stderr lines."""
        deadline = time.monotonic() + timeout
        while not all(any(t in line for line in list(self.lines)) for t in texts):
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.05)
        return True

    def signal(self, sig=signal.SIGINT) -> None:
        """Send ``sig`` once (a second Ctrl-C would cut the draining short)."""
        if self.process.poll() is None:
            self.process.send_signal(sig)

    def finish(self, timeout=30.0):
        """Wait for the end (killing it after ``timeout`` s); returns (returncode, stderr)."""
        try:
            self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self._reader.join(timeout=5.0)
        self.process.stdout.close()
        return self.process.returncode, ''.join(self.lines)


def decoded(path, topics):
    """{topic: [(stamp, x, y, z)]} of the contract topics, decoded by rosbags (AnyReader)."""
    values = {t: [] for t in topics}
    with AnyReader([path], default_typestore=STORE) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        qos = {c.topic: [q.reliability.name for q in c.ext.offered_qos_profiles]
               for c in reader.connections}
        connections = [c for c in reader.connections if c.topic in values]
        for conn, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, conn.msgtype)
            v = msg.twist.linear if conn.topic == AIRSPEED_TOPIC else msg.wrench.force
            stamp = msg.header.stamp
            values[conn.topic].append((stamp.sec, stamp.nanosec, v.x, v.y, v.z))
    return values, counts, qos


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """
    Run two recorders while ``decel-drag play`` plays the drop's contract topics.

    One records the default topics with --drop-params, the other --topics of two cells. The
    player starts once each of its publishers has a subscriber, so the ``--topics`` recorder
    must be subscribed before the default one (which subscribes to every cell) starts.
    """
    tmp = tmp_path_factory.mktemp('record')
    bag, params = BAGS / f'{DROP}.mcap', CONFIG / f'{DROP}.yaml'
    played = Recording(bag)
    contract = [AIRSPEED_TOPIC, *played.riser_topics()]
    out, picked = tmp / 'default.mcap', tmp / 'picked.mcap'
    wall = [time.time_ns()]
    chosen = Recorder('-o', picked, '--topics', *PICKED)
    default = None
    play = ros_helpers.start('decel-drag', 'play', bag, '--rate', RATE, '--topics', *contract)
    try:
        assert chosen.wait_for(*(f'recording {t}' for t in PICKED)), chosen.lines
        default = Recorder('-o', out, '--drop-params', params)
        _, play_err = play.communicate(timeout=60)
        assert play.returncode == 0, play_err
    finally:
        if play.poll() is None:
            play.kill()
            play.communicate()
        wall.append(time.time_ns())
        for recorder in (default, chosen):
            if recorder is not None:
                recorder.signal(signal.SIGINT)
        chosen_status = chosen.finish()
        default_status = default.finish() if default is not None else None
    return dict(bag=bag, params=params, played=played, contract=contract, out=out, picked=picked,
                wall=wall, default=default_status, chosen=chosen_status)


def test_recorders_exit_0_on_sigint_and_report_their_counts(recorded):
    for returncode, err in (recorded['default'], recorded['chosen']):
        assert returncode == 0, err
        assert 'Traceback' not in err
    counts = recorded['played'].message_counts()
    total = sum(counts[t] for t in recorded['contract'])
    assert f'{total} messages on {len(recorded["contract"])} topics' in recorded['default'][1]


def test_recording_holds_exactly_the_played_contract_topics(recorded):
    played, new = recorded['played'], Recording(recorded['out'])
    assert new.warnings == []
    assert new.channels == {t: played.channels[t] for t in recorded['contract']}
    expected_counts = {t: played.message_counts()[t] for t in recorded['contract']}
    assert new.message_counts() == expected_counts
    assert sum(expected_counts.values()) == 8600
    for topic in recorded['contract']:    # the CDR bytes as played, in order
        assert [bytes(m.data) for m in new.messages([topic])] == \
            [bytes(m.data) for m in played.messages([topic])]
    assert sorted(new.events()) == sorted(played.events())
    new.check_contract()


def test_drop_metadata_comes_from_the_params_file(recorded):
    new = Recording(recorded['out'])
    params = load_params_file(recorded['params'])
    drop = new.metadata['drop']
    assert set(drop) == {'payload_mass', 'canopy_area', 'canopy_diameter', 'chute_air_volume',
                         'cd_steady', 'air_density'}
    assert {k: float(v) for k, v in drop.items()} == {k: float(params[k]) for k in drop}
    assert new.drop_parameters() == recorded['played'].drop_parameters()
    assert 'truth' not in new.metadata


def test_log_time_is_receive_time_and_publish_time_the_source_stamp(recorded):
    start, end = recorded['wall']
    messages = list(Recording(recorded['out']).messages())
    for m in messages:
        assert start < m.publish_time_ns <= m.log_time_ns < end
    # loopback delivers in milliseconds (a loaded CI machine may hold single messages back)
    latency = sorted(m.log_time_ns - m.publish_time_ns for m in messages)
    assert latency[len(latency) // 2] < 0.5e9
    # the recording spans (at least: a loaded machine may play slower) the drop's 4.19 s of log
    # time played at RATE
    span = (messages[-1].log_time_ns - messages[0].log_time_ns) * 1e-9
    played = [m.log_time_ns for m in recorded['played'].messages(recorded['contract'])]
    assert span > (played[-1] - played[0]) * 1e-9 / RATE - 0.1


def test_rosbags_reads_the_recording_as_the_played_bag(recorded):
    contract = recorded['contract']
    theirs, counts, qos = decoded(recorded['out'], contract)
    original, original_counts, _ = decoded(recorded['bag'], contract)
    assert counts == {t: original_counts[t] for t in contract}
    assert theirs == original
    assert all(math.isfinite(x) for rows in theirs.values() for row in rows for x in row[2:])
    assert qos == {t: ['RELIABLE'] for t in contract}


def test_topics_option_records_exactly_those(recorded):
    picked, played = Recording(recorded['picked']), recorded['played']
    assert picked.channels == {t: 'geometry_msgs/msg/WrenchStamped' for t in PICKED}
    assert picked.message_counts() == {t: played.message_counts()[t] for t in PICKED}
    assert list(picked.metadata) == ['rosbag2']   # no drop metadata without --drop-params
    for topic in PICKED:
        assert [bytes(m.data) for m in picked.messages([topic])] == \
            [bytes(m.data) for m in played.messages([topic])]


def test_records_the_nodes_outputs_and_stops_on_sigterm(tmp_path):
    """A node without inputs publishes /diagnostics every 0.5 s; its three other outputs exist."""
    out = tmp_path / 'outputs.mcap'
    listener = ros_helpers.Listener()
    recorder = Recorder('-o', out)
    node = ros_helpers.start('decel-drag-node', '--ros-args', '--params-file',
                             CONFIG / f'{DROP}.yaml')
    try:
        assert recorder.wait_for(*(f'recording {t}' for t in NODE_OUTPUTS)), recorder.lines
        seen = len(listener.messages['diagnostics'])
        assert listener.wait_for(lambda: len(listener.messages['diagnostics']) >= seen + 2, 20.0)
    finally:
        recorder.signal(signal.SIGTERM)
        returncode, err = recorder.finish()
        ros_helpers.stop(node)
        listener.close()
    assert returncode == 0, err
    rec = Recording(out)
    assert rec.channels == NODE_OUTPUTS
    assert rec.message_counts()['/diagnostics'] >= 1
    with AnyReader([out], default_typestore=STORE) as reader:
        (conn,) = [c for c in reader.connections if c.topic == '/diagnostics']
        names = {s.name for _, _, raw in reader.messages(connections=[conn])
                 for s in reader.deserialize(raw, conn.msgtype).status}
    assert 'decel_drag: inputs' in names


def test_skips_wrong_types_and_follows_best_effort_publishers(tmp_path):
    """
    A contract topic of the wrong type is skipped with a warning.

    A best-effort publisher is recorded through a best-effort subscription; a topic outside the
    defaults is not recorded.
    """
    import rclpy
    from geometry_msgs.msg import TwistStamped, WrenchStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    out = tmp_path / 'qos.mcap'
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('decel_drag_test_publisher', context=context)
    wrong = node.create_publisher(WrenchStamped, AIRSPEED_TOPIC, 10)
    best_effort = node.create_publisher(
        WrenchStamped, f'{RISER_LOAD_PREFIX}r9',
        QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    unrelated = node.create_publisher(TwistStamped, '/cmd_vel_stamped', 10)
    recorder = Recorder('-o', out)

    def publish(k):
        msg = WrenchStamped()
        msg.wrench.force.z = 100.0 + k
        wrong.publish(msg)
        best_effort.publish(msg)
        unrelated.publish(TwistStamped())
        time.sleep(0.01)
    try:
        sent, deadline = 0, time.monotonic() + 20.0
        while not recorder.wait_for(f'recording {RISER_LOAD_PREFIX}r9', timeout=0.0) \
                and time.monotonic() < deadline:
            publish(sent)
            sent += 1
        subscribed = sent
        for k in range(100):
            publish(subscribed + k)
        time.sleep(0.3)
    finally:
        recorder.signal(signal.SIGINT)
        returncode, err = recorder.finish()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    assert returncode == 0, err
    assert ('not recording /drop/airspeed: it has type geometry_msgs/msg/WrenchStamped, the '
            "recording contract's is geometry_msgs/msg/TwistStamped") in err
    rec = Recording(out)
    assert rec.channels == {f'{RISER_LOAD_PREFIX}r9': 'geometry_msgs/msg/WrenchStamped'}
    loads = [e.tension for e in rec.events()]
    # everything published after the subscription (loopback: best effort loses nothing here),
    # in order
    assert loads == sorted(loads) and len(loads) >= 100
    assert loads[-100:] == [100.0 + subscribed + k for k in range(100)]
    with AnyReader([out], default_typestore=STORE) as reader:
        (conn,) = reader.connections
        assert [q.reliability.name for q in conn.ext.offered_qos_profiles] == ['BEST_EFFORT']


def test_duration_ends_the_recording(tmp_path):
    out = tmp_path / 'short.mcap'
    started = time.monotonic()
    done = ros_helpers.run('decel-drag', 'record', '-o', out, '--duration', 1.0, '--drop-params',
                           CONFIG / f'{DROP}.yaml', timeout=30)
    assert done.returncode == 0, done.stderr
    assert 1.0 < time.monotonic() - started < 15.0
    rec = Recording(out)
    assert rec.channels == {} and rec.warnings == []
    assert rec.drop_parameters() == Recording(BAGS / f'{DROP}.mcap').drop_parameters()


@pytest.mark.parametrize('args, text', [
    (['--duration', '0'], '--duration must be > 0 s'),
    (['--topics', 'drop/airspeed'], "topic name must be absolute"),
    (['--drop-params', str(CONFIG / 'missing.yaml')], 'cannot read parameters file'),
])
def test_bad_arguments_are_one_line_errors(tmp_path, capsys, args, text):
    status = cli.main(['record', '-o', str(tmp_path / 'x.mcap'), *args])
    err = capsys.readouterr().err
    assert status == 2 and text in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / 'x.mcap').exists()


def test_non_physical_drop_params_and_missing_directory_are_refused(tmp_path, capsys):
    params = tmp_path / 'bad.yaml'
    params.write_text(CONFIG.joinpath(f'{DROP}.yaml').read_text().replace(
        'payload_mass: 45.359237', 'payload_mass: -1.0'))
    assert cli.main(['record', '-o', str(tmp_path / 'x.mcap'), '--drop-params', str(params)]) == 2
    assert 'payload_mass=-1.0 is outside the allowed range' in capsys.readouterr().err
    assert cli.main(['record', '-o', str(tmp_path / 'no' / 'x.mcap')]) == 2
    assert 'not a file in an existing directory' in capsys.readouterr().err
