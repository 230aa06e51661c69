"""Eqs. 17-19 (t^6 inflation) and the least-squares inflation fit."""
import math

import numpy as np
import pytest

from decel_drag_ros import model
from decel_drag_ros.drop import STANDARD_GRAVITY, DropParameters
from decel_drag_ros.physics.inflation import (drag_area, fit_inflation, integrate_inflation,
                                              model_riser_load)

pytestmark = pytest.mark.unit

C9 = DropParameters(payload_mass=45.36, canopy_area=16.4, canopy_diameter=4.57,
                    chute_air_volume=8.6, cd_steady=1.02, air_density=1.186)
TRUE = dict(b0=0.5, sc_f=52.0, t_fill=1.0, v0=35.0, theta0=1.2)


def test_constant_drag_area_without_gravity_is_eq15():
    """b1 = 0, g = 0, theta = 0: Eq. 17 is Eq. 14 with S C_init = b0, solved by Eq. 15."""
    tau = np.linspace(0.0, 2.0, 41)
    run = integrate_inflation(C9, 2.0, 0.0, 1.0, 40.0, 0.0, tau, gravity=0.0)
    exact = model.free_deceleration_speed(tau, 40.0, C9.air_density, C9.canopy_area,
                                          2.0 / C9.canopy_area, C9.payload_mass)
    np.testing.assert_allclose(run.speed, exact, rtol=1e-6)
    # the riser load against Eq. 15's own derivative: test_physics_references


def test_t6_law_and_riser_load_identity():
    b1 = (TRUE['sc_f'] - TRUE['b0']) / TRUE['t_fill'] ** 6
    assert drag_area(0.0, TRUE['b0'], b1, 1.0) == pytest.approx(0.5)
    assert drag_area(0.5, TRUE['b0'], b1, 1.0) == pytest.approx(0.5 + 51.5 / 64)
    assert drag_area([1.0, 1.4], TRUE['b0'], b1, 1.0) == pytest.approx([52.0, 52.0])
    tau = np.arange(0.0, 1.0, 2e-4)
    run = integrate_inflation(C9, TRUE['b0'], b1, 1.0, 35.0, 1.2, tau)
    accel = np.gradient(run.speed, tau, edge_order=2)
    w = C9.weight
    np.testing.assert_allclose(run.riser_load[1:-1],
                               (w * np.cos(run.theta) - C9.payload_mass * accel)[1:-1], rtol=1e-3)
    dtheta = np.gradient(run.theta, tau, edge_order=2)
    np.testing.assert_allclose(
        dtheta[1:-1], (-STANDARD_GRAVITY * np.sin(run.theta) / run.speed)[1:-1], rtol=1e-4)
    assert run.speed[0] == 35.0 and run.altitude[-1] < 0 and run.downrange[-1] > 0
    # early on the packed canopy barely slows the payload: gravity speeds it up along the path
    assert run.acceleration[0] == pytest.approx(
        STANDARD_GRAVITY * math.cos(1.2)
        - 0.5 * C9.air_density * 0.5 * 35.0 ** 2 / C9.payload_mass)
    assert run.riser_load.max() > 5 * w                          # opening shock


def _synthetic(noise_fraction, seed=1):
    tau = np.arange(0.0, 1.3, 0.002)
    clean = model_riser_load(C9, TRUE['b0'], TRUE['sc_f'], TRUE['t_fill'], TRUE['v0'],
                             TRUE['theta0'], tau)
    rng = np.random.default_rng(seed)
    return tau, clean + rng.normal(0.0, noise_fraction * C9.weight, len(tau))


def test_fit_recovers_known_parameters_from_noisy_load():
    tau, load = _synthetic(0.02)
    fit = fit_inflation(50.0 + tau, load, C9, theta0=TRUE['theta0'])
    assert fit.success and fit.t_line_stretch == 50.0
    for name, value in TRUE.items():
        assert getattr(fit, name) == pytest.approx(value, rel=0.01), name
    assert fit.b1 == pytest.approx((fit.sc_f - fit.b0) / fit.t_fill ** 6)
    assert fit.rms == pytest.approx(0.02 * C9.weight, rel=0.15)  # residual is the noise
    end = integrate_inflation(C9, TRUE['b0'], TRUE['sc_f'] - TRUE['b0'], 1.0, 35.0, 1.2,
                              [0, 1.0])
    assert fit.v_fill == pytest.approx(end.speed[-1], rel=0.01)
    assert fit.theta_fill == pytest.approx(end.theta[-1], rel=0.01)


def test_fit_with_unknown_angle_and_spikes():
    tau, load = _synthetic(0.01, seed=2)
    load[::97] += 3 * C9.weight                                   # load-cell spikes
    fit = fit_inflation(tau, load, C9, v0_guess=30.0)
    for name in ('sc_f', 't_fill', 'v0', 'theta0'):
        assert getattr(fit, name) == pytest.approx(TRUE[name], rel=0.02), name


@pytest.mark.parametrize('kwargs, text', [
    (dict(b0=0.0), 'b0=0.0'), (dict(b1=-1.0), 'b1=-1.0'), (dict(t_fill=0.0), 't_fill=0.0'),
    (dict(v0=float('nan')), 'v0=nan'), (dict(theta0=4.0), 'theta0=4.0'),
    (dict(t=[0.2, 0.1]), 'non-decreasing'),
])
def test_integrate_inflation_rejects_bad_input(kwargs, text):
    args = dict(drop=C9, b0=0.5, b1=51.5, t_fill=1.0, v0=35.0, theta0=1.2, t=[0.0, 0.5])
    args.update(kwargs)
    with pytest.raises(ValueError, match=text):
        integrate_inflation(**args)


def test_fit_rejects_bad_series():
    with pytest.raises(ValueError, match='at least 10'):
        fit_inflation(np.arange(5.0), np.ones(5), C9)
    with pytest.raises(ValueError, match='finite'):
        fit_inflation(np.arange(20.0), np.full(20, np.nan), C9)
    with pytest.raises(ValueError, match='one length'):
        fit_inflation(np.arange(20.0), np.ones(19), C9)
