"""``decel-drag replay`` and its answers to damaged recordings."""
import json
import math

import numpy as np
import pytest

import ros_helpers
from decel_drag_ros.commands import cli
from decel_drag_ros.recording.bag import Recording
from decel_drag_ros.recording.cdr import decode_stamped6
from decel_drag_ros.commands.replay import FIRST_PUBLISHED_KEYS, replay_recording, rms_error
from decel_drag_ros.estimation.uncertainty import STD_FIELDS
from decel_drag_ros.events import FORECAST_COLUMNS
from synthetic_drop import (DROP, bundled_or_synthetic, chunk_spans, write_params_file,
                            write_recording)

pytestmark = pytest.mark.integration

#: the replay's JSON keys: an external contract, verbatim
JSON_KEYS = ['c_init', 'cd_steady', 'beta', 'v_i', 'v_terminal', 'delta_i', 't_line_stretch',
             't_inflation_end', 'estimate_stamp', 'peak_riser_load', 'forecast_rms_error',
             'baseline_steady_rms_error', 'baseline_cinit_rms_error', 'checks', 'messages_in',
             'messages_out']


def replay_cli(capsys, *args):
    """(status, stdout, stderr) of ``decel-drag replay ARGS`` run in this process."""
    status = cli.main(['replay', *[str(a) for a in args]])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


@pytest.fixture(scope='module')
def synthetic(tmp_path_factory):
    path = tmp_path_factory.mktemp('replay') / 'synthetic.mcap'
    counts = write_recording(path)
    return path, counts


def test_json_has_the_contract_keys_then_the_first_published_estimate(tmp_path, capsys):
    bag, params = bundled_or_synthetic(tmp_path)
    status, out, err = replay_cli(capsys, bag, '--json')
    assert status == 0, err
    summary = json.loads(out)
    # the contract's keys first and unchanged, then the additions
    assert list(summary)[:len(JSON_KEYS)] == JSON_KEYS
    assert list(summary)[len(JSON_KEYS):] == ['b0', 'b1', 'first_published', *STD_FIELDS, 'drops']
    drops = summary.pop('drops')   # one drop: the top level's values, the same keys
    assert len(drops) == 1 and drops[0] == summary
    for key, value in summary.items():
        if key == 'checks':
            assert value and set(value.values()) <= {'ok', 'warn', 'error'}
        elif key == 'first_published':
            assert list(value) == list(FIRST_PUBLISHED_KEYS)
            assert all(isinstance(x, float) and math.isfinite(x) for x in value.values())
            assert all(value[std] > 0.0 for std in STD_FIELDS if std != 'v_terminal_std')
            assert value['estimate_stamp'] == summary['estimate_stamp']
            assert value['t_inflation_end'] == summary['t_inflation_end']
        elif key in STD_FIELDS:   # 1 sigma, the value's units; V_T is the parameters' (exact)
            assert isinstance(value, float) and (value > 0.0) == (key != 'v_terminal_std'), key
            assert value < 0.5 * abs(summary[key[:-4]]), key
        else:
            assert value is None or (isinstance(value, (int, float)) and math.isfinite(value)), key
    counts = Recording(bag).message_counts()
    assert summary['messages_in'] == sum(n for t, n in counts.items() if t.startswith('/drop/'))
    # the same recording gives the same answer, explicit parameters equal to the metadata too
    status, again, _ = replay_cli(capsys, bag, '--json', '--params-file', params)
    assert status == 0 and json.loads(again) == {**summary, "drops": drops}


def test_replay_of_the_synthetic_drop_finds_its_motion(synthetic):
    path, counts = synthetic
    result = replay_recording(path)
    s = result.summary
    assert s['messages_in'] == sum(counts.values())
    # the synthetic motion's truth (noise-free paper model): C_init 2, beta 3, t_f at 100.8 s
    assert s['c_init'] == pytest.approx(2.0, rel=0.05)
    assert s['beta'] == pytest.approx(3.0, rel=0.05)
    assert s['t_inflation_end'] == pytest.approx(100.8, abs=0.02)
    assert s['peak_riser_load'] == pytest.approx(float(np.max(result.measured_load)))
    # the first forecast beats the constant-coefficient baselines on a beta = 3 drop
    assert s['forecast_rms_error'] < s['baseline_steady_rms_error']
    assert s['forecast_rms_error'] < s['baseline_cinit_rms_error']
    assert len(result.airspeed) == counts['/drop/airspeed']
    assert set(result.baselines) == {'steady', 'cinit'}


