"""The drop simulator, the paper presets and the committed bags/ and config/ files."""
import math

import numpy as np
import pytest
import yaml

from conftest import BAGS, CONFIG
from decel_drag_ros.commands import simulate as sim_mod
from decel_drag_ros.recording.bag import Recording
from decel_drag_ros.commands.cli import main
from decel_drag_ros.drop import STANDARD_GRAVITY, DropParameters
from decel_drag_ros.events import AirspeedSample, RiserLoadSample
from decel_drag_ros.sim.presets import (BAG_PRESETS, FIELD_BAG_PRESETS, PRESETS, calibrate,
                                        cross_area, enclosed_volume, load_scenario,
                                        write_params_file)
from decel_drag_ros.commands.simulate import simulate_drop

pytestmark = pytest.mark.unit

#: rows whose delta(t_i) no physical v_chute reaches (README, "Recordings"): the value the
#: presets produce instead
DELTA_OUT_OF_REACH = {'half_scale_cross': 0.98, 'full_scale_navy': 2.00}


@pytest.fixture(scope='module')
def drops():
    return {name: simulate_drop(name) for name in BAG_PRESETS}


def cell_totals(events):
    """Sum of the four cells per 2 ms sample group: (mean stamp, total) arrays."""
    cells = [e for e in events if isinstance(e, RiserLoadSample)]
    n = len(cells) // 4 * 4
    stamps = np.array([e.stamp for e in cells[:n]]).reshape(-1, 4).mean(axis=1)
    totals = np.array([e.tension for e in cells[:n]]).reshape(-1, 4).sum(axis=1)
    return stamps, totals


# ---------------------------------------------------------------------------- paper rows

@pytest.mark.parametrize('name', [n for n in PRESETS if PRESETS[n].paper])
def test_truth_reproduces_table_3(drops, name):
    truth, row = drops[name].truth, PRESETS[name].paper
    # beta 2.13 variant
    target_ratio = 1.046 if name == 'full_scale_navy' else row['c_init_ratio']
    assert truth['c_init'] / truth['cd_steady'] == pytest.approx(target_ratio, rel=0.03)
    # the presets are calibrated on the payload's speed (what the paper measured); the truth's
    # v_i and beta are the canopy's, within 2 % and 4 % of them on these stiff risers
    speed_ratio = truth['v_i_payload'] / truth['v_terminal']
    assert speed_ratio == pytest.approx(row['speed_ratio'], rel=0.03)
    beta = 2 + math.log(target_ratio) / math.log(speed_ratio)
    assert beta == pytest.approx(row['beta'], rel=0.03)
    assert truth['v_i'] == pytest.approx(truth['v_i_payload'], rel=0.02)
    assert truth['beta'] == pytest.approx(row['beta'], rel=0.05)
    if name in DELTA_OUT_OF_REACH:
        assert truth['delta_i'] == pytest.approx(DELTA_OUT_OF_REACH[name], rel=0.02)
    else:
        assert truth['delta_i'] == pytest.approx(row['delta_i'], rel=0.15)


def test_paper_inputs():
    c9, navy = PRESETS['half_scale_c9'].drop, PRESETS['full_scale_navy'].drop
    assert c9.weight == pytest.approx(444.8, abs=0.1)
    assert navy.weight == pytest.approx(533.7, abs=0.1)
    assert c9.canopy_diameter == pytest.approx(15 * 0.3048)
    # cross chutes: the full-scale one carries 100 lb at 17.8 ft/s, the half-scale 128 lb at
    # 32 ft/s
    full, half = PRESETS['full_scale_cross'].drop, PRESETS['half_scale_cross'].drop
    assert full.weight == pytest.approx(444.8, abs=0.1)
    assert half.weight == pytest.approx(569.4, abs=0.2)
    assert full.canopy_area == pytest.approx(2 * 2.804 * 7.315 - 2.804 ** 2, rel=1e-3)
    assert cross_area(1.0, 3.0) == 5.0
    for p in PRESETS.values():
        assert p.drop.chute_air_volume <= enclosed_volume(p.drop.canopy_diameter) + 1e-9
        assert p.canopy_mass < 0.08 * p.drop.payload_mass


