"""
End to end over real DDS.

``decel-drag-node`` as its own process under ``use_sim_time``, a drop played into it by
``decel-drag play --clock``, its outputs received by a separate subscriber; no input lost, and the
live estimate equal to ``decel-drag replay``'s.
"""
import json
import math

import numpy as np
import pytest

import ros_helpers
from decel_drag_ros.recording.bag import Recording
from decel_drag_ros.ros.parameters import PARAMETERS
from synthetic_drop import (FAULTS, bundled_or_synthetic, write_faulty_recording,
                            write_params_file)

pytestmark = pytest.mark.system

#: play at most this long (s of wall time): long recordings are played faster
MAX_PLAY_SECONDS = 20.0
#: the node's input queues for these runs: 40 s at 500 Hz, so that a test machine starved of
#: CPU (the node then lags behind the player) still loses nothing
QUEUE_DEPTH = 20000


def live_session(bag, params, domain=None, order_window=ros_helpers.ORDER_WINDOW):
    """
    Replay JSON, bag counts and the listener's messages of one live run of ``bag``.

    (the node with ``input_order_window`` = ``order_window``).
    """
    replay = ros_helpers.run('decel-drag', 'replay', bag, '--params-file', params, '--json')
    assert replay.returncode == 0, replay.stderr
    expected = json.loads(replay.stdout)
    recording = Recording(bag)
    counts = {t: n for t, n in recording.message_counts().items() if t.startswith('/drop/')}
    stamps = [m.log_time_ns for m in recording.messages()]
    duration = (stamps[-1] - stamps[0]) * 1e-9
    rate = max(1.0, duration / MAX_PLAY_SECONDS)

    listener = ros_helpers.Listener(domain)
    node = ros_helpers.start('decel-drag-node', '--ros-args', '-p', 'use_sim_time:=true',
                             '--params-file', params, '-p', f'input_queue_depth:={QUEUE_DEPTH}',
                             '-p', f'input_order_window:={order_window}',
                             domain=domain)
    try:
        # the node is up once its watchdog publishes /diagnostics
        assert listener.wait_for(lambda: listener.status('decel_drag: inputs'), 20.0), \
            'the node published no /diagnostics'
        play = ros_helpers.run('decel-drag', 'play', bag, '--clock', '--rate', rate, timeout=90,
                               domain=domain)
        assert play.returncode == 0, play.stderr

        def all_received():
            status = listener.status('decel_drag: inputs')
            values = status[0] if status else {}
            return all(values.get(f'{t} received') == str(n) for t, n in counts.items())
        listener.wait_for(all_received, 30.0)
        # a subscriber joining after the drop still gets the (latched) latest estimate
        listener.subscribe_latched_estimate()
        listener.wait_for(lambda: listener.messages['estimate'], 10.0)
        inputs = listener.status('decel_drag: inputs')
        estimate = listener.status('decel_drag: estimate')
        with listener.lock:
            messages = {k: list(v) for k, v in listener.messages.items()}
    finally:
        returncode, _, node_err = ros_helpers.stop(node)
        listener.close()
    return dict(bag=bag, expected=expected, counts=counts, inputs=inputs, estimate=estimate,
                messages=messages, returncode=returncode, node_err=node_err)


@pytest.fixture(scope='module')
def domain():
    """
    Return a domain no other run is using.

    (the counts of the contract topics must be ours alone).
    """
    return ros_helpers.quiet_domain()


@pytest.fixture(scope='module')
def live_run(tmp_path_factory, domain):
    """Return a bundled drop (or the synthetic one) played into the node."""
    return live_session(*bundled_or_synthetic(tmp_path_factory.mktemp('live')), domain=domain)


@pytest.fixture(scope='module')
def faulty_run(tmp_path_factory, domain):
    """Return the synthetic drop with every fault it injects, then clean after a clock jump."""
    tmp_path = tmp_path_factory.mktemp('faulty')
    bag = tmp_path / 'faulty.mcap'
    write_faulty_recording(bag)
    # (the default window: a topic silent in the second lap holds the others back that long)
    return live_session(bag, write_params_file(tmp_path / 'faulty.yaml'), domain=domain,
                        order_window=PARAMETERS['input_order_window'].default)


def test_no_input_lost(live_run):
    values = live_run['inputs'][0]
    received = {t: int(values.get(f'{t} received', -1)) for t in live_run['counts']}
    assert received == live_run['counts']
    assert live_run['expected']['messages_in'] == sum(live_run['counts'].values())


def test_live_estimate_agrees_with_replay(live_run):
    values, level, message = live_run['estimate']
    expected = live_run['expected']
    for key in ('c_init', 'beta', 'v_i'):
        assert expected[key] is not None, key
        assert float(values[key]) == pytest.approx(expected[key], rel=0.005), key
    assert abs(float(values['t_inflation_end']) - expected['t_inflation_end']) <= 0.005


