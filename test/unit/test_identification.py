"""
The end-of-inflation identification on elastic and stiff risers.

It is checked against the two-body simulator's true series (its riser tension and payload speed;
the truth is the canopy's).
"""
import dataclasses
import math

import numpy as np
import pytest

from decel_drag_ros.estimation.identification import (causal_load_rate, identify_inflation_end,
                                                      smoothed_load)
from decel_drag_ros.sim.presets import ALL_PRESETS
from decel_drag_ros.commands.simulate import simulate_drop

pytestmark = pytest.mark.unit


def _drop(riser_frequency, canopy_share):
    base = ALL_PRESETS['half_scale_cross']
    scenario = dataclasses.replace(base, riser_frequency=riser_frequency,
                                   canopy_mass=canopy_share * base.drop.payload_mass)
    return simulate_drop(scenario, seed=3)


def _identify(sim, post):
    series, truth, drop = sim.series, sim.truth, sim.drop
    t = series['t'][::4]                                   # the cells' 500 Hz
    load = series['tension'][::4]
    speed = np.hypot(series['vx'], series['vz'])[::4]      # the payload's speed
    keep = t <= truth['t_inflation_end'] + post
    return identify_inflation_end(
        t=t[keep], load=load[keep], payload_speed=speed[keep],
        t_line_stretch=truth['t_line_stretch'], air_density=drop.air_density,
        canopy_area=drop.canopy_area, min_post=0.01)


def _canopy_speed_at_t_f(sim):
    return float(np.interp(sim.truth['t_inflation_end'], sim.series['t'],
                           sim.series['canopy_speed']))


@pytest.mark.parametrize('riser_frequency, canopy_share', [(12.0, 0.02), (25.0, 0.01),
                                                           (60.0, 0.02)])
def test_identification_recovers_the_canopys_drag_law_on_elastic_risers(riser_frequency,
                                                                        canopy_share):
    sim = _drop(riser_frequency, canopy_share)
    found = _identify(sim, post=0.03)
    assert found is not None
    truth = sim.truth
    assert found.t_inflation_end == pytest.approx(truth['t_inflation_end'], abs=0.020)
    assert found.c_init == pytest.approx(truth['c_init'], rel=0.05)
    assert found.v_i == pytest.approx(_canopy_speed_at_t_f(sim), rel=0.03)


def test_identification_measures_the_riser_compliance():
    sim = _drop(12.0, 0.02)
    found = _identify(sim, post=0.03)
    m = sim.drop.payload_mass
    m_c = sim.scenario.canopy_mass
    k = m_c * (m - m_c) / m * (2.0 * math.pi * 12.0) ** 2
    assert found.riser_compliance == pytest.approx(1.0 / k, rel=0.4)
    # the payload is much slower than the canopy there: the correction matters
    assert abs(found.v_i_payload / _canopy_speed_at_t_f(sim) - 1.0) > 0.03


def test_no_end_of_inflation_in_the_line_stretch_snatch():
    sim = _drop(12.0, 0.02)
    truth = sim.truth
    fill = truth['t_inflation_end'] - truth['t_line_stretch']
    found = _identify(sim, post=-0.7 * fill)
    assert found is None or found.t_inflation_end > truth['t_line_stretch'] + 0.5 * fill


def test_the_search_ends_where_the_payload_speed_first_falls_to_v_terminal():
    sim = _drop(25.0, 0.01)
    truth, series = sim.truth, sim.series
    speed = np.hypot(series['vx'], series['vz'])
    # a V_T the payload reaches 60 ms before the true end of inflation
    limit = float(np.interp(truth['t_inflation_end'] - 0.06, series['t'], speed))
    keep = series['t'] <= truth['t_inflation_end'] + 0.03
    t, load = series['t'][keep][::4], series['tension'][keep][::4]
    found = identify_inflation_end(
        t=t, load=load, payload_speed=speed[keep][::4], t_line_stretch=truth['t_line_stretch'],
        air_density=sim.drop.air_density, canopy_area=sim.drop.canopy_area, min_post=0.01,
        v_terminal=limit)
    assert found is not None
    assert found.t_inflation_end <= truth['t_inflation_end'] - 0.06 + 0.002


def test_smoothing_and_causal_rate_of_a_quadratic_are_exact():
    t = np.arange(0.0, 0.2, 0.002)
    load = 100.0 + 50.0 * t + 400.0 * t * t
    np.testing.assert_allclose(smoothed_load(t, load), load, rtol=1e-9)
    rate = causal_load_rate(t, load)
    window = 11                                   # 20 ms at 2 ms
    np.testing.assert_allclose(rate[window - 1:], 50.0 + 800.0 * t[window - 1:], rtol=1e-7)
    # causal: a kink after a sample does not change the rate there
    kinked = np.where(t > 0.1, load - 3000.0 * (t - 0.1), load)
    before = t <= 0.1
    np.testing.assert_allclose(causal_load_rate(t, kinked)[before], rate[before], rtol=1e-9)


def test_a_field_log_rate_drop_gets_an_estimate_that_names_its_rate_limit():
    """
    20 Hz riser loads and a 5 Hz speed (accelerometer-class telemetry).

    An estimate, with a WARN saying how far the load rate limits t_f; at 20 Hz t_f is known to
    +/-25 ms, which by Eq. 18 is +/-6 x 25 ms / t_fill of the drag area (about 11 % on this 1.4 s
    opening).
    """
    from decel_drag_ros.estimation.estimator import ESTIMATE_STATUS, DropEstimator
    from decel_drag_ros.events import WARN
    sim = simulate_drop('field_log_20hz', seed=0)
    truth = sim.truth
    est = DropEstimator(sim.drop)
    for sample in sim.events():
        est.push(sample)
    first = est.first_estimate
    assert first is not None and first.checks.get('load_rate') == 'warn'
    status = next(s for s in est.diagnostics(est.loads_time).statuses
                  if s.name == ESTIMATE_STATUS)
    assert status.level >= WARN
    assert 'riser-load rate 20 Hz: t_f cannot be placed closer than +/-25 ms' in status.message
    assert first.t_inflation_end == pytest.approx(truth['t_inflation_end'], abs=0.050)
    assert first.c_init == pytest.approx(truth['c_init'], rel=0.2)