def test_control_drop_has_beta_2(drops):
    truth = drops['control_beta2'].truth
    assert truth['c_init'] == truth['cd_steady']
    assert truth['beta'] == 2.0
    assert truth['v_i'] / truth['v_terminal'] == pytest.approx(1.5, rel=0.01)


# ---------------------------------------------------------------------------- truth definitions

@pytest.mark.parametrize('name', list(PRESETS))
def test_truth_definitions(drops, name):
    d, s = drops[name], PRESETS[name]
    truth, series, p = d.truth, d.series, d.drop
    rho, area = p.air_density, p.canopy_area
    v_t = math.sqrt(2 * p.payload_mass * STANDARD_GRAVITY / (rho * area * p.cd_steady))
    assert truth['v_terminal'] == pytest.approx(v_t)
    beta = 2 + math.log(truth['c_init'] / p.cd_steady) / math.log(truth['v_i'] / v_t)
    assert truth['beta'] == pytest.approx(beta)
    assert truth['c_init'] == pytest.approx((s.b0 + s.b1 * s.fill_time ** 6) / area)
    fill = truth['t_inflation_end'] - truth['t_line_stretch']
    assert fill == pytest.approx(s.fill_time, abs=1e-6)
    t_f = truth['t_inflation_end']
    speed = np.hypot(series['vx'], series['vz'])
    # v_i: the canopy's speed where the drag law takes over (first grid time at or after t_f)
    switch = np.searchsorted(series['t'], t_f - 1e-9)
    assert series['t'][switch] - t_f < sim_mod.DT
    assert truth['v_i'] == series['canopy_speed'][switch]
    assert truth['v_i_payload'] == pytest.approx(np.interp(t_f, series['t'], speed), rel=1e-6)
    cos_theta = -np.interp(t_f, series['t'], series['vz']) / truth['v_i_payload']
    a = (p.weight * cos_theta - 0.5 * rho * area * truth['c_init'] * truth['v_i'] ** 2) / (
        p.payload_mass + rho * p.chute_air_volume)
    assert truth['delta_i'] == pytest.approx(p.canopy_diameter * abs(a) / truth['v_i'] ** 2)
    assert truth['peak_riser_load'] == series['tension'].max()
    # the recording lasts until the speed has settled within 1 % of V_T
    assert abs(speed[-1] / truth['v_terminal'] - 1) < 0.01
    assert series['t'][-1] > t_f + 1.5


@pytest.mark.parametrize('name', ['half_scale_c9', 'full_scale_cross'])
def test_drag_follows_the_papers_laws(drops, name):
    """
    Eq. 18 during inflation, Eq. 9 after it, within the fabric flutter.

    (and the payload/canopy speed difference the elastic riser allows).
    """
    d, s = drops[name], PRESETS[name]
    truth, series, p = d.truth, d.series, d.drop
    t = series['t']
    speed = np.hypot(series['vx'], series['vz'])
    drag = np.hypot(series['drag_x'], series['drag_z'])
    c = 2 * drag / (p.air_density * p.canopy_area * speed ** 2)
    after = t > truth['t_inflation_end'] + 0.3
    law = truth['c_init'] * (speed[after] / truth['v_i']) ** (truth['beta'] - 2)
    assert np.median(c[after] / law) == pytest.approx(1.0, abs=0.01)
    assert np.percentile(np.abs(c[after] / law - 1), 99) < 0.05
    during = (t > truth['t_line_stretch'] + 0.5 * s.fill_time) & (t < truth['t_inflation_end'])
    tau = t[during] - truth['t_line_stretch']
    area = c[during] * p.canopy_area
    # the canopy decelerates ahead of the payload whose speed is used here: a little below 1
    assert np.median(area / (s.b0 + s.b1 * tau ** 6)) == pytest.approx(1.0, abs=0.025)


