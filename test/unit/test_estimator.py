"""
The online estimator and its pieces.

Config validation, cell sums, speed fusion, and the accuracy targets on every preset drop of the
rich simulator (truth from the simulator).
"""
import math

import numpy as np
import pytest

from decel_drag_ros.drop import STANDARD_GRAVITY, DropParameters
from decel_drag_ros.estimation.estimator import DropEstimator, EstimatorConfig
from decel_drag_ros.events import DiagnosticsOutput, DragOutput, ForecastOutput
from decel_drag_ros.estimation.fusion import RiserSum, SpeedFusion, uniform_lag_filter
from decel_drag_ros.sim.presets import ALL_PRESETS
from decel_drag_ros.commands.simulate import simulate_drop
from test_truth_paths import DRAG_AREA, T_F, inflation_areas

pytestmark = pytest.mark.unit

DROP = DropParameters(payload_mass=45.4, canopy_area=9.6, canopy_diameter=3.5,
                      chute_air_volume=3.0, cd_steady=0.8, air_density=1.1868)


# ----------------------------------------------------------------------------- config

@pytest.mark.parametrize('name, value', [('forecast_period', 0.1), ('forecast_period', 0.0),
                                         ('stale_timeout', -1.0), ('max_load', math.nan),
                                         ('dead_cell_samples', 2.5), ('riser_cells', 'r0')])
def test_config_rejects_bad_values_naming_them(name, value):
    with pytest.raises(ValueError, match=name):
        EstimatorConfig(**{name: value})


def test_config_defaults_forecast_at_least_20_hz():
    cfg = EstimatorConfig(riser_cells=['r0', 'r1'])
    assert cfg.forecast_period <= 0.05
    assert cfg.riser_cells == ('r0', 'r1')


# ----------------------------------------------------------------------------- pieces

def _collector():
    totals, faults = [], []
    return totals, faults, RiserSum((), 0.0018, 445.0, 1.0, 25, 0.05,
                                    lambda t, f: totals.append((t, f)),
                                    lambda *a: faults.append(a))


def test_riser_sum_adds_cells_at_matching_jittered_stamps():
    totals, _, rs = _collector()
    for k in range(10):
        t = 1.0 + 0.002 * k
        for j, cell in enumerate(('r0', 'r1', 'r2')):
            rs.add(cell, t + 1e-5 * (j - 1), 100.0 + k + 10 * j)
    rs.flush()
    assert len(totals) == 10
    assert [round(f, 9) for _, f in totals] == [330.0 + 3 * k for k in range(10)]
    assert totals[3][0] == pytest.approx(1.006, abs=1e-9)


def test_riser_sum_carries_a_missing_cell_and_replaces_a_single_spike():
    totals, faults, rs = _collector()
    for k in range(6):
        t = 1.0 + 0.002 * k
        rs.add('r0', t, 100.0)
        if k != 3:                                        # r1 misses one sample
            rs.add('r1', t, 5000.0 if k == 4 else 50.0)   # and spikes once
    rs.flush()
    assert [f for _, f in totals] == [150.0] * 6
    assert [f[0] for f in faults] == ['r1'] and 'spike' in faults[0][1]


def test_riser_sum_restores_a_dead_cell_from_its_share():
    totals, faults, rs = _collector()
    for k in range(400):
        t = 1.0 + 0.002 * k
        load = 400.0 + 5.0 * k                            # the total rises
        rs.add('r0', t, 0.75 * load)
        rs.add('r1', t, 0.25 * load if k < 200 else 0.0)  # r1 dies at k = 200 (stuck at 0)
    rs.flush()
    assert rs.dead_cells() == ['r1'] and 'dead cell' in faults[0][1]
    t_last, f_last = totals[-1]
    assert f_last == pytest.approx(400.0 + 5.0 * 399, rel=0.03)


@pytest.mark.parametrize('tau', [0.001, 0.02, 0.15, 0.4])
def test_lag_filter_is_the_first_order_recursion(tau):
    x = np.cumsum(np.random.default_rng(3).normal(size=3000))
    r = math.exp(-0.002 / tau)
    ref = np.empty_like(x)
    y = x[0]
    for k, xk in enumerate(x):   # y[n] = r y[n-1] + (1 - r) x[n], at rest at x[0]
        y = r * y + (1.0 - r) * xk
        ref[k] = y
    np.testing.assert_allclose(uniform_lag_filter(x, tau, 0.002), ref, rtol=0, atol=1e-9)
    # one signal per row: each row filtered on its own
    both = uniform_lag_filter(np.vstack([x, 2.0 * x]), tau, 0.002)
    np.testing.assert_allclose(both, np.vstack([ref, 2.0 * ref]), rtol=0, atol=1e-9)