def test_output_mcap_holds_every_output_at_its_input_time(synthetic, tmp_path):
    from rclpy.serialization import deserialize_message
    from geometry_msgs.msg import WrenchStamped
    from std_msgs.msg import Float64MultiArray
    path, _ = synthetic
    out = tmp_path / 'out.mcap'
    result = replay_recording(path, output=out)
    recording = Recording(out)
    assert recording.channels == {
        '/decel_drag/drag': 'geometry_msgs/msg/WrenchStamped',
        '/decel_drag/forecast': 'std_msgs/msg/Float64MultiArray',
        '/decel_drag/trajectory': 'nav_msgs/msg/Path',
        '/decel_drag/forecast_points': 'trajectory_msgs/msg/JointTrajectory',
        '/decel_drag/forecast_samples': 'sensor_msgs/msg/JointState',
        '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
        '/decel_drag/estimate': 'std_msgs/msg/Float64MultiArray',
        '/decel_drag/opening': 'std_msgs/msg/Float64MultiArray'}
    assert sum(recording.message_counts().values()) == result.summary['messages_out']
    input_times = {m.log_time_ns for m in Recording(path).messages()}
    drags, estimates = 0, []
    for message in recording.messages():
        assert message.log_time_ns in input_times
        if message.topic == '/decel_drag/drag':
            msg = deserialize_message(bytes(message.data), WrenchStamped)
            stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            assert stamp_ns <= message.log_time_ns   # produced by (or after) its airspeed sample
            drags += 1
        elif message.topic == '/decel_drag/forecast':
            msg = deserialize_message(bytes(message.data), Float64MultiArray)
            assert msg.layout.dim[0].stride == len(msg.data) == \
                len(FORECAST_COLUMNS) * msg.layout.dim[0].size
        elif message.topic == '/decel_drag/estimate':
            msg = deserialize_message(bytes(message.data), Float64MultiArray)
            (dim,) = msg.layout.dim
            estimates.append(dict(zip(dim.label.split(','), msg.data)))
    assert drags > 0
    # the estimate topic: the first published estimate, then each change (the refinement)
    assert len(estimates) == 2
    for values, summary in ((estimates[0], vars(result.first_estimate)),
                            (estimates[-1], result.summary)):
        for key in ('c_init', 'beta', 'v_i', 't_inflation_end', 'estimate_stamp', 'delta_i'):
            assert values[key] == summary[key], key


def test_explicit_parameters_win_over_the_metadata(synthetic, tmp_path):
    path, _ = synthetic
    result = replay_recording(path, overrides={'cd_steady': 1.2})
    assert result.drop.cd_steady == 1.2 and result.summary['cd_steady'] == 1.2
    assert result.drop.payload_mass == DROP.payload_mass


def test_rms_error_against_an_independent_computation():
    t = np.linspace(0.0, 3.0, 301)
    measured = 100.0 + 10.0 * np.sin(t)
    # prediction: a constant 100 N, defined on [0, 1] only (held after its end)
    value = rms_error([0.0, 1.0], [100.0, 100.0], t, measured, t0=0.0, window=2.0)
    inside = t <= 2.0
    assert value == pytest.approx(math.sqrt(np.mean((10.0 * np.sin(t[inside])) ** 2)))
    assert rms_error([0.0], [1.0], t, measured, t0=10.0) is None


# -- damaged recordings: one line, non-zero status, no traceback --------------

def _one_line_error(status, err, *fragments):
    assert status != 0
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith('decel-drag replay: error: ')
    for fragment in fragments:
        assert fragment in lines[0]


def test_not_an_mcap_file(tmp_path, capsys):
    path = tmp_path / 'notes.mcap'
    path.write_text('not a recording\n')
    _one_line_error(*replay_cli(capsys, path)[::2])


