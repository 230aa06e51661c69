"""
Re-arming for the next drop: after terminal descent, after quiet loads, and on ``~/reset``.

A node left running into a second drop must give that drop its own estimate, never apply the
first drop's drag law to it, and ``replay --json`` of a multi-drop recording reports each drop.
"""
import math
import os

import numpy as np
import pytest

import ros_helpers
from conftest import REPO
from decel_drag_ros.recording.bag import Recording, RecordingWriter
from decel_drag_ros.bench.bench_publisher import load_input_stream
from decel_drag_ros.recording.cdr import decode_stamped6, encode_stamped6
from decel_drag_ros.estimation.estimator import DropEstimator, EstimatorConfig
from decel_drag_ros.events import AirspeedSample, RiserLoadSample
from decel_drag_ros.commands.replay import replay_recording
from synthetic_drop import DROP, motion

pytestmark = pytest.mark.integration

BAG = REPO / 'bags' / 'half_scale_c9.mcap'
#: what the diagnostics and the service answer say
REARMED = 're-armed for the next drop'
#: keys of ``replay --json``: the contract's, the inflation law, the first published estimate,
#: the standard errors, then the drops
DROP_KEYS = ['c_init', 'cd_steady', 'beta', 'v_i', 'v_terminal', 'delta_i', 't_line_stretch',
             't_inflation_end', 'estimate_stamp', 'peak_riser_load', 'forecast_rms_error',
             'baseline_steady_rms_error', 'baseline_cinit_rms_error', 'checks', 'messages_in',
             'messages_out', 'b0', 'b1', 'first_published', 'c_init_std', 'beta_std', 'v_i_std',
             't_inflation_end_std', 'v_terminal_std']
SUMMARY_KEYS = DROP_KEYS + ['drops']
#: silence between the two drops, s (the payload landed, the aircraft climbs again)
GAP = 8.0
#: requirement tolerances on the first published and the refined estimate
TOLERANCES = {'c_init': 0.05, 'v_i': 0.03, 'beta': 0.05}


def _two_drops(path, bag=BAG, gap=GAP):
    """
    Return the bag's inputs twice, the second pass stamped ``gap`` s after the first ends.

    Returns the shift of the second pass, s.
    """
    stream = load_input_stream(bag)
    recording = Recording(bag)
    shift = stream.period_ns + int(gap * 1e9)
    with RecordingWriter(path) as writer:
        for topic, msgtype in stream.topics:
            writer.add_channel(topic, msgtype)
        names = [topic for topic, _ in stream.topics]
        for j in range(2):
            for index, offset_ns, stamp_ns, frame_id, values in stream.entries:
                writer.write(names[index], stream.log_start_ns + offset_ns + j * shift,
                             encode_stamped6(stamp_ns + j * shift, frame_id, values))
        writer.add_metadata('drop', recording.metadata['drop'])
    return shift * 1e-9


@pytest.fixture(scope='module')
def two_drops(tmp_path_factory):
    folder = tmp_path_factory.mktemp('rearm')
    path, out = folder / 'two_drops.mcap', folder / 'outputs.mcap'
    shift = _two_drops(path)
    return replay_recording(BAG), replay_recording(path, output=out), shift, out


def _within(value, truth, tolerance):
    return abs(value - truth) <= tolerance * abs(truth)


def test_each_drop_of_a_two_drop_recording_gets_its_own_estimate(two_drops):
    single, double, shift, _ = two_drops
    truth = Recording(BAG).truth()
    s, drops = double.summary, double.summary['drops']
    assert list(s) == list(SUMMARY_KEYS)
    assert len(drops) == 2 and all(list(d) == list(DROP_KEYS) for d in drops)
    # the first drop: the single drop's answer (its stamps re-encoded to the ns), top level
    # and first entry alike; the t^6 law's coefficients and the fits' standard errors move with
    # the ns most (3e-6)
    for key in DROP_KEYS:
        if key not in ('messages_in', 'messages_out'):
            assert s[key] == drops[0][key], key
            if isinstance(s[key], float):
                rel = 1e-5 if key in ('b0', 'b1') or key.endswith('_std') else 1e-6
                assert s[key] == pytest.approx(single.summary[key], rel=rel), key
            elif key == 'first_published':
                assert s[key] == pytest.approx(single.summary[key], rel=1e-5), key
            else:
                assert s[key] == single.summary[key], key
    assert (s['messages_in'] == 2 * single.summary['messages_in']
            == sum(d['messages_in'] for d in drops))
    # the second drop: its own estimate, as good against its (shifted) truth as the single one
    second = drops[1]
    assert second['t_line_stretch'] == pytest.approx(truth['t_line_stretch'] + shift, abs=0.005)
    assert second['t_inflation_end'] == pytest.approx(single.summary['t_inflation_end'] + shift,
                                                      abs=0.005)
    for name in ('final', 'first published'):
        mine = second if name == 'final' else second['first_published']
        theirs = single.summary if name == 'final' else single.summary['first_published']
        for key, tolerance in TOLERANCES.items():
            assert mine[key] == pytest.approx(theirs[key], rel=0.01), (name, key)
            if _within(theirs[key], truth[key], tolerance):
                assert _within(mine[key], truth[key], tolerance), (name, key, mine[key],
                                                                   truth[key])
    assert second['forecast_rms_error'] == pytest.approx(
        single.summary['forecast_rms_error'], rel=0.1)
    assert second['peak_riser_load'] == pytest.approx(single.summary['peak_riser_load'], rel=1e-9)


