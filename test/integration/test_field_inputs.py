"""
Field inputs on simulated drops.

A payload IMU (``load_source: imu``) and a GNSS velocity (``speed_source: gnss``) written by the
simulator, replayed with ``decel-drag replay --params-file`` and played live into the node, against
the simulator's truth.

The drops are written to tmp_path, with fresh seeds, not those the presets were developed
with; the bundled ``bags/imu_gnss_200hz.mcap`` is replayed with its ``config/`` params file.
"""
import json
from dataclasses import replace

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.serialization import deserialize_message

import ros_helpers
from conftest import BAGS, CONFIG
from decel_drag_ros.recording.bag import Recording
from decel_drag_ros.recording.cdr import decode_imu, decode_stamped6
from decel_drag_ros.contract import GNSS_VELOCITY_TOPIC, IMU_TOPIC
from decel_drag_ros.errors import CliError
from decel_drag_ros.sim.presets import load_scenario
from decel_drag_ros.commands.replay import replay_recording
from decel_drag_ros.commands.simulate import T0_NS, simulate_drop, with_sensor_options

pytestmark = pytest.mark.integration

pytestmark = pytest.mark.integration

#: fresh seeds of the IMU 200 Hz + GNSS 5 Hz targets
SEEDS = (61, 62, 63)
#: the targets: C_init, V_i, beta relative; t_f absolute (s)
TARGETS = {'c_init': 0.10, 'v_i': 0.05, 'beta': 0.10}
T_F_TARGET = 0.030
INPUTS_STATUS = 'decel_drag: inputs'
ESTIMATE_STATUS = 'decel_drag: estimate'
WIND_KEY = 'wind (east, north, up)'


def _write(tmp_path, scenario, seed, wind=True, **params):
    """
    Write one simulated drop: return (recording, params file, drop).

    The params file holds the drop and its field-input parameters (``wind``: the true wind),
    updated by ``params``.
    """
    sim = simulate_drop(scenario, seed=seed)
    bag = sim.write(tmp_path / f'{sim.scenario.name}_{seed}.mcap')
    values = {k: float(v) for k, v in sim.drop.to_metadata().items()}
    values.update(sim.field_parameters(wind=wind), **params)
    path = tmp_path / f'{sim.scenario.name}_{seed}.yaml'
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': values}}), encoding='utf-8')
    return bag, path, sim


def _replay_json(bag, params):
    run = ros_helpers.run('decel-drag', 'replay', bag, '--params-file', params, '--json')
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout)


def _errors(estimate, truth):
    """Relative errors of C_init, V_i, beta and the t_f error (s) of an estimate (a dict)."""
    errors = {key: estimate[key] / truth[key] - 1.0 for key in TARGETS}
    errors['t_f'] = estimate['t_inflation_end'] - truth['t_inflation_end']
    return errors


def _describe(errors):
    return (f'C_init {errors["c_init"]:+.1%}, V_i {errors["v_i"]:+.1%}, '
            f'beta {errors["beta"]:+.1%}, t_f {errors["t_f"] * 1e3:+.0f} ms')


def _statuses(output):
    """Every ``/diagnostics`` status of a replay's output recording, in order."""
    return [status for message in Recording(output).messages(topics=['/diagnostics'])
            for status in deserialize_message(bytes(message.data), DiagnosticArray).status]


def _params(path):
    """Return the node parameters of a params file written by :func:`_write`."""
    return yaml.safe_load(path.read_text(encoding='utf-8'))['/**']['ros__parameters']


def _final_status(result, name):
    (status,) = [s for s in result.diagnostics.statuses if s.name == name]
    return status


def _wind(text):
    """(east, north, up) of the inputs status's wind value."""
    return tuple(float(part) for part in text.split(' m/s')[0].split(','))