def test_huge_record_length_is_refused_with_bounded_memory(synthetic, tmp_path, capsys):
    data = bytearray(synthetic[0].read_bytes())
    data[9:17] = (1 << 62).to_bytes(8, 'little')   # the header record's length field
    path = tmp_path / 'huge.mcap'
    path.write_bytes(bytes(data))
    _one_line_error(*replay_cli(capsys, path)[::2])


def test_corrupted_bytes(synthetic, tmp_path, capsys):
    data = bytearray(synthetic[0].read_bytes())
    start, end = chunk_spans(synthetic[0])[1]
    middle = (start + end) // 2
    data[middle:middle + 64] = bytes(64)   # inside the second chunk's compressed records
    path = tmp_path / 'corrupt.mcap'
    path.write_bytes(bytes(data))
    _one_line_error(*replay_cli(capsys, path)[::2])


def test_wrong_type_on_a_contract_topic(tmp_path, capsys):
    path = tmp_path / 'wrong.mcap'
    write_recording(path, duration=0.5, airspeed_type='geometry_msgs/msg/WrenchStamped')
    _one_line_error(*replay_cli(capsys, path)[::2],
                    '/drop/airspeed', 'geometry_msgs/msg/TwistStamped')


def test_missing_drop_metadata_needs_parameters(tmp_path, capsys):
    path = tmp_path / 'bare.mcap'
    write_recording(path, duration=0.5, drop_metadata=False)
    _one_line_error(*replay_cli(capsys, path)[::2], 'payload_mass', '"drop" metadata')
    params = write_params_file(tmp_path / 'drop.yaml')
    status, out, err = replay_cli(capsys, path, '--params-file', params, '--json')
    assert status == 0, err
    assert json.loads(out)['cd_steady'] == DROP.cd_steady


def test_no_riser_topics(tmp_path, capsys):
    path = tmp_path / 'airspeed_only.mcap'
    write_recording(path, duration=0.5, cells=())
    _one_line_error(*replay_cli(capsys, path)[::2], 'riser')


def test_bad_params_file(synthetic, tmp_path, capsys):
    params = write_params_file(tmp_path / 'bad.yaml', payload_mass=-3.0)
    _one_line_error(*replay_cli(capsys, synthetic[0], '--params-file', params)[::2],
                    'payload_mass=-3.0 is outside the allowed range 0 < payload_mass <= 100000 kg')


@pytest.mark.parametrize('value, fragment', [
    (True, 'payload_mass=True is not a number'),
    ('45.3', "payload_mass='45.3' is not a number"),
    (False, 'payload_mass=False is not a number'),
    ([45.3], 'payload_mass=[45.3] is not a number'),
])
def test_params_file_value_of_the_wrong_type_is_refused(synthetic, tmp_path, capsys, value,
                                                        fragment):
    params = write_params_file(tmp_path / 'typed.yaml', payload_mass=value)
    _one_line_error(*replay_cli(capsys, synthetic[0], '--params-file', params)[::2], fragment)
    with pytest.raises(ValueError, match='payload_mass'):
        replay_recording(synthetic[0], overrides={'payload_mass': value})


def test_airspeed_topic_naming_a_riser_load_topic_is_refused(synthetic, tmp_path, capsys):
    params = write_params_file(tmp_path / 'swapped.yaml', airspeed_topic='/drop/riser_load/r0')
    _one_line_error(*replay_cli(capsys, synthetic[0], '--params-file', params)[::2],
                    'airspeed_topic', '/drop/riser_load/r0')