def _lagged_drop(lag=0.12, m=50.0, dt=0.002):
    """
    Return a synthetic deceleration a = -F/m_p and a sensor with a first-order lag.

    The payload is m_p = m / 1.02 (a canopy of 2 % of m), the sensor 10 x slower.
    """
    t = np.arange(0.0, 1.4, dt)
    load = np.where(t > 0.8, 2000.0 * np.sin(np.clip((t - 0.8) / 0.8, 0, 1) * math.pi), 0.0)
    m_p = m / 1.02
    a = -load / m_p
    v = 50.0 + np.concatenate([[0.0], np.cumsum(0.5 * (a[1:] + a[:-1]) * dt)])
    fusion = SpeedFusion(m)
    sensor = uniform_lag_filter(v, lag, dt)
    for k, tk in enumerate(t):
        if k % 10 == 0:
            fusion.airspeed(tk, sensor[k], 0.0)
        fusion.load(tk, load[k] + m_p * STANDARD_GRAVITY)   # theta = 0: g cos(theta) = g
    return t, v, load, fusion


def test_coarse_to_fine_lag_search_beats_the_full_grid_optimum():
    t, v, load, fusion = _lagged_drop(lag=0.137)
    # every candidate lag on its own, as a brute force, on the arrays anchor(0) fits
    lt = np.asarray(fusion.t)
    args = (np.asarray(fusion.at), np.asarray(fusion.av), lt, np.asarray(fusion.ig),
            np.asarray(fusion.if_), None, (lt[-1] - lt[0]) / (len(lt) - 1), True, None)
    brute = min((fusion._fit_lag_grid(np.array([tau]), *args) for tau in fusion.lags),
                key=lambda fit: fit[0])
    rms = fusion.anchor(0.0, fit_lag=True, fit_scale=True)
    # the search ends between the grid's lags, at least as good as the best of them
    assert abs(fusion.lag - brute[1]) <= 0.005 and abs(fusion.lag - 0.137) <= 0.001
    assert rms <= math.sqrt(brute[0] / len(fusion.at)) * (1.0 + 1e-9)


def test_speed_and_load_at_a_past_time_are_interpolated():
    t, v, load, fusion = _lagged_drop()
    weight = 50.0 / 1.02 * STANDARD_GRAVITY       # the payload's, which the riser carries
    fusion.anchor(0.0, fit_lag=True, fit_scale=True)
    for back in (0.0031, 0.0107, 0.0302):   # an airspeed sample merged behind the loads
        when = t[-1] - back
        assert fusion.speed_at(when) == pytest.approx(np.interp(when, t, v), abs=0.02)
        assert fusion.load_at(when) == pytest.approx(
            np.interp(when, t, load) + weight, rel=1e-9)
    # after the last sample the load is extrapolated with its recent slope
    slope = (load[-1] - load[-6]) / (t[-1] - t[-6])
    assert fusion.load_at(t[-1] + 0.004) == pytest.approx(
        load[-1] + weight + 0.004 * slope, rel=1e-9)


def test_speed_fusion_fits_the_sensor_lag_and_leads_the_sensor():
    """A synthetic deceleration seen by a sensor with a 0.12 s first-order lag."""
    t, v, _, fusion = _lagged_drop(lag=0.12)
    sensor = uniform_lag_filter(v, 0.12, 0.002)
    fusion.anchor(0.0, fit_lag=True, fit_scale=True)
    assert fusion.lag == pytest.approx(0.12, abs=0.006)
    assert fusion.speed == pytest.approx(v[-1], abs=0.1)
    assert abs(sensor[-1] - v[-1]) > 2.0          # the raw sensor is still far behind


# ----------------------------------------------------------------------------- presets

def _replay(sim, **config):
    est = DropEstimator(sim.drop, EstimatorConfig(**config))
    outputs = []
    for e in sim.events():
        outputs.extend(est.push(e))
    return est, outputs


@pytest.fixture(scope='module')
def preset_runs():
    return {name: (sim, *_replay(sim)) for name in ALL_PRESETS
            for sim in [simulate_drop(name, seed=0)]}


def _finite_outputs(outputs):
    for out in outputs:
        if isinstance(out, DragOutput):
            assert all(math.isfinite(x) for x in out[1:4])
        elif isinstance(out, ForecastOutput):
            assert np.isfinite(out.points).all() and np.isfinite(out.downrange).all()
        else:
            assert isinstance(out, DiagnosticsOutput)