@pytest.mark.parametrize('seed', SEEDS)
def test_imu_200hz_gnss_5hz_first_and_final_estimates_within_the_targets(tmp_path, seed):
    bag, params, sim = _write(tmp_path, 'imu_gnss_200hz', seed)
    summary = _replay_json(bag, params)
    assert summary['messages_in'] == sum(
        n for topic, n in Recording(bag).message_counts().items() if topic.startswith('/drop/'))
    for which, estimate in (('first', summary['first_published']), ('final', summary)):
        errors = _errors(estimate, sim.truth)
        within = all(abs(errors[key]) <= limit for key, limit in TARGETS.items()) \
            and abs(errors['t_f']) <= T_F_TARGET
        assert within, f'{which} estimate: {_describe(errors)}'


def test_bundled_imu_gnss_bag_replayed_with_its_config_meets_the_targets():
    """
    ``decel-drag replay bags/imu_gnss_200hz.mcap --params-file config/imu_gnss_200hz.yaml``.

    The first and final estimates against the recording's stored truth.
    """
    bag = BAGS / 'imu_gnss_200hz.mcap'
    truth = Recording(bag).truth()
    summary = _replay_json(bag, CONFIG / 'imu_gnss_200hz.yaml')
    assert summary['messages_in'] == 1029 + 26          # every IMU and GNSS sample
    for which, estimate in (('first', summary['first_published']), ('final', summary)):
        errors = _errors(estimate, truth)
        within = all(abs(errors[key]) <= limit for key, limit in TARGETS.items()) \
            and abs(errors['t_f']) <= T_F_TARGET
        assert within, f'{which} estimate: {_describe(errors)}'


def test_the_recording_carries_what_the_replay_needs(tmp_path):
    """
    No cells, no airspeed.

    The ``drop`` metadata says where the load and the speed come from, so a replay without a params
    file gives the same first estimate as one with the field parameters but the wind.
    """
    bag, params, _ = _write(tmp_path, 'imu_gnss_200hz', SEEDS[0], wind=False)
    recording = Recording(bag)
    assert set(recording.channels) == {IMU_TOPIC, GNSS_VELOCITY_TOPIC, '/truth/drag',
                                       '/truth/riser_load', '/truth/airspeed'}
    assert recording.channels[IMU_TOPIC] == 'sensor_msgs/msg/Imu'
    drop = recording.metadata['drop']
    assert (drop['load_source'], drop['speed_source']) == ('imu', 'gnss')
    assert float(drop['gnss_latency']) == 0.1
    simulation = recording.metadata['simulation']
    assert (simulation['topics'], simulation['imu_rate'], simulation['gnss_rate']) == (
        'imu gnss', '200.0', '5.0')
    bare = ros_helpers.run('decel-drag', 'replay', bag, '--json')
    assert bare.returncode == 0, bare.stderr
    assert json.loads(bare.stdout)['first_published'] == \
        _replay_json(bag, params)['first_published']


def test_imu_and_gnss_samples_are_the_simulated_motion(tmp_path):
    """
    The IMU's |specific force| is the true riser tension over the payload body's mass.

    (to the noise and the swing), the GNSS velocity the true air velocity plus the wind, stamped
    gnss_latency late.
    """
    sim = simulate_drop('imu_gnss_200hz', seed=SEEDS[1])
    sensors, scenario = sim.scenario.sensors, sim.scenario
    t = sim.series['t']
    imu = [(stamp * 1e-9, values) for _, stamp, topic, values, _ in sim.messages
           if topic == IMU_TOPIC]
    assert len(imu) == pytest.approx((t[-1] - t[0]) * 200.0, abs=2)
    times = np.array([s for s, _ in imu])
    force = np.array([np.linalg.norm(v[:3]) for _, v in imu])
    true = np.interp(times, t, sim.series['tension']) / (
        scenario.drop.payload_mass - scenario.canopy_mass)
    loaded = true > 20.0
    assert np.median(np.abs(force[loaded] / true[loaded] - 1.0)) < 0.01
    assert np.all(np.abs([v[:3] for _, v in imu]) <= sensors.imu_range)
    gnss = [(log, stamp, values) for log, stamp, topic, values, _ in sim.messages
            if topic == GNSS_VELOCITY_TOPIC]
    assert len(gnss) == pytest.approx((t[-1] - t[0]) * 5.0, abs=1)
    log, stamp, values = gnss[10]
    assert log == stamp
    at = stamp * 1e-9 - sensors.gnss_latency
    along = float(np.interp(at, t, sim.series['vx']))
    heading = np.radians(sensors.track_heading)
    up = float(np.interp(at, t, sim.series['vz']))
    expected = (along * np.sin(heading) + sensors.wind[0],
                along * np.cos(heading) + sensors.wind[1], up)
    assert values[:3] == pytest.approx(expected, abs=0.25)
    # the written messages decode as the contract's types
    written = Recording(sim.write(tmp_path / 'drop.mcap'))
    first = next(written.messages(topics=[IMU_TOPIC]))
    assert decode_imu(first.data)[2:] == pytest.approx(imu[0][1][:3])
    first = next(written.messages(topics=[GNSS_VELOCITY_TOPIC]))
    assert decode_stamped6(first.data)[2:5] == pytest.approx(gnss[0][2][:3])