# ---------------------------------------------------------------------------- sensors

@pytest.mark.parametrize('name', ['half_scale_c9', 'full_scale_navy'])
def test_sensor_streams(drops, name):
    d = drops[name]
    events = d.events()
    truth, p, s = d.truth, d.drop, PRESETS[name]
    stamps = [e.stamp for e in events]
    assert stamps == sorted(stamps)
    air = [e for e in events if isinstance(e, AirspeedSample)]
    cells = [e for e in events if isinstance(e, RiserLoadSample)]
    duration = stamps[-1] - stamps[0]
    assert len(air) / duration == pytest.approx(50, rel=0.02)
    assert {e.cell for e in cells} == {'r0', 'r1', 'r2', 'r3'}
    assert len(cells) / 4 / duration == pytest.approx(500, rel=0.01)
    assert all(e.frame_id == 'drop_level' and e.vy == 0.0 for e in air)
    t, total = cell_totals(events)
    # pre-line-stretch: near-zero load; single cells read noise and offset of both signs
    pre = total[t < truth['t_line_stretch'] - 0.01]
    assert len(pre) > 100 and np.abs(pre).max() < 0.01 * p.weight
    pre_cells = [e.tension for e in cells if e.stamp < truth['t_line_stretch'] - 0.01]
    assert min(pre_cells) < 0 < max(pre_cells)
    # steady descent: the cells carry the payload body's weight (the canopy's own is above them)
    end = total[t > t[-1] - 0.5]
    assert end.mean() == pytest.approx((p.payload_mass - s.canopy_mass) * STANDARD_GRAVITY,
                                       rel=0.01)
    assert 0.002 < end.std() / end.mean() < 0.03       # cell noise and flutter
    assert total.max() == pytest.approx(truth['peak_riser_load'], rel=0.05)
    # unequal shares
    last = [np.mean([e.tension for e in cells[-400:] if e.cell == c])
            for c in ('r0', 'r1', 'r2', 'r3')]
    assert max(last) / min(last) > 1.1
    # the airspeed sensor lags: just after t_f it still reads well above the true V_i
    speed = np.array([(e.stamp, math.hypot(e.vx, e.vz)) for e in air])
    near = speed[np.argmin(np.abs(speed[:, 0] - truth['t_inflation_end']))]
    assert near[1] > 1.05 * truth['v_i']
    final = speed[speed[:, 0] > speed[-1, 0] - 0.5, 1].mean()
    assert final == pytest.approx(truth['v_terminal'], rel=0.03)


def test_seeded_and_deterministic(drops):
    a = drops['half_scale_c9']
    b = simulate_drop('half_scale_c9', seed=0)
    assert a.messages == b.messages and a.truth == b.truth
    c = simulate_drop('half_scale_c9', seed=1)
    assert c.messages != a.messages
    for key in ('c_init', 'v_terminal', 't_line_stretch', 't_inflation_end'):
        assert c.truth[key] == a.truth[key]
    assert c.truth['v_i'] == pytest.approx(a.truth['v_i'], rel=0.01)


def test_events_are_what_the_recording_holds(drops, tmp_path):
    d = drops['half_scale_cross']
    rec = Recording(d.write(tmp_path / 'x.mcap'))
    assert list(rec.events()) == d.events()
    assert rec.truth() == d.truth
    assert rec.drop_parameters() == d.drop
    assert rec.metadata['simulation']['scenario'] == 'half_scale_cross'
    assert {'/truth/drag', '/truth/airspeed', '/truth/riser_load'} <= set(rec.channels)


# ---------------------------------------------------------------------------- committed files