def test_no_drag_output_of_the_second_inflation_uses_the_first_drag_law(two_drops):
    _, double, shift, out = two_drops
    truth = Recording(BAG).truth()
    t_ls, t_f = truth['t_line_stretch'] + shift, truth['t_inflation_end'] + shift
    drags = []
    for message in Recording(out).messages(topics=['/decel_drag/drag']):
        stamp, _, fx, fy, fz, _, _, _ = decode_stamped6(message.data)
        if t_ls + 0.02 <= stamp <= t_f:
            drags.append((stamp, math.sqrt(fx * fx + fy * fy + fz * fz)))
    assert len(drags) > 10   # 50 Hz airspeed through the inflation
    stamps, magnitudes = np.array(drags).T
    # during inflation the drag is the measured riser load (the riser carries it)
    measured = np.interp(stamps, double.measured_t, double.measured_load)
    assert np.all(np.abs(magnitudes - measured) <= 0.1 * measured + 0.05 * DROP_WEIGHT(double)), \
        np.max(np.abs(magnitudes - measured) / measured)


def DROP_WEIGHT(result):
    return result.drop.weight


def _samples(duration, hang_load, speed, start=None, cells=('r0',)):
    """
    Return the synthetic drop, then ``duration`` s of a hanging payload.

    The drop has one cell and airspeed at 50 Hz; the hanging payload a constant total
    ``hang_load`` (N) and airspeed ``speed`` (m/s) with a little noise.
    """
    rng = np.random.default_rng(1)
    samples = []
    last = None
    for i, (t, v, theta, load) in enumerate(motion(4.0)):
        if i % 2 == 0:
            samples.append(RiserLoadSample('/drop/riser_load/r0', t, 'r0', load))
        if i % 20 == 0:
            samples.append(AirspeedSample('/drop/airspeed', t, v * math.sin(theta), 0.0,
                                          -v * math.cos(theta), 'l'))
        last = t
    t = last if start is None else start
    for i in range(int(duration * 500)):
        t += 0.002
        samples.append(RiserLoadSample('/drop/riser_load/r0', t, 'r0',
                                       hang_load + 0.01 * DROP.weight * rng.standard_normal()))
        if i % 10 == 0:
            samples.append(AirspeedSample('/drop/airspeed', t, 0.0, 0.0, -speed, 'l'))
    return samples


@pytest.mark.parametrize('hang', ['weight', 'ground'])
def test_quiet_loads_re_arm_after_rearm_timeout(hang):
    """
    A drop that never reaches the estimator's terminal phase (the speed stays off V_T).

    ``rearm_timeout`` s of loads near the weight (hanging) or near zero (on the ground).
    """
    est = DropEstimator(DROP, EstimatorConfig(**{'rearm_timeout': 3.0}))
    hang_load = DROP.weight if hang == 'weight' else 0.0
    outputs = []
    for sample in _samples(6.0, hang_load, speed=2.0 * est.v_terminal):
        outputs += est.push(sample)
    assert est.rearms == 1 and est.estimate.phase == 'waiting'
    assert len(est.drops) == 1 and est.drops[0].ended == 'quiet loads for 3 s'
    assert est.drops[0].estimate.c_init == pytest.approx(2.0, rel=0.05)
    assert est.drops[0].first_estimate is not None
    status = est.diagnostics(est.loads_time).statuses[0]
    assert status.level == 0 and REARMED in status.message and status.values['rearms'] == '1'
    # nothing of the first drop's drag law after the re-arm
    assert est.drops[0].t_end < est.loads_time
    drags = [o for o in outputs
             if type(o).__name__ == 'DragOutput' and o.stamp > est.drops[0].t_end]
    assert not drags


def test_terminal_descent_re_arms_and_the_level_is_learned_anew():
    """
    Hanging at the weight in terminal descent re-arms.

    A release from there (loads fall to zero) is learned as the new pre-deployment level, not taken
    for a line stretch.
    """
    est = DropEstimator(DROP)
    for sample in _samples(7.0, DROP.weight, speed=est.v_terminal):
        est.push(sample)
    assert est.rearms == 1 and est.drops[0].ended.startswith('terminal descent')
    t0 = est.loads_time
    for i in range(500):
        est.push(RiserLoadSample('/drop/riser_load/r0', t0 + 0.002 * (i + 1), 'r0', 0.0))
    assert est.estimate.phase == 'waiting' and est.estimate.t_line_stretch is None


@pytest.mark.system
def test_reset_service_re_arms_over_dds():
    """``~/reset`` (std_srvs/srv/Trigger) of a running node answers success and re-arms."""
    import rclpy
    from std_srvs.srv import Trigger
    namespace = f'/rearm_{os.getpid()}'
    args = ['--ros-args', '-r', f'__ns:={namespace}']
    for key, value in DROP.to_metadata().items():
        args += ['-p', f'{key}:={float(value)!r}']
    node = ros_helpers.start('decel-drag-node', *args)
    context = rclpy.Context()
    rclpy.init(context=context)
    client_node = rclpy.create_node('rearm_test_client', context=context)
    try:
        client = client_node.create_client(Trigger, f'{namespace}/decel_drag/reset')
        assert client.wait_for_service(timeout_sec=30.0), node.poll()
        from rclpy.executors import SingleThreadedExecutor
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(client_node)
        answers = []
        for _ in range(2):
            future = client.call_async(Trigger.Request())
            executor.spin_until_future_complete(future, timeout_sec=20.0)
            assert future.done()
            answers.append(future.result())
        executor.shutdown()
    finally:
        client_node.destroy_node()
        rclpy.try_shutdown(context=context)
        status, _, err = ros_helpers.stop(node)
    assert all(a.success for a in answers), answers
    assert REARMED in answers[0].message and 're-arms so far: 1' in answers[0].message
    assert 're-arms so far: 2' in answers[1].message
    assert 'Traceback' not in err