@pytest.mark.parametrize('seed', (64, 65))
def test_imu_20hz_gnss_2hz_within_15_percent_and_the_rate_limit_named(tmp_path, seed):
    """
    IMU 20 Hz + GNSS 2 Hz.

    C_init, V_i, beta within 15 %; the estimate's status names the riser-load rate that limits t_f
    (+/-25 ms).
    """
    bag, params, sim = _write(tmp_path, 'imu_gnss_20hz', seed)
    summary = _replay_json(bag, params)
    for which, estimate in (('first', summary['first_published']), ('final', summary)):
        errors = _errors(estimate, sim.truth)
        assert all(abs(errors[key]) <= 0.15 for key in TARGETS), \
            f'{which} estimate: {_describe(errors)}'
        assert abs(errors['t_f']) <= 0.025
    result = replay_recording(bag, overrides=_params(params))
    assert result.summary['c_init'] == summary['c_init']
    status = _final_status(result, ESTIMATE_STATUS)
    assert status.level == 1 and \
        'riser-load rate 20 Hz: t_f cannot be placed closer than +/-25 ms' in status.message
    assert summary['checks']['load_rate'] == 'warn'


def test_without_the_payload_body_mass_the_imu_load_overstates_the_tension(tmp_path):
    """
    payload_mass x |specific force| counts the canopy's mass too.

    The riser load is too large by m_canopy / m_body (here 3 %: the peak riser load 3 % high), with
    payload_body_mass it is the tension. The fused speed divides the load by m again (|specific
    force| alone), so the speed does not depend on the mass; both estimates stay within the
    requirements.
    """
    bag, params, sim = _write(tmp_path, 'imu_gnss_20hz', 64)
    values = _params(params)
    assert values['payload_body_mass'] == 97.0
    overstated = values['payload_mass'] / values['payload_body_mass'] - 1.0
    with_mass = replay_recording(bag, overrides=values).summary
    values['payload_body_mass'] = values['payload_mass']   # what an unset one means
    without = replay_recording(bag, overrides=values).summary
    truth = sim.truth
    peak = {name: s['peak_riser_load'] / truth['peak_riser_load'] - 1.0
            for name, s in (('with', with_mass), ('without', without))}
    assert abs(peak['with']) < 0.01 and abs(peak['without'] - overstated) < 0.01, peak
    for summary in (with_mass, without):
        errors = _errors(summary, truth)
        assert abs(errors['v_i']) < 0.03 and abs(errors['c_init']) < 0.05, _describe(errors)


def test_a_payload_body_heavier_than_the_suspended_mass_is_refused(tmp_path):
    bag, params, _ = _write(tmp_path, 'imu_gnss_20hz', 64, payload_body_mass=120.0)
    run = ros_helpers.run('decel-drag', 'replay', bag, '--params-file', params)
    assert run.returncode == 2 and len(run.stderr.strip().splitlines()) == 1, run.stderr
    assert 'payload_body_mass=120.0 kg must not exceed payload_mass=100.0 kg' in run.stderr