@pytest.mark.parametrize('name', list(BAG_PRESETS))
def test_committed_bag_and_config_are_regenerated_exactly(drops, name, tmp_path):
    path = drops[name].write(tmp_path / f'{name}.mcap')
    committed = BAGS / f'{name}.mcap'
    assert committed.stat().st_size <= 5 * 2 ** 20
    assert path.read_bytes() == committed.read_bytes(), f'bags/{name}.mcap is stale: run make bags'
    params = write_params_file(drops[name].drop, tmp_path / f'{name}.yaml',
                               drops[name].field_parameters())
    assert params.read_text() == (CONFIG / f'{name}.yaml').read_text()


@pytest.mark.parametrize('name', list(FIELD_BAG_PRESETS))
def test_field_bag_config_gives_the_replay_its_inputs_and_the_true_wind(drops, name):
    values = yaml.safe_load((CONFIG / f'{name}.yaml').read_text())['/**']['ros__parameters']
    assert DropParameters.from_mapping(values) == drops[name].drop
    sensors = BAG_PRESETS[name].sensors
    assert (values['load_source'], values['speed_source']) == ('imu', 'gnss')
    assert values['wind_velocity'] == [sensors.wind[0], sensors.wind[1], 0.0] == [2.4, -3.2, 0.0]
    assert values['gnss_latency'] == 0.1 and values['imu_range'] == 16 * STANDARD_GRAVITY
    assert set(Recording(BAGS / f'{name}.mcap').channels) == {
        '/drop/imu', '/drop/gnss/velocity', '/truth/drag', '/truth/riser_load', '/truth/airspeed'}


def test_config_file_is_a_ros2_params_file():
    data = yaml.safe_load((CONFIG / 'half_scale_c9.yaml').read_text())
    values = data['/**']['ros__parameters']
    assert DropParameters.from_mapping(values) == PRESETS['half_scale_c9'].drop
    assert all(isinstance(v, float) for v in values.values())


# ---------------------------------------------------------------------------- inputs

def test_yaml_scenarios(tmp_path):
    scenario = load_scenario(str(CONFIG / 'half_scale_c9.yaml'))   # params file: defaults fill in
    assert scenario.drop == PRESETS['half_scale_c9'].drop
    assert scenario.c_init == pytest.approx(2 * scenario.drop.cd_steady)
    assert scenario.fill_time == pytest.approx(8 * 4.572 / scenario.release_speed)
    flat = tmp_path / 'mine.yaml'
    drop = {k: float(v) for k, v in scenario.drop.to_metadata().items()}
    flat.write_text(yaml.safe_dump({**drop, 'c_init': 2.5, 'fill_time': 1.0, 'name': 'mine'}))
    mine = load_scenario(str(flat))
    assert (mine.name, mine.c_init, mine.fill_time) == ('mine', 2.5, 1.0)
    assert simulate_drop(str(flat)).truth['c_init'] == 2.5
    bad = tmp_path / 'bad.yaml'
    bad.write_text(yaml.safe_dump({'payload_mass': -3}))
    with pytest.raises(ValueError, match='missing drop parameter'):
        load_scenario(str(bad))
    with pytest.raises(ValueError, match='neither a preset'):
        load_scenario('no_such_drop')


def test_scenario_validation():
    base = PRESETS['half_scale_c9']
    with pytest.raises(ValueError, match='fill_time'):
        type(base)(**{**base.__dict__, 'fill_time': 0.0})
    with pytest.raises(ValueError, match='canopy_mass'):
        type(base)(**{**base.__dict__, 'canopy_mass': 40.0})
    with pytest.raises(ValueError, match='terminal speed'):
        simulate_drop(type(base)(**{**base.__dict__, 'fill_time': 8.0}))


def test_calibrate_recovers_the_presets_fill_time():
    s = PRESETS['full_scale_cross']
    got = calibrate(s, s.paper['speed_ratio'], s.paper['delta_i'])
    # the preset's fill time was calibrated on speeds recorded one 0.5 ms step late
    assert got.fill_time == pytest.approx(s.fill_time, rel=3e-3)
    assert got.drop.chute_air_volume == pytest.approx(s.drop.chute_air_volume, rel=0.01)


