"""
The estimate's standard errors, the forecast's 5-95 % bands and their campaign scores.

About 3 s: two synthetic drops fed to the estimator, one bundled recording replayed.
"""
import math

import numpy as np
import pytest

from decel_drag_ros.commands.campaign import (CALIBRATION, _calibration, band_coverage,
                                              calibration_distribution)
from decel_drag_ros.commands.replay import replay_recording
from decel_drag_ros.estimation.estimator import ESTIMATE_STATUS, DropEstimator
from decel_drag_ros.estimation.uncertainty import STD_FIELDS
from decel_drag_ros.events import (FORECAST_COLUMNS, AirspeedSample, Estimate, ForecastOutput,
                                   RiserLoadSample)
from synthetic_drop import C_INIT, DROP, bundled_or_synthetic, motion


def _estimate(load_every, airspeed_every, load_noise, airspeed_noise):
    """Feed the synthetic drop (1 kHz motion) thinned and noised; return the estimator."""
    rng = np.random.default_rng(7)
    est = DropEstimator(DROP)
    for i, (t, v, theta, load) in enumerate(motion()):
        if i % load_every == 0:
            est.push(RiserLoadSample('/drop/riser_load/r0', t, 'r0',
                                     load * (1.0 + load_noise * rng.normal())))
        if i % airspeed_every == 0:
            s = v + airspeed_noise * rng.normal()
            est.push(AirspeedSample('/drop/airspeed', t, s * math.sin(theta), 0.0,
                                    -s * math.cos(theta)))
    return est


@pytest.fixture(scope='module')
def clean_and_degraded():
    # 500 Hz cells, 50 Hz airspeed, no noise; 50 Hz cells with 3 % noise, 10 Hz airspeed 0.5 m/s
    return _estimate(2, 20, 0.0, 0.0), _estimate(20, 100, 0.03, 0.5)


def test_standard_errors_are_small_on_a_clean_drop_and_large_on_a_degraded_one(
        clean_and_degraded):
    clean, degraded = (e.first_estimate for e in clean_and_degraded)
    for est in (clean, degraded):
        assert all(isinstance(getattr(est, k), float) and math.isfinite(getattr(est, k))
                   for k in STD_FIELDS)
        assert est.v_terminal_std == 0.0    # V_T comes from the drop's parameters
        assert abs(est.c_init - C_INIT) <= 2.0 * est.c_init_std     # covered
    assert clean.c_init_std / clean.c_init < 0.03
    assert clean.t_inflation_end_std < 0.01
    for key in ('c_init_std', 'v_i_std', 'beta_std'):
        assert getattr(degraded, key) > 3.0 * getattr(clean, key), key


def test_the_estimate_status_carries_the_standard_errors(clean_and_degraded):
    est = clean_and_degraded[0]
    status = next(s for s in est.diagnostics(est.loads_time).statuses
                  if s.name == ESTIMATE_STATUS)
    for key in STD_FIELDS:
        assert float(status.values[key]) == pytest.approx(getattr(est.estimate, key), rel=1e-5)


def test_the_forecast_band_holds_the_measured_load_of_a_bundled_recording(tmp_path):
    bag, _ = bundled_or_synthetic(tmp_path)
    result = replay_recording(bag)
    p = result.first_forecast.points
    assert p.shape[1] == len(FORECAST_COLUMNS) == 10
    col = {name: p[:, k] for k, name in enumerate(FORECAST_COLUMNS)}
    assert np.all(col['riser_load_p05'] <= col['riser_load'])
    assert np.all(col['riser_load'] <= col['riser_load_p95'])
    assert np.all(col['speed_p05'] <= col['speed']) and np.all(col['speed'] <= col['speed_p95'])
    assert np.any(col['riser_load_p95'] > col['riser_load'])     # a band, not a line
    assert band_coverage(result.first_forecast, result.measured_t, result.measured_load) >= 0.8


def test_the_campaign_scores_the_sigmas_and_the_band():
    t = np.linspace(10.0, 12.0, 5)
    points = np.zeros((5, len(FORECAST_COLUMNS)))
    points[:, 0] = t
    points[:, FORECAST_COLUMNS.index('riser_load_p05')] = 90.0
    points[:, FORECAST_COLUMNS.index('riser_load_p95')] = 110.0
    forecast = ForecastOutput(10.0, points, np.zeros(5))
    measured_t = np.linspace(9.0, 13.0, 41)          # 21 samples in [10, 12]
    measured = np.where(measured_t < 11.0, 100.0, 120.0)
    assert band_coverage(forecast, measured_t, measured) == pytest.approx(10 / 21)
    assert band_coverage(None, measured_t, measured) is None
    truth = {'c_init': 2.0, 'v_i': 20.0, 'beta': 3.0, 't_inflation_end': 100.0,
             'v_terminal': 5.0}
    near = Estimate(c_init=2.1, v_i=20.0, beta=3.0, t_inflation_end=100.004, v_terminal=5.0,
                    c_init_std=0.1, v_i_std=0.5, beta_std=0.2, t_inflation_end_std=0.001,
                    v_terminal_std=0.0)
    cells = _calibration(near, truth)
    assert cells['c_init'] == {'within': True, 'sigma': pytest.approx(100 * 0.1 / 2.1),
                               'z': pytest.approx(1.0)}
    assert not cells['t_f']['within'] and cells['t_f']['sigma'] == pytest.approx(1.0)
    rows = [{'calibration': {'first': cells, 'final': None, 'band_coverage': 0.5}},
            {'calibration': {'first': _calibration(near, {**truth, 'c_init': 1.7}),
                             'final': None, 'band_coverage': 1.0}}]
    out = calibration_distribution(rows)
    assert set(out['first']) == set(CALIBRATION)
    assert out['first']['c_init']['within_2_sigma'] == 0.5
    assert out['first']['t_f']['within_2_sigma'] == 0.0
    assert out['final']['c_init'] == {'n': 0, 'within_2_sigma': None, 'median_sigma': None}
    assert out['band_coverage'] == {'n': 2, 'mean': 0.75}