def test_live_estimate_meets_the_stored_truth(live_run):
    """
    The node's /diagnostics estimate against the recording's truth at the requirements.

    (C_init 5 %, V_i 3 %, beta 5 %, V_T 2 %, t_f 20 ms; the bundled half_scale_cross drop).
    """
    truth = Recording(live_run['bag']).truth()
    if truth is None:
        pytest.skip('the synthetic drop stores no truth')
    values = {key: float(value) for key, value in live_run['estimate'][0].items()
              if key in ('c_init', 'v_i', 'beta', 'v_terminal', 't_inflation_end')}
    for key, tolerance in (('c_init', 0.05), ('v_i', 0.03), ('beta', 0.05), ('v_terminal', 0.02)):
        assert values[key] == pytest.approx(truth[key], rel=tolerance), key
    assert abs(values['t_inflation_end'] - truth['t_inflation_end']) <= 0.020


def test_a_late_subscriber_gets_the_latest_estimate(live_run):
    from decel_drag_ros.events import ESTIMATE_FIELDS
    latched = live_run['messages']['estimate']
    assert len(latched) == 1
    (dim,) = latched[0].layout.dim
    assert dim.label.split(',') == list(ESTIMATE_FIELDS) and dim.size == dim.stride == 12
    values = dict(zip(ESTIMATE_FIELDS, latched[0].data))
    expected = live_run['expected']
    for key in ('c_init', 'beta', 'v_i'):
        assert values[key] == pytest.approx(expected[key], rel=0.005), key
    assert abs(values['t_inflation_end'] - expected['t_inflation_end']) <= 0.005
    assert all(math.isfinite(v) for v in latched[0].data)


def test_outputs_follow_the_contract(live_run):
    messages = live_run['messages']
    assert messages['drag'] and messages['forecast'] and messages['trajectory']
    for wrench in messages['drag']:
        force = wrench.wrench.force
        assert ros_helpers.finite((force.x, force.y, force.z))
    forecast = messages['forecast'][0]
    rows, columns = forecast.layout.dim
    assert (columns.label, columns.size, columns.stride) == (
        't,speed,riser_load,drag,theta,altitude,riser_load_p05,riser_load_p95,speed_p05,'
        'speed_p95', 10, 10)
    assert rows.label == 'points' and rows.stride == 10 * rows.size == len(forecast.data)
    points = np.asarray(forecast.data).reshape(rows.size, 10)
    assert np.isfinite(points).all()
    assert points[0, 5] == 0.0 and np.all(np.diff(points[:, 0]) > 0)
    # the forecast starts at the input time it was made, after the end of inflation
    assert points[0, 0] >= live_run['expected']['t_inflation_end'] - 1e-6
    path = messages['trajectory'][0]
    assert len(path.poses) == rows.size
    last = path.poses[-1]
    stamp = last.header.stamp.sec + last.header.stamp.nanosec * 1e-9
    assert stamp == pytest.approx(points[-1, 0], abs=1e-6)
    assert last.pose.position.z == pytest.approx(points[-1, 5])
    assert math.hypot(last.pose.position.x, last.pose.position.y) > 0


def test_node_exits_cleanly(live_run):
    assert live_run['returncode'] == 0, live_run['node_err']
    assert 'Traceback' not in live_run['node_err']


def test_faults_through_a_live_node(faulty_run):
    """
    Never a non-finite output.

    Each faulty topic named in a WARN/ERROR; recovery after the clock jump: the final estimate
    equals the replay's (the clean second lap).
    """
    messages = faulty_run['messages']
    for wrench in messages['drag']:
        force = wrench.wrench.force
        assert ros_helpers.finite((force.x, force.y, force.z))
    for forecast in messages['forecast']:
        assert ros_helpers.finite(forecast.data)
    named = set()
    for array in messages['diagnostics']:
        for status in array.status:
            if status.name == 'decel_drag: inputs' and status.level[0] >= 1:
                named.update(topic for topic, _ in FAULTS if topic in status.message)
    assert named == {topic for topic, _ in FAULTS}
    assert any('reset' in s.message and 'time jumped backwards' in s.message
               for a in messages['diagnostics'] for s in a.status)
    received = {t: int(faulty_run['inputs'][0].get(f'{t} received', -1))
                for t in faulty_run['counts']}
    assert received == faulty_run['counts']
    values = faulty_run['estimate'][0]
    expected = faulty_run['expected']
    for key in ('c_init', 'beta', 'v_i'):
        assert float(values[key]) == pytest.approx(expected[key], rel=0.005), key
    assert faulty_run['returncode'] == 0 and 'Traceback' not in faulty_run['node_err']
