"""The fast Eq. 19-20 forecast against solve_ivp, closed forms and its own physics."""
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO

from decel_drag_ros import model
from decel_drag_ros.drop import STANDARD_GRAVITY, DropParameters
from decel_drag_ros.events import FORECAST_COLUMNS
from decel_drag_ros.physics.forecast import forecast, forecast_reference

pytestmark = pytest.mark.unit

# Half-scale C-9 of the paper: 100 lb payload, 15 ft canopy, V_T = 6.7 m/s at 335 m
C9 = DropParameters(payload_mass=45.36, canopy_area=16.4, canopy_diameter=4.57,
                    chute_air_volume=8.6, cd_steady=1.02, air_density=1.186)
V_T = model.terminal_speed(C9.payload_mass, C9.air_density, C9.canopy_area, C9.cd_steady)
C_INIT = 3.12 * C9.cd_steady               # Table 3: C_init / C_D^steady, V_i / V_f
V_I = 1.33 * V_T
BETA = model.beta_exponent(C_INIT, C9.cd_steady, V_I, V_T)

CASES = {
    'paper_c9_end_of_inflation': (C_INIT, V_I, BETA, 10.0, V_I, 0.3),
    'fast_shallow_start': (C_INIT, V_I, BETA, 10.0, 20.0, 1.2),
    'constant_cd_steady_baseline': (C9.cd_steady, V_I, 2.0, 0.0, V_I, 0.0),
    'constant_c_init_baseline': (C_INIT, V_I, 2.0, 0.0, V_I, 0.5),
    'accelerating_to_terminal': (C_INIT, V_I, BETA, 0.0, 2.0, 0.0),
    'climbing': (C_INIT, V_I, BETA, 0.0, 10.0, 2.5),
}