def test_saturated_imu_samples_are_counted_and_flagged(tmp_path):
    base = load_scenario('imu_gnss_200hz')
    low_range = replace(base, sensors=replace(base.sensors, imu_range=25.0))
    bag, params, _ = _write(tmp_path, low_range, SEEDS[2])
    clipped = sum(1 for message in Recording(bag).messages(topics=[IMU_TOPIC])
                  if max(abs(a) for a in decode_imu(message.data)[2:]) >= 25.0)
    assert clipped > 10
    overrides = _params(params)
    result = replay_recording(bag, overrides=overrides, output=tmp_path / 'out.mcap')
    assert _final_status(result, INPUTS_STATUS).values[f'{IMU_TOPIC} saturated'] == str(clipped)
    flagged = [s for s in _statuses(tmp_path / 'out.mcap') if s.name == INPUTS_STATUS
               and 'saturated (a component at imu_range): rejected' in s.message]
    assert flagged and all(s.level == b'\x01' for s in flagged)
    # the same drop with the sensor's full range: nothing saturated
    bag, params, _ = _write(tmp_path, base, SEEDS[2])
    result = replay_recording(bag, overrides=_params(params))
    assert _final_status(result, INPUTS_STATUS).values[f'{IMU_TOPIC} saturated'] == '0'


def test_a_wrong_wind_is_visibly_worse(tmp_path):
    bag, params, sim = _write(tmp_path, 'imu_gnss_200hz', SEEDS[0])
    right = _errors(_replay_json(bag, params)['first_published'], sim.truth)
    east, north = sim.scenario.sensors.wind
    _, wrong_params, _ = _write(tmp_path, 'imu_gnss_200hz', SEEDS[0],
                                wind_velocity=[-east, -north, 0.0])
    wrong = _errors(_replay_json(bag, wrong_params)['first_published'], sim.truth)
    assert abs(wrong['v_i']) > max(0.10, 3.0 * abs(right['v_i'])), (
        _describe(right), _describe(wrong))
    assert abs(wrong['c_init']) > max(0.15, 3.0 * abs(right['c_init']))


def test_the_wind_is_learned_in_terminal_descent_when_not_given(tmp_path):
    base = load_scenario('imu_gnss_200hz')
    long_descent = replace(base, settle_time=6.0)
    bag, params, sim = _write(tmp_path, long_descent, SEEDS[1], wind=False)
    overrides = _params(params)
    assert 'wind_velocity' not in overrides
    result = replay_recording(bag, overrides=overrides)
    value = _final_status(result, INPUTS_STATUS).values[WIND_KEY]
    assert 'from the terminal drift' in value
    east, north, up = _wind(value)
    assert (east, north, up) == pytest.approx((*sim.scenario.sensors.wind, 0.0), abs=0.3)
    given = replay_recording(bag, overrides={**overrides, 'wind_velocity': [1.0, 2.0, 0.0]})
    assert _final_status(given, INPUTS_STATUS).values[WIND_KEY] == '1.00, 2.00, 0.00 m/s (given)'


def test_simulate_options_write_the_field_streams(tmp_path):
    from decel_drag_ros.commands.cli import main
    out = tmp_path / 'c9.mcap'
    assert main(['simulate', 'half_scale_c9', '-o', str(out), '--imu-rate', '100',
                 '--imu-range', '50', '--gnss-rate', '4', '--gnss-latency', '0.25',
                 '--wind', '3,-1', '--no-cells', '--no-airspeed', '--seed', '65']) == 0
    recording = Recording(out)
    counts = recording.message_counts()
    assert IMU_TOPIC in counts and GNSS_VELOCITY_TOPIC in counts
    assert not [t for t in counts if t.startswith('/drop/riser_load/') or t == '/drop/airspeed']
    imu_end = max(m.log_time_ns for m in recording.messages(topics=[IMU_TOPIC]))
    assert counts[IMU_TOPIC] == (imu_end - T0_NS) // 10_000_000 + 1   # 100 Hz from release
    simulation = recording.metadata['simulation']
    assert (simulation['imu_range'], simulation['gnss_latency'], simulation['wind']) == (
        '50.0', '0.25', '3.0 -1.0')
    assert recording.metadata['drop']['imu_range'] == '50.0'
    first_gnss = next(recording.messages(topics=[GNSS_VELOCITY_TOPIC]))
    assert first_gnss.log_time_ns == T0_NS + 250_000_000