@pytest.mark.parametrize('name', list(ALL_PRESETS))
def test_preset_timing_targets(preset_runs, name):
    """t_inflation_end within 20 ms; estimate published <= 50 ms after the true t_f; V_T 2 %."""
    sim, est, outputs = preset_runs[name]
    truth, e = sim.truth, est.estimate
    assert e.t_inflation_end == pytest.approx(truth['t_inflation_end'], abs=0.020)
    assert 0.0 <= e.estimate_stamp - truth['t_inflation_end'] <= 0.050
    assert e.v_terminal == pytest.approx(truth['v_terminal'], rel=0.02)
    assert e.t_line_stretch == pytest.approx(truth['t_line_stretch'], abs=0.005)
    assert e.phase in ('deceleration', 'terminal')
    _finite_outputs(outputs)


@pytest.mark.parametrize('name', list(ALL_PRESETS))
def test_preset_forecasts_at_20_hz_to_terminal_speed(preset_runs, name):
    sim, est, outputs = preset_runs[name]
    stamps = [o.stamp for o in outputs if isinstance(o, ForecastOutput)]
    assert est.first_forecast is not None and stamps[0] == est.first_forecast.stamp
    assert np.max(np.diff(stamps)) <= 0.05 + 0.004   # first input at or after each period
    last = est.first_forecast.points
    assert abs(last[-1, 1] - est.v_terminal) <= 0.011 * est.v_terminal   # ends within 1 % of V_T
    drags = [o for o in outputs if isinstance(o, DragOutput)]
    assert drags and all(o.stamp >= est.estimate.t_line_stretch for o in drags)


@pytest.mark.parametrize('name', list(ALL_PRESETS))
def test_preset_drag_law_targets(preset_runs, name):
    """
    The refined estimate at the requirements.

    C_init within 5 %, V_i within 3 %, beta within 5 %, delta(t_i) within C_init's 5 % (delta_i = D
    a_i / V_i^2 with a_i proportional to C_init V_i^2: it carries C_init's error). Eq. 18's law
    against the simulator's by its two drag areas, b0 and b0 + b1 t_fill^6, at C_init's 5 %
    (the rule of ``test_truth_paths``).
    """
    sim, est, _ = preset_runs[name]
    truth, e = sim.truth, est.estimate
    assert e.c_init == pytest.approx(truth['c_init'], rel=0.05)
    assert e.v_i == pytest.approx(truth['v_i'], rel=0.03)
    assert e.beta == pytest.approx(truth['beta'], rel=0.05)
    assert e.delta_i == pytest.approx(truth['delta_i'], rel=0.05)
    scenario = sim.scenario                       # the simulator's own Eq. 18 inflation
    areas = inflation_areas(e.b0, e.b1, e.fill_time)
    true = inflation_areas(scenario.b0, scenario.b1, scenario.fill_time)
    for key, area in areas.items():
        assert area == pytest.approx(true[key], rel=DRAG_AREA), key
    assert e.fill_time == pytest.approx(scenario.fill_time, abs=T_F)
    assert set(e.checks) >= {'v_i_above_v_terminal', 'c_init_positive', 'speed_ratio_below_4',
                             'delta_i_below_1'}


#: drops of unseen seeds where the estimator misses a requirement today: (seed, preset) -> the
#: measured miss (strict expected failures: a fix makes them pass and the mark must go)
UNSEEN_MISSES = {
    (1, 'half_scale_c9'): 'measured: first C_init +9.5 %, first V_i -5.5 %, first beta +21.3 %, '
                          'final beta +10.3 %',
    (1, 'fault_injection'): 'measured: first C_init +8.2 %, first V_i -3.8 %, first beta +8.7 %',
    (2, 'half_scale_cross'): 'measured: first C_init +6.4 %, first V_i -4.0 %, '
                             'first beta +11.3 %, final beta +7.3 %',
    (2, 'half_scale_c9'): 'measured: first beta +9.9 %, final V_i -3.3 %, final beta +11.2 %',
    (2, 'fault_injection'): 'measured: first C_init +10.4 %, first V_i -5.7 %, '
                            'first beta +11.5 %',
}


def _unseen(seed, name):
    miss = UNSEEN_MISSES.get((seed, name))
    marks = [pytest.mark.xfail(strict=True, reason=miss)] if miss else []
    return pytest.param(seed, name, marks=marks, id=f'{seed}-{name}')