@pytest.mark.parametrize('name', sorted(CASES))
def test_agrees_with_solve_ivp(name):
    args = CASES[name]
    fast = forecast(C9, *args, horizon=6.0)
    ref = forecast_reference(C9, *args, horizon=6.0)
    np.testing.assert_allclose(fast.t, ref.t, rtol=0, atol=1e-9)
    assert fast.reached_terminal == ref.reached_terminal
    np.testing.assert_allclose(fast.speed, ref.speed, rtol=1e-4)
    # F_r passes near zero when climbing: relative to the load, floored at 1e-5 W
    np.testing.assert_allclose(fast.riser_load, ref.riser_load, rtol=1e-4, atol=1e-5 * C9.weight)
    np.testing.assert_allclose(fast.theta, ref.theta, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(fast.altitude, ref.altitude, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(fast.downrange, ref.downrange, rtol=1e-4, atol=1e-4)
    assert np.isfinite(fast.points()).all()


def test_reduces_to_eq14_without_external_force():
    """v_chute = 0, theta = 0, g -> 0 (F_ext -> 0), beta = 2: Eq. 20 is Eq. 14 (closed form 15)."""
    drop = DropParameters(payload_mass=45.36, canopy_area=16.4, canopy_diameter=4.57,
                          chute_air_volume=0.0, cd_steady=1.02, air_density=1.186)
    f = forecast(drop, 2.0, 30.0, 2.0, 5.0, 30.0, 0.0, horizon=2.0, gravity=0.0)
    exact = model.free_deceleration_speed(f.t - 5.0, 30.0, drop.air_density, drop.canopy_area,
                                          2.0, drop.payload_mass)
    np.testing.assert_allclose(f.speed, exact, rtol=1e-4)
    assert not f.reached_terminal and f.t[-1] == pytest.approx(7.0)
    # the riser load against Eq. 15's own derivative: test_physics_references
    np.testing.assert_allclose(f.theta, 0.0)
    # delta stays at the Eq. 16 value along the whole free deceleration (T_decel = 0.08 s)
    f = forecast(drop, 2.0, 30.0, 2.0, 5.0, 30.0, 0.0, horizon=0.5, output_dt=2e-4, gravity=0.0)
    accel = np.gradient(f.speed, f.t, edge_order=2)
    delta = model.acceleration_modulus(drop.canopy_diameter, accel[1:-1], f.speed[1:-1])
    delta_i = model.free_deceleration_modulus(2.0, drop.canopy_diameter, drop.canopy_area,
                                              drop.air_density, drop.payload_mass)
    np.testing.assert_allclose(delta, delta_i, rtol=2e-3)


def test_settles_at_the_papers_terminal_speed():
    f = forecast(C9, *CASES['paper_c9_end_of_inflation'])
    assert f.v_terminal == pytest.approx(V_T, rel=1e-12)   # beta from Eq. 10 -> V_eq = V_T
    assert f.reached_terminal
    assert abs(f.speed[-1] - V_T) <= 0.01 * V_T
    assert abs(f.riser_load[-1] - C9.weight) < 0.02 * C9.weight
    assert np.all(np.diff(f.speed) < 0)                     # monotone deceleration
    assert f.speed[0] == V_I and f.t[0] == 10.0
    np.testing.assert_allclose(np.diff(f.t), 0.02, atol=1e-9)


def test_constant_c_baselines_settle_at_their_own_terminal_speed():
    cd = forecast(C9, *CASES['constant_cd_steady_baseline'])
    assert cd.v_terminal == pytest.approx(V_T, rel=1e-12) and cd.reached_terminal
    ci = forecast(C9, *CASES['constant_c_init_baseline'])
    expected = model.terminal_speed(C9.payload_mass, C9.air_density, C9.canopy_area, C_INIT)
    assert ci.v_terminal == pytest.approx(expected, rel=1e-12) and ci.reached_terminal
    # the drag law is F_D = 1/2 rho S C V^2 with constant C = C_init
    np.testing.assert_allclose(
        ci.drag, model.drag_force(ci.speed, C9.air_density, C9.canopy_area, C_INIT))


def test_riser_load_and_kinematics_follow_from_the_trajectory():
    """Independent of the integrator's internals: F_r = W cos(theta) - m dV/dt, dh = -V cos dt."""
    f = forecast(C9, C_INIT, V_I, BETA, 0.0, 12.0, 1.0, output_dt=2e-4, horizon=2.0)
    accel = np.gradient(f.speed, f.t, edge_order=2)
    riser = C9.weight * np.cos(f.theta) - C9.payload_mass * accel
    np.testing.assert_allclose(f.riser_load[2:-2], riser[2:-2], rtol=2e-3)
    # added mass: F_r = F_D + rho v_chute a (Eq. 20 minus the payload's own equation)
    np.testing.assert_allclose(f.riser_load[2:-2], (f.drag + C9.air_density * C9.chute_air_volume
                                                    * accel)[2:-2], rtol=2e-3)
    dtheta = np.gradient(f.theta, f.t, edge_order=2)
    np.testing.assert_allclose(dtheta, -STANDARD_GRAVITY * np.sin(f.theta) / f.speed, rtol=2e-3)
    dh = np.concatenate([[0.0], np.cumsum(np.diff(f.t) * 0.5 * (
        (f.speed * np.cos(f.theta))[1:] + (f.speed * np.cos(f.theta))[:-1]))])
    np.testing.assert_allclose(f.altitude, -dh, rtol=1e-4, atol=1e-4)
    assert f.downrange[-1] > 0 and f.altitude[-1] < 0


def test_accelerating_start_reaches_terminal_from_below():
    f = forecast(C9, *CASES['accelerating_to_terminal'])
    assert f.reached_terminal and np.all(np.diff(f.speed) > 0)
    assert f.speed[-1] == pytest.approx(V_T, rel=0.01)
    assert f.riser_load[0] < C9.weight                          # accelerating: load below weight


def test_horizon_grid_and_points():
    f = forecast(C9, *CASES['paper_c9_end_of_inflation'], horizon=0.11, output_dt=0.02)
    np.testing.assert_allclose(f.t - 10.0, [0, 0.02, 0.04, 0.06, 0.08, 0.10, 0.11], atol=1e-12)
    assert not f.reached_terminal
    pts = f.points()
    assert pts.shape == (7, len(FORECAST_COLUMNS))
    np.testing.assert_array_equal(pts[:, FORECAST_COLUMNS.index('riser_load')], f.riser_load)
    already = forecast(C9, C_INIT, V_I, BETA, 1.0, V_T, 0.0)
    assert len(already.t) == 1 and already.reached_terminal


def test_extreme_but_valid_inputs_never_give_nan():
    for args in [(50.0, 10.0, 8.0, 0.0, 40.0, 0.0), (3.0, 10.0, 0.2, 0.0, 10.0, 1.5),
                 (3.0, 10.0, 6.0, 0.0, 10.0, math.pi - 0.01), (3.0, 10.0, 2.0, 0.0, 1e-3, 0.3)]:
        f = forecast(C9, *args, horizon=30.0)
        assert np.isfinite(f.points()).all() and np.isfinite(f.downrange).all()
        assert f.reached_terminal


def test_large_beta_near_terminal_speed_stays_finite():
    """V_i just above V_T makes beta huge (Eq. 10); the drag law must not over- or underflow."""
    v_i = 1.002 * V_T
    beta = model.beta_exponent(C_INIT, C9.cd_steady, v_i, V_T)
    assert beta > 500
    f = forecast(C9, C_INIT, v_i, beta, 0.0, v_i, 0.2)
    assert np.isfinite(f.points()).all() and f.reached_terminal
    assert f.v_terminal == pytest.approx(V_T, rel=1e-9)
    with pytest.raises(ValueError, match='drag overflows'):
        forecast(C9, C_INIT, v_i, beta, 0.0, 10 * v_i, 0.2)  # 10^beta > 1e308


@pytest.mark.parametrize('kwargs, text', [
    (dict(v0=0.0), 'v0=0.0'),
    (dict(v0=float('nan')), 'v0=nan'),
    (dict(c_init=-1.0), 'c_init=-1.0'),
    (dict(beta=0.0), 'beta=0.0'),
    (dict(theta0=math.pi), 'theta0='),
    (dict(theta0=-0.1), 'theta0=-0.1'),
    (dict(horizon=0.0), 'horizon=0.0'),
    (dict(output_dt=-0.02), 'output_dt=-0.02'),
    (dict(stop_fraction=1.5), 'stop_fraction=1.5'),
    (dict(drop={'payload_mass': 45.0}), 'drop='),
])
def test_bad_input_raises_value_error(kwargs, text):
    args = dict(drop=C9, c_init=C_INIT, v_i=V_I, beta=BETA, t0=0.0, v0=V_I, theta0=0.2)
    args.update(kwargs)
    with pytest.raises(ValueError, match=text):
        forecast(**args)


STEP_CASES = list(CASES.values()) + [
    (50.0, 10.0, 8.0, 0.0, 40.0, 0.0), (3.0, 10.0, 0.2, 0.0, 10.0, 1.5),
    (3.0, 10.0, 6.0, 0.0, 10.0, math.pi - 0.01), (3.0, 10.0, 2.0, 0.0, 1e-3, 0.3),
    (C_INIT, 1.002 * V_T, model.beta_exponent(C_INIT, C9.cd_steady, 1.002 * V_T, V_T), 0.0,
     1.002 * V_T, 0.2)]


def _require_compiled(module):
    """
    Skip without a C compiler or in the working tree (not built in place).

    Otherwise the installed package must have its extension (setuptools' optional build fails
    silently).
    """
    try:
        import decel_drag_ros.physics._dopri  # noqa: F401
    except ImportError:
        if Path(module.__file__).parent == REPO / 'decel_drag_ros' / 'physics':
            pytest.skip('working tree: the extension is built by the install (make test)')
        if not (shutil.which('cc') or shutil.which('gcc')):
            pytest.skip('no C compiler: the Python step loop only')
        pytest.fail('a C compiler is here but decel_drag_ros.physics._dopri was not built')


@pytest.mark.parametrize('stop_fraction', [0.01, None])
def test_compiled_steps_equal_the_python_steps(monkeypatch, stop_fraction):
    """
    The C step loop (built with the package) does the Python loop's operations.

    The same forecasts, to the last bit, including rejected steps and overflowing trial stages.
    """
    from decel_drag_ros.physics import forecast as module
    _require_compiled(module)
    assert module._STEPS is not module._steps_python
    for args in STEP_CASES:
        compiled = module.forecast(C9, *args, horizon=30.0, stop_fraction=stop_fraction)
        monkeypatch.setattr(module, '_STEPS', module._steps_python)
        python = module.forecast(C9, *args, horizon=30.0, stop_fraction=stop_fraction)
        monkeypatch.undo()
        np.testing.assert_array_equal(compiled.points(), python.points())
        np.testing.assert_array_equal(compiled.downrange, python.downrange)
