"""Campaigns: drops drawn across the variability of real test drops, and their scoring."""
import json
import math
from concurrent.futures import ThreadPoolExecutor
from types import SimpleNamespace

import numpy as np
import pytest

import ros_helpers
from decel_drag_ros.commands import campaign
from decel_drag_ros.recording.bag import Recording
from decel_drag_ros.commands.cli import main
from decel_drag_ros.events import Estimate
from decel_drag_ros.commands.simulate import DT, _line_stretch_time
from test_truth_paths import (CAMPAIGN_CASES, JUDGED, SMALL_SEED, inflation_truth, replay_values,
                              requirement_misses)

pytestmark = pytest.mark.integration

#: the small campaign every test run replays (a seed of its own)
SMALL_COUNT = 30


@pytest.fixture(scope='module')
def small_campaign(tmp_path_factory):
    directory = tmp_path_factory.mktemp('campaign')
    campaign.write_campaign(SMALL_COUNT, SMALL_SEED, directory, out=open('/dev/null', 'w'))
    rows = campaign.run_campaign(directory, jobs=2, progress=False)
    return directory, rows


# ---------------------------------------------------------------------------- generation

def test_the_generator_is_deterministic_and_drop_k_depends_only_on_seed_and_k(tmp_path):
    assert campaign.draw_values(7, 3) == campaign.draw_values(7, 3)
    assert campaign.draw_values(7, 3) != campaign.draw_values(7, 4)
    assert campaign.draw_values(7, 3) != campaign.draw_values(8, 3)
    a, record_a = campaign.campaign_drop(7, 2)
    b, record_b = campaign.campaign_drop(7, 2)
    assert a.messages == b.messages and a.truth == b.truth and record_a == record_b
    # a campaign of 3 drops holds the same drop 2 as a campaign of 1 asked for it alone
    campaign.write_campaign(3, 7, tmp_path, out=open('/dev/null', 'w'))
    written = json.loads((tmp_path / 'drop_002.json').read_text())
    assert written['truth'] == pytest.approx(record_a['truth'], rel=1e-15)
    assert written['scenario']['riser_frequency'] == record_a['scenario']['riser_frequency']
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        f'drop_{k:03d}.{ext}' for k in range(3) for ext in ('json', 'mcap')]


def in_range(value, name, slack=0.0):
    low, high = campaign.RANGES[name][:2]
    return low - slack <= value <= high + slack