@pytest.mark.parametrize('seed, name', [_unseen(seed, name) for seed in (1, 2)
                                        for name in ALL_PRESETS])
def test_unseen_seeds_first_published_and_final_estimates(seed, name):
    """
    Other seeds (unseen flutter, shares, sensor errors), at the requirement tolerances.

    The first published estimate (what a range engineer acts on) and the final one within C_init 5
    %, V_i 3 %, beta 5 %; t_f within 20 ms; published at most 50 ms after the true t_f.
    """
    sim = simulate_drop(name, seed=seed)
    truth = sim.truth
    est = DropEstimator(sim.drop)
    for sample in sim.events():
        est.push(sample)
    first, final = est.first_estimate, est.estimate
    assert first is not None
    assert first.t_inflation_end == pytest.approx(truth['t_inflation_end'], abs=0.020)
    assert 0.0 <= first.estimate_stamp - truth['t_inflation_end'] <= 0.050
    for e in (first, final):
        assert (abs(e.c_init / truth['c_init'] - 1) <= 0.05
                and abs(e.v_i / truth['v_i'] - 1) <= 0.03
                and abs(e.beta / truth['beta'] - 1) <= 0.05), (
            f'C_init {e.c_init / truth["c_init"] - 1:+.1%}, V_i {e.v_i / truth["v_i"] - 1:+.1%}, '
            f'beta {e.beta / truth["beta"] - 1:+.1%}')


@pytest.mark.parametrize('name', ['half_scale_c9', 'full_scale_navy', 'half_scale_cross'])
def test_a_known_airspeed_lag_makes_the_first_estimate_accurate(name):
    """
    With the sensor's time constant given, the first published estimate needs no refinement.

    The time constant is the simulator's 0.15 s; C_init and beta within 5 %, V_i within 3 %.
    """
    sim = simulate_drop(name, seed=0)
    truth = sim.truth

    def first_estimate(config):
        est = DropEstimator(sim.drop, config)
        for sample in sim.events():
            est.push(sample)
            if est.estimate.estimate_stamp is not None:
                return est.estimate.c_init, est.estimate.beta, est.estimate.v_i

    known = first_estimate(EstimatorConfig(airspeed_lag=0.15))
    error = [abs(x / truth[k] - 1.0) for x, k in zip(known, ('c_init', 'beta', 'v_i'))]
    assert error[0] <= 0.05 and error[1] <= 0.05 and error[2] <= 0.03, error
    with pytest.raises(ValueError, match='airspeed_lag'):
        EstimatorConfig(airspeed_lag=-0.1)


def test_observer_sees_every_total_with_the_fused_speed():
    sim = simulate_drop('half_scale_cross', seed=0)
    seen = []
    est = DropEstimator(sim.drop, observer=lambda t, f, v: seen.append((t, f, v)))
    events = sim.events()
    for e in events:
        est.push(e)
    n_cells = len(sim.scenario.sensors.cells)
    n_riser = sum(1 for e in events if hasattr(e, 'tension'))
    assert len(seen) == pytest.approx(n_riser / n_cells, abs=2)
    t, f, v = np.array(seen).T
    assert np.all(np.diff(t) > 0)
    finite = np.isfinite(v)
    assert finite[len(v) // 10:].all()
    true_v = np.hypot(sim.series['vx'], sim.series['vz'])
    late = t > sim.truth['t_inflation_end'] + 1.0
    ref = np.interp(t[late], sim.series['t'], true_v)
    assert np.max(np.abs(v[late] - ref) / ref) < 0.08   # measured 7.4 % (airspeed gain bias)


@pytest.mark.parametrize('k', [182, 188])
def test_a_soft_riser_drop_whose_late_kink_is_below_v_terminal_gets_an_estimate(k):
    """
    Drops of a campaign (seed 1234: 9.4 and 4.1 Hz risers, V_i/V_T 1.58 and 1.54).

    The identification's best kink lies where the payload is already slower than V_T, which
    leaves no deceleration to fit; searched again before the speed first falls to V_T, the
    drop gets an estimate with V_i above V_T (its accuracy on such soft risers is poor: C_init
    +34-49 %, docs/estimation.md).
    """
    from decel_drag_ros.commands.campaign import campaign_drop
    sim, _ = campaign_drop(1234, k)
    est = DropEstimator(sim.drop)
    for sample in sim.events():
        est.push(sample)
    first = est.first_estimate
    assert first is not None and first.c_init is not None
    assert first.v_i > 1.15 * est.v_terminal
    assert first.checks['v_i_above_v_terminal'] == 'ok'