def test_cli(tmp_path, capsys):
    out = tmp_path / 'c9.mcap'
    assert main(['simulate', 'half_scale_c9', '-o', str(out), '--seed', '3']) == 0
    assert 'c_init=3.17 beta=' in capsys.readouterr().out
    assert Recording(out).metadata['simulation']['seed'] == '3'
    assert main(['simulate', 'nonsense', '-o', str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'neither a preset' in err
    assert main(['simulate', '--all-presets', '--bags-dir', str(tmp_path / 'b'),
                 '--config-dir', str(tmp_path / 'c')]) == 0
    written = sorted(p.name for p in (tmp_path / 'b').iterdir())
    assert written == sorted(f'{n}.mcap' for n in BAG_PRESETS)
    assert 'imu_gnss_200hz.mcap' in written
    written = (tmp_path / 'c' / 'full_scale_navy.yaml').read_text()
    assert written == (CONFIG / 'full_scale_navy.yaml').read_text()
    assert sim_mod.T0_NS == 1_750_000_000 * 10 ** 9


# ---------------------------------------------------------------------------- fault injection

def test_fault_injection_drop(drops):
    faulty, clean = drops['fault_injection'], drops['full_scale_cross']
    assert faulty.truth == clean.truth and faulty.drop == clean.drop
    t_f = faulty.truth['t_inflation_end']
    assert set(faulty.faults) == {'dead_cell', 'cell_gap', 'airspeed_gap', 'spikes',
                                  'airspeed_clock_jump'}
    by_topic = {}
    for log_ns, stamp_ns, topic, values, _ in faulty.messages:
        by_topic.setdefault(topic, []).append(
            (log_ns * 1e-9, stamp_ns * 1e-9, values[0], values[2]))
    # the dead cell reads one constant from t_f + 1 s on, the others keep varying
    dead = np.array([z for log, _, _, z in by_topic['/drop/riser_load/r2'] if log >= t_f + 1.0])
    alive = np.array([z for log, _, _, z in by_topic['/drop/riser_load/r1'] if log >= t_f + 1.0])
    assert len(dead) > 500 and np.ptp(dead) == 0.0 and np.ptp(alive) > 5.0
    # 100 ms without any cell during inflation; 1 s without airspeed after t_f
    for topic in ('/drop/riser_load/r0', '/drop/riser_load/r3'):
        logs = np.array([m[0] for m in by_topic[topic]])
        assert not ((logs >= t_f - 0.6) & (logs < t_f - 0.5)).any()
        assert np.diff(logs).max() == pytest.approx(0.102, abs=0.002)
    air = np.array(by_topic['/drop/airspeed'])
    assert not ((air[:, 0] >= t_f + 0.5) & (air[:, 0] < t_f + 1.5)).any()
    # the airspeed clock jumps back 0.8 s at t_f + 2.5 s; log times stay true
    late = air[:, 0] >= t_f + 2.5
    assert np.allclose(air[late, 0] - air[late, 1], 0.8, atol=1e-8)
    assert np.allclose(air[~late, 0], air[~late, 1])
    # single-sample spikes: +8 W on cells, +25 m/s on the airspeed
    clean_air = {log * 1e-9: values[0] for log, _, topic, values, _ in clean.messages
                 if topic == '/drop/airspeed'}
    jumps = [vx - clean_air[log] for log, _, vx, _ in air if log in clean_air]
    assert sum(1 for j in jumps if j == pytest.approx(25.0)) == 3
    assert faulty.faults['spikes'].count('/drop/riser_load/') == 6


def test_fault_injection_recording(tmp_path, drops):
    rec = Recording(drops['fault_injection'].write(tmp_path / 'f.mcap'))
    assert rec.metadata['faults'] == drops['fault_injection'].faults
    air = [e.stamp for e in rec.events() if isinstance(e, AirspeedSample)]
    assert min(np.diff(air)) == pytest.approx(-0.78, abs=0.01)    # stamps as recorded