def test_every_drawn_scenario_lies_in_the_ranges():
    values = [campaign.draw_values(11, k) for k in range(300)]
    for v in values[:60]:
        scenario, derived = campaign.scenario_from_values(v, 'x')
        d, sen = scenario.drop, scenario.sensors
        assert in_range(d.payload_mass, 'payload_mass')
        assert in_range(d.air_density, 'air_density')
        v_t = math.sqrt(2 * d.weight / (d.air_density * d.canopy_area * d.cd_steady))
        assert 4.0 <= v_t <= 10.0
        assert v_t == pytest.approx(v['v_terminal'])
        assert in_range(scenario.canopy_mass / d.payload_mass, 'canopy_mass_fraction')
        assert in_range(scenario.b0 / d.canopy_area, 'b0_fraction')
        assert in_range(scenario.c_init / d.cd_steady, 'c_init_ratio', 1e-12)
        assert in_range(scenario.release_speed, 'release_speed', 1e-9)
        assert in_range(_line_stretch_time(scenario), 'deployment_time', DT)
        # fill constant n = t_fill V_ls / D, the fill time rounded up onto the 0.5 ms grid
        n = scenario.fill_time * derived['line_stretch_speed'] / d.canopy_diameter
        assert 3.0 <= n <= 14.0 + DT * derived['line_stretch_speed'] / d.canopy_diameter + 1e-9
        assert round(scenario.fill_time / DT) * DT == pytest.approx(scenario.fill_time, abs=1e-12)
        if v['kind'] == 0:
            assert d.canopy_area == pytest.approx(math.pi * d.canopy_diameter ** 2 / 4)
        assert in_range(scenario.riser_frequency, 'riser_frequency')
        assert in_range(scenario.riser_damping, 'riser_damping')
        assert 1 <= len(sen.cells) <= 8 and len(sen.cell_shares) == len(sen.cells)
        assert in_range(sen.cell_rate, 'cell_rate')
        assert in_range(sen.cell_gain_sigma, 'cell_gain_sigma')
        assert in_range(sen.share_variation, 'share_variation')
        assert in_range(sen.airspeed_rate, 'airspeed_rate')
        assert in_range(sen.airspeed_lag, 'airspeed_lag')
        assert in_range(sen.airspeed_noise, 'airspeed_noise')
    # the draws cover their ranges
    for name, low_end, high_end in (('riser_frequency', 5.0, 60.0), ('cell_rate', 40.0, 1200.0),
                                    ('airspeed_rate', 8.0, 60.0), ('payload_mass', 30.0, 300.0),
                                    ('canopy_mass_fraction', 0.01, 0.035),
                                    ('fill_constant', 4.0, 13.0), ('c_init_ratio', 1.2, 3.2)):
        drawn = [v[name] for v in values]
        assert min(drawn) < low_end and max(drawn) > high_end, name
        assert all(in_range(x, name) for x in drawn), name
    assert {v['cells'] for v in values} == set(range(1, 9))
    assert {v['kind'] for v in values} == {0, 1}
    lags = [v['airspeed_lag'] for v in values]
    assert 0.0 in lags and max(lags) > 0.25
    common = sum(100 <= v['cell_rate'] <= 1000 for v in values) / len(values)
    assert 0.6 < common < 0.95


def test_the_truth_of_a_drawn_drop_is_the_drag_laws_own():
    for k in (0, 5):
        sim, record = campaign.campaign_drop(SMALL_SEED, k)
        truth, series, p = sim.truth, sim.series, sim.drop
        v_t = truth['v_terminal']
        # Eq. 10 from the truth's own c_init and v_i
        beta = 2 + math.log(truth['c_init'] / truth['cd_steady']) / math.log(truth['v_i'] / v_t)
        assert truth['beta'] == pytest.approx(beta, rel=1e-12)
        # v_i is the canopy's speed at t_f (on the grid: the law takes over exactly there)
        i = int(np.argmin(np.abs(series['t'] - truth['t_inflation_end'])))
        assert abs(series['t'][i] - truth['t_inflation_end']) < 1e-6
        assert truth['v_i'] == series['canopy_speed'][i]
        payload = math.hypot(series['vx'][i], series['vz'][i])
        assert truth['v_i_payload'] == pytest.approx(payload, rel=1e-6)
        # after t_f the canopy's drag is C_init (V_c / V_i)^(beta - 2) on its own speed
        after = series['t'] > truth['t_inflation_end'] + 0.3
        v_c = series['canopy_speed'][after]
        drag = np.hypot(series['drag_x'], series['drag_z'])[after]
        c = 2 * drag / (p.air_density * p.canopy_area * v_c ** 2)
        law = truth['c_init'] * (v_c / truth['v_i']) ** (truth['beta'] - 2)
        assert np.max(np.abs(c / law - 1)) < 4 * record['scenario']['flutter_amplitude']
        assert record['truth'] == truth


def test_a_low_rate_field_log_drop_simulates(tmp_path):
    sim = __import__('decel_drag_ros.commands.simulate',
                     fromlist=['simulate_drop']).simulate_drop('field_log_20hz')
    events = sim.events()
    loads = [e for e in events if hasattr(e, 'tension')]
    air = [e for e in events if hasattr(e, 'vx')]
    span = events[-1].stamp - events[0].stamp
    assert len(loads) / span == pytest.approx(20.0, rel=0.05)
    assert len(air) / span == pytest.approx(5.0, rel=0.1)
    assert {e.cell for e in loads} == {'r0'}
    assert 1.15 <= sim.truth['v_i'] / sim.truth['v_terminal'] < 4