def test_truncated_file_is_replayed_up_to_the_damage(synthetic, tmp_path):
    data = synthetic[0].read_bytes()
    spans = chunk_spans(synthetic[0])
    assert len(spans) > 3
    start, end = spans[len(spans) // 2]
    path = tmp_path / 'truncated.mcap'
    path.write_bytes(data[:(start + end) // 2])   # mid-chunk
    result = ros_helpers.run('decel-drag', 'replay', path, '--json', timeout=60)
    assert result.returncode == 0, result.stderr
    warnings = [line for line in result.stderr.splitlines() if 'warning' in line]
    assert warnings and 'Traceback' not in result.stderr
    summary = json.loads(result.stdout)
    assert 0 < summary['messages_in'] < sum(synthetic[1].values())


def _round_robin(messages, seed, stall_at=None):
    """
    Interleave the topics as an executor does after stalls.

    Per-topic order kept, topics taken one message each per round from a backlog of bursty arrivals
    (so the 50 Hz airspeed overtakes the cells).
    """
    import random
    rng = random.Random(seed)
    queues, out, i = {}, [], 0
    while i < len(messages) or any(queues.values()):
        burst = 2000 if i == stall_at else rng.choice((1, 1, 2, 3, 12))
        for _ in range(burst):   # arrivals during one round (a stall: 1 s of them)
            if i < len(messages):
                queues.setdefault(messages[i].topic, []).append(messages[i])
                i += 1
        for topic in sorted(queues):
            if queues[topic]:
                out.append(queues[topic].pop(0))
    return out


def test_stamp_order_makes_delivery_order_irrelevant(synthetic):
    """
    The pipeline re-sequences cross-topic disorder.

    The estimator sees the same sequence, so estimate, forecasts and diagnostics equal the
    replay's; the drag outputs, made on each airspeed sample's arrival from the state then, agree
    closely.
    """
    from decel_drag_ros.ros.parameters import metadata_values, resolve
    from decel_drag_ros.ros.ros_messages import DRAG_TOPIC, TelemetryPipeline
    path, _ = synthetic
    recording = Recording(path)
    settings = resolve(metadata_values(recording.metadata['drop']))
    messages = list(recording.messages())

    def run(sequence, settings=settings):
        pipeline = TelemetryPipeline(settings, build_messages=False)
        for topic in recording.riser_topics():
            pipeline.add_riser_topic(topic)
        outputs = [out for i, m in enumerate(sequence)
                   for out in pipeline.handle(m.topic, m.data, i * 5e-4)]
        outputs += pipeline.flush()
        others = [(t, o.stamp) for t, o in outputs if t != DRAG_TOPIC]
        others.sort(key=lambda x: x[0])   # per topic, in order
        drags = {o.stamp: np.array([o.fx, o.fy, o.fz]) for t, o in outputs if t == DRAG_TOPIC}
        return pipeline.estimator.estimate, others, drags

    def assert_drags_agree(drags, reference):
        common = sorted(set(drags) & set(reference))
        assert len(common) >= len(reference) - 2   # (one may fall either side of line stretch)
        error = {s: np.linalg.norm(drags[s] - reference[s]) / np.linalg.norm(reference[s])
                 for s in common}
        # during inflation the drag is the measured load of the last few ms before the
        # stamp (NOWCAST_SLACK), and the model from the sample on which t_f is found
        assert max(error.values()) < 0.1
        t_f = reference_estimate.t_inflation_end
        after = [e for s, e in error.items() if s > t_f + 0.05]
        assert len(after) > 100 and max(after) < 2e-3, max(after)

    reference, reference_outputs, reference_drags = run(messages)
    reference_estimate = reference
    assert len(reference_drags) > 100 and len(reference_outputs) > 50
    shuffled = _round_robin(messages, seed=3)
    assert [m.log_time_ns for m in shuffled] != [m.log_time_ns for m in messages]
    estimate, outputs, drags = run(shuffled)
    assert outputs == reference_outputs
    assert (estimate.c_init, estimate.beta, estimate.v_i, estimate.t_inflation_end) == (
        reference.c_init, reference.beta, reference.v_i, reference.t_inflation_end)
    assert_drags_agree(drags, reference_drags)
    # a 1 s stall of the executor: the airspeed backlog drains 10 times faster than the cells'
    stalled = _round_robin(messages, seed=4, stall_at=3000)
    estimate, outputs, drags = run(stalled)
    assert outputs == reference_outputs and estimate.c_init == reference.c_init
    assert_drags_agree(drags, reference_drags)
    # input_order_window = 0: arrival order, and the disorder shows
    from dataclasses import replace
    assert run(shuffled, replace(settings, input_order_window=0.0))[1] != reference_outputs


def test_stamp_order_start_silent_topic_and_time_jump():
    from decel_drag_ros.events import AirspeedSample, RiserLoadSample
    from decel_drag_ros.ros.ros_messages import StampOrder
    order = StampOrder(hold=0.25, jump=0.5)
    for topic in ('/a', '/r0', '/r1'):
        order.expect(topic)

    def push(topic, stamp):
        sample = AirspeedSample(topic, stamp, 1.0, 0.0, 0.0) if topic == '/a' else \
            RiserLoadSample(topic, stamp, topic[1:], 1.0)
        return [(s.topic, s.stamp) for s in order.push(sample, arrival=stamp)]

    # nothing leaves before every expected topic has been heard from, then stamp order
    assert push('/r1', 10.0005) == [] and push('/r0', 10.0) == []
    assert push('/a', 10.0) == [('/a', 10.0), ('/r0', 10.0)]
    assert push('/r0', 10.002) == []   # /a (at 10.0) may still send something older
    # /a silent: it holds the cells back for 0.25 s of input time, no longer
    released = []
    for k in range(1, 200):
        released += push('/r1', 10.0005 + 0.002 * k) + push('/r0', 10.002 + 0.002 * k)
        if k == 120:
            assert released == []
    assert released[:2] == [('/r1', 10.0005), ('/r0', 10.002)]
    assert released == sorted(released, key=lambda x: (x[1], x[0])) and released[-1][1] > 10.3
    # a stamp jumping back releases everything pending first; the order starts over
    pending = push('/r0', 5.0)
    assert pending[-1][1] > 10.3 and ('/r0', 5.0) not in pending
    assert push('/r1', 5.0005) == [] and push('/a', 5.01) == [('/r0', 5.0)]


def test_stamp_order_time_jump_with_stragglers():
    """A looped replay delivered live: cells restart before the airspeed's last old sample."""
    from decel_drag_ros.events import AirspeedSample, RiserLoadSample
    from decel_drag_ros.ros.ros_messages import StampOrder
    order = StampOrder(hold=0.25, jump=0.5)
    clock = iter(range(1000))

    def push(topic, stamp):
        sample = AirspeedSample(topic, stamp, 1.0, 0.0, 0.0) if topic == '/a' else \
            RiserLoadSample(topic, stamp, topic[1:], 1.0)
        return [(s.topic, s.stamp) for s in order.push(sample, arrival=next(clock) * 1e-3)]

    released = push('/a', 13.98) + push('/r0', 13.99) + push('/a', 14.0)
    released += push('/r0', 10.0)           # the cells' new lap: the old samples go out first
    assert released == [('/a', 13.98), ('/r0', 13.99), ('/a', 14.0)]
    assert push('/a', 14.02) == [('/a', 14.02)]   # the airspeed's last old sample: a straggler
    assert push('/a', 10.01) == [('/r0', 10.0)]   # the airspeed joins the new lap
    assert push('/r0', 10.002) == [('/r0', 10.002)]
    assert push('/r0', 10.012) == [('/a', 10.01)]
    # the next lap is a new jump again
    assert push('/r0', 11.0) == []
    assert push('/r0', 10.0) == [('/r0', 10.012), ('/r0', 11.0)]


def test_stamp_order_survives_a_stall_and_counts_late_samples():
    """
    A stall followed by the backlog one topic after the other keeps the stamp order.

    The stall pauses every input (the node stalled); a topic held up while the others flow for
    ``hold`` is passed by them, and its samples then count as late.
    """
    from decel_drag_ros.events import RiserLoadSample
    from decel_drag_ros.ros.ros_messages import StampOrder
    order = StampOrder(hold=0.25, jump=0.5)
    released = []

    def push(topic, stamp, arrival):
        released.extend((s.topic, s.stamp) for s in order.push(
            RiserLoadSample(topic, stamp, topic[1:], 1.0), arrival=arrival))

    stamps = [10.0 + 0.002 * k for k in range(500)]
    for stamp in stamps[:250]:
        push('/r0', stamp, stamp)
        push('/r1', stamp, stamp)
    # 0.5 s stall, then the backlog: all of /r0 first, then all of /r1
    for i, stamp in enumerate(stamps[250:]):
        push('/r0', stamp, 11.5 + 1e-5 * i)
    for i, stamp in enumerate(stamps[250:]):
        push('/r1', stamp, 11.6 + 1e-5 * i)
    assert released == sorted(released, key=lambda x: (x[1], x[0]))
    assert len(released) == 1000 and order.take_late() == {}
    # /r1 held up (a transport repair) while /r0 flows on for 0.4 s: /r0 goes on after 0.25 s
    # (/r1 silent), and /r1's samples come up to 0.398 s behind what was released
    stamps = [11.0 + 0.002 * k for k in range(200)]
    for stamp in stamps:
        push('/r0', stamp, stamp + 1.0)
    assert released[-1][1] > 11.2
    for stamp in stamps:
        push('/r1', stamp, 12.4)
    count, lateness = order.take_late()['/r1']
    assert count > 100 and lateness == pytest.approx(0.398, abs=0.003)
    assert order.take_late() == {} and order.late['/r1'][0] == count


def test_stamp_order_delay_lets_the_loads_pass_a_slow_topic():
    """
    With the airspeed merged 30 ms behind its stamps, the cells go on as they arrive.

    The 500 Hz cells go on as they arrive instead of waiting for the next 50 Hz airspeed sample;
    the airspeed follows in key order.
    """
    from decel_drag_ros.events import AirspeedSample, RiserLoadSample
    from decel_drag_ros.ros.ros_messages import StampOrder
    order = StampOrder(hold=0.25, jump=0.5, delays={'/a': 0.03})

    def push(topic, stamp):
        sample = AirspeedSample(topic, stamp, 1.0, 0.0, 0.0) if topic == '/a' else \
            RiserLoadSample(topic, stamp, topic[1:], 1.0)
        return [(s.topic, round(s.stamp, 6)) for s in order.push(sample, arrival=stamp)]

    order.expect('/r0')
    order.expect('/a')
    assert push('/a', 10.0) == [] and push('/r0', 10.0) == [('/r0', 10.0)]
    released = []
    for k in range(1, 20):   # 38 ms of cell samples, no new airspeed sample
        released += push('/r0', 10.0 + 0.002 * k)
    # (the airspeed's key 10.03 ties with the cell at 10.03: topic name order)
    assert released[:14] == [('/r0', round(10.0 + 0.002 * k, 6)) for k in range(1, 15)]
    assert released[14:16] == [('/a', 10.0), ('/r0', 10.03)]
    # without the delay the same cells wait for the next airspeed sample
    order = StampOrder(hold=0.25, jump=0.5)
    order.expect('/r0')
    order.expect('/a')
    push('/a', 10.0)
    push('/r0', 10.0)
    assert [push('/r0', 10.0 + 0.002 * k) for k in range(1, 5)] == [[], [], [], []]


def test_the_drag_output_waits_for_no_later_input_and_precedes_the_forecasts(synthetic):
    """
    In a steady stream an airspeed sample's drag output leaves with the sample itself.

    The forecasts made by the same call come after it and are integrated only when read.
    """
    from decel_drag_ros.ros.parameters import metadata_values, resolve
    from decel_drag_ros.ros.ros_messages import DRAG_TOPIC, FORECAST_TOPIC, TelemetryPipeline
    path, _ = synthetic
    recording = Recording(path)
    settings = resolve(metadata_values(recording.metadata['drop']))
    pipeline = TelemetryPipeline(settings, build_messages=False)
    for topic in recording.riser_topics():
        pipeline.add_riser_topic(topic)
    own = later = 0
    messages = list(recording.messages())
    for m in messages:
        for t, out in pipeline.handle(m.topic, m.data, m.log_time_ns * 1e-9):
            if t == DRAG_TOPIC:
                mine = m.topic == '/drop/airspeed' and \
                    abs(out.stamp - decode_stamped6(m.data)[0]) < 1e-9
                own, later = own + mine, later + (not mine)
    assert own > 150 and later <= 0.05 * own, (own, later)
    # a batch of events (a backlog released at once): the drag goes out before the forecast
    # made by an earlier sample is even integrated
    from decel_drag_ros.events import DragOutput, ForecastOutput
    sent = []

    def compute():
        sent.append('integrated')
        first = pipeline.estimator.first_forecast
        return first.points, first.downrange

    pipeline.sink = lambda topic, msg: sent.append(topic)
    pipeline.build_messages = True
    pipeline._convert([ForecastOutput(stamp=1.0, compute=compute),
                       DragOutput(1.001, -1.0, 0.0, 0.0, 'drop')])
    samples = len(pipeline.estimator.first_forecast.points)
    assert sent == [DRAG_TOPIC, 'integrated', FORECAST_TOPIC, '/decel_drag/trajectory',
                    '/decel_drag/forecast_points'] + ['/decel_drag/forecast_samples'] * samples


def test_a_forecast_is_integrated_once_when_read_and_a_failed_one_is_withheld():
    from decel_drag_ros.events import ForecastOutput
    from decel_drag_ros.ros.ros_messages import _finite_output
    calls = []

    def compute():
        calls.append(1)
        return np.ones((3, len(FORECAST_COLUMNS))), np.zeros(3)

    out = ForecastOutput(stamp=1.0, compute=compute)
    assert calls == [] and 'pending' in repr(out)
    assert out.points.shape == (3, len(FORECAST_COLUMNS)) and out.downrange.shape == (3,)
    assert calls == [1]
    out.points
    assert calls == [1]
    for failure in (lambda: (np.full((2, len(FORECAST_COLUMNS)), np.nan), np.zeros(2)),
                    lambda: (_ for _ in ()).throw(ValueError('overflow'))):
        bad = ForecastOutput(stamp=1.0, compute=failure)
        assert bad.points.shape == (0, len(FORECAST_COLUMNS)) and bad.downrange.shape == (0,)
        assert not _finite_output(bad)   # the pipeline withholds it (and counts it)
    with pytest.raises(ValueError, match='compute'):
        ForecastOutput(stamp=1.0)


def test_the_band_is_computed_once_only_where_the_points_are_read():
    from decel_drag_ros.events import ForecastOutput
    from decel_drag_ros.ros.ros_messages import _finite_output
    calls = []
    base = np.ones((3, len(FORECAST_COLUMNS)))

    def band():
        calls.append(1)
        return base + 1.0

    out = ForecastOutput(stamp=1.0, compute=lambda: (base, np.zeros(3)), band=band)
    assert _finite_output(out) and calls == []        # the pipeline's checks read no band
    assert np.array_equal(out.base_points, base) and calls == []
    assert np.array_equal(out.points, base + 1.0) and calls == [1]
    assert np.array_equal(out.points, base + 1.0) and calls == [1]
    failing = ForecastOutput(stamp=1.0, compute=lambda: (base, np.zeros(3)),
                             band=lambda: np.full_like(base, np.nan))
    assert np.array_equal(failing.points, base)       # a non-finite band: the values stand


def test_drag_outputs_resume_at_once_after_a_looped_replay_resets_the_estimator(synthetic):
    from decel_drag_ros.ros.parameters import metadata_values, resolve
    from decel_drag_ros.ros.ros_messages import DRAG_TOPIC, TelemetryPipeline
    path, _ = synthetic
    recording = Recording(path)
    settings = resolve(metadata_values(recording.metadata['drop']))
    pipeline = TelemetryPipeline(settings, build_messages=False)
    for topic in recording.riser_topics():
        pipeline.add_riser_topic(topic)
    messages = list(recording.messages())
    # each lap ends on an airspeed sample 10 ms after the last loads: its drag output is still
    # waiting for them when the next lap starts
    end = max(i for i, m in enumerate(messages) if m.topic == '/drop/airspeed')
    last = messages[end].log_time_ns
    messages = [m for m in messages[:end + 1]
                if m.topic == '/drop/airspeed' or m.log_time_ns < last - 10_000_000]
    lap_ns = messages[-1].log_time_ns - messages[0].log_time_ns + 2_000_000
    laps = []
    for lap in range(2):   # the same stamps again, arriving on (time jumps back: a reset)
        drags = [out.stamp for m in messages
                 for t, out in pipeline.handle(m.topic, m.data,
                                               (m.log_time_ns + lap * lap_ns) * 1e-9)
                 if t == DRAG_TOPIC]
        laps.append(drags)
    assert pipeline.estimator.resets == 1
    assert len(laps[0]) > 100 and abs(len(laps[1]) - len(laps[0])) <= 2