@pytest.mark.parametrize('args, message', [
    (['--no-cells'], '--no-cells leaves the recording without a riser load: add --imu-rate HZ'),
    (['--no-airspeed'], '--no-airspeed leaves the recording without a speed: add --gnss-rate'),
    (['--wind', '3'], "--wind '3': give E,N in m/s"),
    (['--imu-rate', '0'], 'imu_rate=0.0 must be a positive rate in Hz'),
])
def test_simulate_option_errors_are_one_line(args, message):
    import argparse
    parser = argparse.ArgumentParser()
    from decel_drag_ros.commands.simulate import add_arguments
    add_arguments(parser)
    parsed = parser.parse_args(['half_scale_c9', '-o', 'x.mcap', *args])
    with pytest.raises(CliError, match=message.replace('(', r'\(').replace(')', r'\)')):
        with_sensor_options(load_scenario('half_scale_c9'), parsed)


@pytest.mark.system
def test_live_node_with_imu_and_gnss_gives_the_replay_estimate(tmp_path):
    """
    The node on IMU and GNSS inputs publishes the replay's estimate.

    The node runs with load_source:=imu and speed_source:=gnss (its params file), the IMU +
    GNSS recording played over DDS under use_sim_time.
    """
    from test_live import live_session
    bag, params, _ = _write(tmp_path, 'imu_gnss_200hz', SEEDS[1])
    run = live_session(bag, params)
    assert run['returncode'] == 0, run['node_err']
    values = run['inputs'][0]
    assert {t: values.get(f'{t} received') for t in run['counts']} == {
        t: str(n) for t, n in run['counts'].items()}
    assert values[f'{IMU_TOPIC} saturated'] == '0'
    assert values[WIND_KEY].endswith('m/s (given)')
    estimate, _, _ = run['estimate']
    expected = run['expected']
    for key in ('c_init', 'beta', 'v_i'):
        assert float(estimate[key]) == pytest.approx(expected[key], rel=0.005), key
    assert abs(float(estimate['t_inflation_end']) - expected['t_inflation_end']) <= 0.005


def test_a_yaml_scenario_sets_the_field_sensors(tmp_path):
    path = tmp_path / 'cargo.yaml'
    path.write_text('payload_mass: 80.0\ncanopy_area: 30.0\ncanopy_diameter: 6.0\n'
                    'chute_air_volume: 5.0\ncd_steady: 0.9\nair_density: 1.2\n'
                    'topics: [imu, gnss]\nimu_rate: 100\ngnss_rate: 10\nwind: [1.0, 2.0]\n',
                    encoding='utf-8')
    sensors = load_scenario(str(path)).sensors
    assert (sensors.topics, sensors.imu_rate, sensors.gnss_rate, sensors.wind) == (
        ('imu', 'gnss'), 100.0, 10.0, (1.0, 2.0))
    path.write_text(path.read_text().replace('[imu, gnss]', '[imu]'), encoding='utf-8')
    with pytest.raises(ValueError, match=r"topics=\('imu',\): give distinct streams of cells, "
                                         r'airspeed, imu, gnss, at least one of cells and imu '
                                         r'and one of airspeed and gnss'):
        load_scenario(str(path))


@pytest.mark.parametrize('changes, message', [
    ({'imu_range': 0.0}, r'imu_range=0.0 must be a positive number of m/s\^2'),
    ({'gnss_rate': -1.0}, 'gnss_rate=-1.0 must be a positive rate in Hz'),
    ({'gnss_latency': -0.1}, 'gnss_latency=-0.1 must be a non-negative number'),
    ({'wind': (1.0,)}, r'wind=\(1.0,\) must be two numbers \(east, north\) in m/s'),
    ({'track_heading': float('nan')}, 'track_heading=nan must be a number of degrees'),
])
def test_field_sensor_errors_are_named(changes, message):
    from decel_drag_ros.commands.simulate import SensorModel
    with pytest.raises(ValueError, match=message):
        SensorModel(topics=('imu', 'gnss'), **changes)