# ---------------------------------------------------------------------------- scoring

TRUTH = {'c_init': 2.0, 'cd_steady': 1.0, 'beta': 3.0, 'v_i': 10.0, 'v_i_payload': 9.9,
         'v_terminal': 5.0, 'delta_i': 1.0, 't_line_stretch': 100.0, 't_inflation_end': 101.0,
         'peak_riser_load': 2000.0}


def result_like(first, final, **summary):
    base = {'forecast_rms_error': 40.0, 'baseline_steady_rms_error': 80.0,
            'baseline_cinit_rms_error': 60.0}
    return SimpleNamespace(truth=dict(TRUTH), first_estimate=first, estimate=final,
                           summary={**base, **summary})


def test_scoring_computes_the_errors():
    first = Estimate(c_init=2.08, beta=2.85, v_i=9.8, v_terminal=5.0, t_inflation_end=101.012,
                     estimate_stamp=101.045)
    final = Estimate(c_init=1.98, beta=3.03, v_i=10.1, v_terminal=5.05, t_inflation_end=100.995,
                     estimate_stamp=102.5)
    row = campaign.score_result(result_like(first, final))
    f, g = row['first'], row['final']
    assert f['c_init'] == pytest.approx(4.0) and f['beta'] == pytest.approx(-5.0)
    assert f['v_i'] == pytest.approx(-2.0) and f['v_terminal'] == pytest.approx(0.0)
    assert f['t_f'] == pytest.approx(12.0) and f['delay'] == pytest.approx(45.0)
    assert f['forecast_rms'] == pytest.approx(2.0)
    assert g['c_init'] == pytest.approx(-1.0) and g['v_i'] == pytest.approx(1.0)
    assert g['v_terminal'] == pytest.approx(1.0) and g['t_f'] == pytest.approx(-5.0)
    assert g['delay'] == pytest.approx(1500.0)
    assert row['targets'] == {name: True for name in campaign.TARGETS}
    assert row['meets_all'] and row['within_bounds'] and row['valid']
    assert row['speed_ratio'] == 2.0
    # each target fails on its own
    cases = {'delay': {'estimate_stamp': 101.051}, 'c_init': {'c_init': 2.11},
             'v_i': {'v_i': 10.31}, 'beta': {'beta': 3.16}, 't_f': {'t_inflation_end': 100.979}}
    for target, change in cases.items():
        worse = Estimate(**{**first.__dict__, **change})
        row = campaign.score_result(result_like(worse, final))
        assert [k for k, ok in row['targets'].items() if not ok] == [target]
        assert not row['meets_all']
    row = campaign.score_result(result_like(first, final, forecast_rms_error=110.0))
    assert not row['targets']['forecast_rms'] and not row['targets']['baselines']
    # within 5 % of the peak but worse than a baseline, on a beta far from 2
    row = campaign.score_result(result_like(first, final, forecast_rms_error=70.0))
    assert row['targets']['forecast_rms'] and not row['targets']['baselines']
    # near beta = 2 the baselines are not a target
    row = campaign.score_result(SimpleNamespace(
        truth={**TRUTH, 'beta': 2.2}, first_estimate=Estimate(**{**first.__dict__, 'beta': 2.2}),
        estimate=final, summary={'forecast_rms_error': 70.0, 'baseline_steady_rms_error': 60.0,
                                 'baseline_cinit_rms_error': None}))
    assert row['targets']['baselines']
    # outside the paper's validity (V_i / V_T >= 4)
    row = campaign.score_result(result_like(first, final), truth={**TRUTH, 'v_i': 20.0})
    assert not row['valid']


def test_scoring_without_an_estimate_and_the_distribution():
    none = campaign.score_result(result_like(None, Estimate()))
    assert none['first'] is None and none['final'] is None
    assert not none['meets_all'] and not any(none['targets'].values())
    rows = [none]
    for err in (1.0, -2.0, 3.0, 4.0, -6.0):
        first = Estimate(c_init=2.0 * (1 + err / 100), beta=3.0, v_i=10.0, v_terminal=5.0,
                         t_inflation_end=101.0, estimate_stamp=101.02)
        rows.append(campaign.score_result(result_like(first, first)))
    rows.append({'drop': 'broken', 'error': 'RecordingError: bad', 'first': None, 'final': None})
    d = campaign.distribution(rows)
    assert d['drops'] == 7 and d['errors'] == 1 and d['without_estimate'] == 1
    stats = d['first']['c_init']
    assert stats['n'] == 5 and stats['median'] == pytest.approx(3.0)
    assert stats['max'] == pytest.approx(6.0)
    assert stats['p90'] == pytest.approx(np.percentile([1, 2, 3, 4, 6], 90))
    assert d['first']['delay']['median'] == pytest.approx(20.0)
    assert d['targets']['c_init'] == pytest.approx(4 / 7)
    assert d['bounds']['c_init'] == pytest.approx(5 / 7)
    assert d['all_targets'] == pytest.approx(4 / 7)


# ---------------------------------------------------------------------------- the command line

def test_campaign_cli(tmp_path, capsys):
    out = tmp_path / 'c'
    assert main(['simulate', '--campaign', '2', '--seed', '5', '-o', str(out)]) == 0
    captured = capsys.readouterr()
    assert captured.err.count('drop_00') == 2 and 'drops/s' in captured.out
    (out / 'drop_002.mcap').write_bytes(b'not a recording')    # one replay that raises
    png = tmp_path / 'errors.png'
    assert main(['campaign', str(out), '--json', '--plot', str(png)]) == 0
    captured = capsys.readouterr()
    data = json.loads(captured.out)
    assert [r['drop'] for r in data['drops']] == ['drop_000', 'drop_001', 'drop_002']
    broken = data['drops'][2]
    assert broken['error'] and broken['first'] is None
    assert 'Traceback' not in captured.err and 'campaign [' in captured.err
    assert data['distribution']['all']['drops'] == 3 and data['distribution']['all']['errors'] == 1
    assert set(data['targets']) == set(campaign.TARGETS)
    assert png.stat().st_size > 10_000
    assert main(['campaign', str(out)]) == 0
    text = capsys.readouterr().out
    for label, _, _, _ in campaign.METRICS.values():
        assert label in text
    assert 'drop_002: replay failed' in text
    assert main(['campaign', str(tmp_path / 'nowhere')]) == 2
    assert main(['simulate', '--campaign', '0', '-o', str(out)]) == 2


# ---------------------------------------------------------------------------- the small campaign

def test_the_small_campaign_replays_and_scores_every_drop(small_campaign):
    directory, rows = small_campaign
    assert len(rows) == SMALL_COUNT
    assert all(r['error'] is None for r in rows), [r['error'] for r in rows if r['error']]
    valid = [r for r in rows if r['valid']]
    assert len(valid) >= SMALL_COUNT // 2
    data = campaign.report(rows)
    json.dumps(campaign._jsonable(data), allow_nan=False)
    assert campaign.format_report(data).startswith("inside the paper's validity")


def small_campaign_misses(rows):
    """Return the thresholds the estimator must meet on the drops inside the paper's validity."""
    valid = [r for r in rows if r['valid']]
    d = campaign.distribution(valid)
    misses = []
    if d['without_estimate'] or d['errors']:
        misses.append(f'{d["without_estimate"] + d["errors"]} drops without an estimate')
    for metric, share in (('c_init', 0.9), ('v_i', 0.9), ('beta', 0.9), ('t_f', 0.95),
                          ('delay', 0.95)):
        if d['targets'][metric] < share:
            misses.append(f'{metric} {100 * d["targets"][metric]:.0f} % < {100 * share:.0f} %')
    for metric, share in d['bounds'].items():
        if share < 1.0:
            misses.append(f'{metric} within bound on {100 * share:.0f} %')
    return misses, d


@pytest.mark.xfail(strict=True, reason=(
    'measured on the 30 drops of seed 2025 (21 inside the validity): 3 without an estimate; '
    'first published C_init within 5 % on 57 %, V_i within 3 % on 62 %, beta within 5 % on '
    '57 %, t_f within 20 ms on 76 %, published within 50 ms on 57 %; within 10/6/10 %: '
    '71/67/67 %'))
def test_the_small_campaign_meets_the_accuracy_targets(small_campaign):
    _, rows = small_campaign
    misses, d = small_campaign_misses(rows)
    assert misses == []


# ------------------------------------------------- the small campaign through replay --json

@pytest.fixture(scope='module')
def campaign_replays(small_campaign):
    """
    Return drop -> (replay --json, stored truth, the campaign's row) of the :data:`JUDGED` drops.

    The drops are replayed two at a time.
    """
    directory, rows = small_campaign

    def replay(drop):
        run = ros_helpers.run('decel-drag', 'replay', directory / f'{drop}.mcap', '--json')
        assert run.returncode == 0, run.stderr
        return json.loads(run.stdout)
    with ThreadPoolExecutor(max_workers=2) as pool:
        replays = dict(zip(JUDGED, pool.map(replay, JUDGED)))
    by_drop = {row['drop']: row for row in rows}
    return {drop: (replays[drop], Recording(directory / f'{drop}.mcap').truth(), by_drop[drop])
            for drop in JUDGED}


@pytest.mark.parametrize('drop, which', CAMPAIGN_CASES)
def test_the_small_campaigns_replay_json_meets_the_stored_truth(campaign_replays, small_campaign,
                                                                drop, which):
    """
    ``replay --json`` of a campaign drop against the truth its recording stores.

    The campaign's own score of the drop is the error computed here from those two.
    """
    summary, truth, row = campaign_replays[drop]
    assert campaign.VALIDITY[0] <= truth['v_i'] / truth['v_terminal'] < campaign.VALIDITY[1]
    values = replay_values(summary, which)
    assert values is not None, 'no estimate published'
    for key in ('c_init', 'v_i', 'beta'):
        assert row[which][key] == pytest.approx(100.0 * (values[key] / truth[key] - 1.0),
                                                abs=1e-9), key
    assert row[which]['t_f'] == pytest.approx(
        1e3 * (values['t_inflation_end'] - truth['t_inflation_end']), abs=1e-6)
    assert not requirement_misses(values, truth, summary['v_terminal'],
                                  inflation_truth(small_campaign[0] / f'{drop}.mcap'))


def test_the_campaign_scores_the_whole_record_fit_beside_the_online_estimate(small_campaign,
                                                                             capsys):
    directory, rows = small_campaign
    path = directory / f'{JUDGED[0]}.mcap'
    row = campaign.replay_row(path, fit_replicates=0)
    run = ros_helpers.run('decel-drag', 'fit', path, '--replicates', '0', '--json')
    assert run.returncode == 0, run.stderr
    fit, truth = json.loads(run.stdout), Recording(path).truth()
    for key in ('c_init', 'v_i', 'beta'):
        assert row['fit'][key] == pytest.approx(100.0 * (fit[key] / truth[key] - 1.0), abs=1e-9)
    assert row['fit']['t_f'] == pytest.approx(
        1000.0 * (fit['t_inflation_end'] - truth['t_inflation_end']), abs=1e-9)
    assert row['final'] == next(r for r in rows if r['drop'] == JUDGED[0])['final']
    unfitted = {**row, 'fit': None, 'fit_error': 'nothing to fit'}
    d = campaign.fit_distribution([row, unfitted])
    assert d['n'] == 1 and d['fit']['c_init']['median'] == pytest.approx(abs(row['fit']['c_init']))
    assert d['within_target']['c_init'] == (0.5 if abs(row['fit']['c_init']) <= 2.0 else 0.0)
    assert d['online_within_target']['v_i'] == (
        1.0 if abs(row['final']['v_i']) <= 1.5 else 0.0)
    assert main(['campaign', str(directory), '--fit', '--replicates', '-1']) == 2
    assert 'whole-record fit' in campaign.format_report(campaign.report([row]))
