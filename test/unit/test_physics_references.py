"""
The physics against references that share none of the package's code.

Every expected value here is computed in this file from the paper's equations (closed forms,
scipy's solve_ivp on right-hand sides written here) or taken from the paper's text (Table 3,
the drops' terminal speeds); the package's forecast, inflation and model functions are only ever
the quantity under test.

* Eq. 15's closed form where weight and added mass vanish (beta = 2, W -> 0, v_chute = 0), and
  with the added air mass, m replaced by m + rho v_chute.
* The terminal speed the motion settles to (Eq. 4 with a = 0) and the paper's V_T.
* A momentum balance with the added mass: the forecast's own drag and riser load integrated over
  time against the momentum change of the payload and of payload plus co-moving air.
* Eqs. 19-20 (forecast) and Eqs. 17-19 (inflation) against solve_ivp.
* Table 3: beta from the tabulated C_init / C_D^steady and V_i / V_f (Eq. 10).
* The estimate's own Eq. 18 and delta(t_i) against a noise-free drop simulated independently
  of the package (``synthetic_drop``), through replay: the drag-area history, b0, V_i and
  delta(t_i), first published and final estimate alike.
"""
import math
from itertools import product

import numpy as np
import pytest
from scipy.integrate import cumulative_simpson, solve_ivp

from decel_drag_ros import model
from decel_drag_ros.drop import STANDARD_GRAVITY, DropParameters
from decel_drag_ros.physics.forecast import forecast
from decel_drag_ros.physics.inflation import integrate_inflation
from decel_drag_ros.commands.replay import replay_recording

pytestmark = pytest.mark.unit

G = STANDARD_GRAVITY
FOOT = 0.3048
POUND = 0.45359237
#: the half-scale C-9 of the paper (100 lb, D = 15 ft, S = pi D^2 / 4) at 1100 ft
C9 = DropParameters(payload_mass=100 * POUND, canopy_area=math.pi * (15 * FOOT) ** 2 / 4,
                    canopy_diameter=15 * FOOT, chute_air_volume=7.5, cd_steady=1.02,
                    air_density=1.186)
NO_ADDED_MASS = DropParameters(payload_mass=C9.payload_mass, canopy_area=C9.canopy_area,
                               canopy_diameter=C9.canopy_diameter, chute_air_volume=0.0,
                               cd_steady=C9.cd_steady, air_density=C9.air_density)


def _v_t(drop, cd):
    """Eq. 4 with a = 0, written out: 1/2 rho S C_D V_T^2 = m g."""
    return math.sqrt(2.0 * drop.payload_mass * G / (drop.air_density * drop.canopy_area * cd))


def _eq10_beta(c_init, cd, v_i, v_t):
    return 2.0 + math.log(c_init / cd) / math.log(v_i / v_t)


def _eq15(t, drop, c_init, v_i):
    """
    Eq. 15, V(t) = V_i / (1 + V_i rho S C_init t / 2 M), and dV/dt, with M = m + rho v_chute.

    (Eq. 20 without weight at beta = 2 is M dV/dt = -1/2 rho S C_init V^2).
    """
    big_m = drop.payload_mass + drop.air_density * drop.chute_air_volume
    k = v_i * drop.air_density * drop.canopy_area * c_init / (2.0 * big_m)
    return v_i / (1.0 + k * t), -v_i * k / (1.0 + k * t) ** 2


def _eq19_20_reference(drop, c_init, v_i, beta, v0, theta0, t, gravity=G):
    """solve_ivp (DOP853, rtol 1e-11) of Eqs. 19-20 written here; (V, theta, F_r) at t - t[0]."""
    m, rho = drop.payload_mass, drop.air_density
    big_m = m + rho * drop.chute_air_volume
    f_i = 0.5 * rho * drop.canopy_area * c_init * v_i ** 2

    def accel(v, th):
        return (m * gravity * np.cos(th) - f_i * (v / v_i) ** beta) / big_m

    def rhs(_t, y):
        v = max(y[0], 1e-9)   # a rejected trial step may overshoot below zero
        return [accel(v, y[1]), -gravity * math.sin(y[1]) / v]

    rel = np.asarray(t) - t[0]
    sol = solve_ivp(rhs, (0.0, rel[-1]), [v0, theta0], method='DOP853', rtol=1e-11, atol=1e-12,
                    t_eval=rel)
    assert sol.success
    v, th = sol.y
    return v, th, m * gravity * np.cos(th) - m * accel(v, th)


# ------------------------------------------------------------------------------ Eq. 15

@pytest.mark.parametrize('drop', [NO_ADDED_MASS, C9], ids=['v_chute=0', 'with_added_mass'])
def test_free_deceleration_follows_eq15_with_the_added_mass(drop):
    """
    With g = 0, theta = 0 and beta = 2, the forecast is Eq. 15 with the added mass.

    The forecast is Eq. 15 with m -> m + rho v_chute, and the riser, pulling the payload alone,
    carries F_r = -m dV/dt of that closed form.
    """
    c_init, v_i = 2.0, 30.0
    f = forecast(drop, c_init, v_i, 2.0, 5.0, v_i, 0.0, horizon=2.0, output_dt=0.005,
                 gravity=0.0)
    speed, dv_dt = _eq15(f.t - 5.0, drop, c_init, v_i)
    # the integrator's tolerance: 1e-6 relative, on the scale of V_i
    np.testing.assert_allclose(f.speed, speed, rtol=1e-5, atol=3e-6 * v_i)
    load = -drop.payload_mass * dv_dt
    np.testing.assert_allclose(f.riser_load, load, rtol=1e-4, atol=1e-5 * load[0])
    np.testing.assert_allclose(f.theta, 0.0)
    assert f.speed[-1] < 0.3 * v_i        # far into the deceleration, where M matters most


def test_added_mass_slows_the_free_deceleration_by_the_papers_mass_ratio():
    """Time to halve the speed is 2 M / (V_i rho S C_init): longer by M / m with added air."""
    c_init, v_i = 2.0, 30.0

    def halving_time(drop):
        f = forecast(drop, c_init, v_i, 2.0, 0.0, v_i, 0.0, horizon=1.0, output_dt=1e-4,
                     gravity=0.0)
        return float(np.interp(-v_i / 2, -f.speed, f.t))

    ratio = (C9.payload_mass + C9.air_density * C9.chute_air_volume) / C9.payload_mass
    assert ratio > 1.15
    assert halving_time(C9) / halving_time(NO_ADDED_MASS) == pytest.approx(ratio, rel=1e-4)
    m = C9.payload_mass * ratio
    assert halving_time(C9) == pytest.approx(
        2 * m / (v_i * C9.air_density * C9.canopy_area * c_init), rel=1e-4)


# ------------------------------------------------------------------------------ terminal speed

def test_model_terminal_speed_is_where_a_free_fall_settles():
    """
    A constant-C_D body dropped from rest ends at model.terminal_speed.

    Its motion, m dV/dt = m g - 1/2 rho S C_D V^2, is integrated here.
    """
    cd = C9.cd_steady
    m, rho, s = C9.payload_mass, C9.air_density, C9.canopy_area
    sol = solve_ivp(lambda _t, y: [G - 0.5 * rho * s * cd * y[0] ** 2 / m], (0.0, 60.0), [0.0],
                    method='DOP853', rtol=1e-12, atol=1e-12)
    assert model.terminal_speed(m, rho, s, cd) == pytest.approx(sol.y[0, -1], rel=1e-7)


@pytest.mark.parametrize('payload_lb, area, v_t_fts', [
    (128, 2 * (4.2 * FOOT) * (10.7 * FOOT) - (4.2 * FOOT) ** 2, 32.0),   # half-scale cross
    (100, math.pi * (15.0 * FOOT) ** 2 / 4, 22.0),                       # half-scale C-9
    (100, 2 * (9.2 * FOOT) * (24.0 * FOOT) - (9.2 * FOOT) ** 2, 17.8),   # full-scale cross
    (120, math.pi * (28.0 * FOOT) ** 2 / 4, 16.6)])                      # full-scale Navy
def test_forecast_settles_at_the_papers_terminal_speed(payload_lb, area, v_t_fts):
    """
    The paper's drops.

    C_D^steady from their payload, area and V_T; a forecast from V_i = 1.4 V_T with Eq. 10's beta
    (computed here) settles at that V_T, where the riser carries the weight.
    """
    v_t = v_t_fts * FOOT
    rho = 1.1861
    mass = payload_lb * POUND
    cd = 2 * mass * G / (rho * area * v_t ** 2)
    drop = DropParameters(payload_mass=mass, canopy_area=area, canopy_diameter=7.0,
                          chute_air_volume=5.0, cd_steady=cd, air_density=rho)
    assert model.terminal_speed(mass, rho, area, cd) == pytest.approx(v_t, rel=1e-9)
    c_init, v_i = 2.5 * cd, 1.4 * v_t
    beta = model.beta_exponent(c_init, cd, v_i, v_t)
    assert beta == pytest.approx(_eq10_beta(c_init, cd, v_i, v_t), rel=1e-12)
    f = forecast(drop, c_init, v_i, beta, 0.0, v_i, 0.0, horizon=40.0, stop_fraction=None)
    assert f.speed[-1] == pytest.approx(v_t, rel=1e-5)
    assert f.riser_load[-1] == pytest.approx(mass * G, rel=1e-4)
    assert f.v_terminal == pytest.approx(v_t, rel=1e-9)


# ------------------------------------------------------------------------------ momentum balance

@pytest.mark.parametrize('v0, theta0', [(1.33 * 6.7, 0.0), (14.0, 1.1), (3.0, 0.4)],
                         ids=['decelerating_vertical', 'fast_oblique', 'accelerating'])
def test_momentum_balance_with_the_added_mass(v0, theta0):
    """
    The momentum balance holds along the forecast's own output.

    (m + rho v_chute) dV = (W cos(theta) - F_D) dt for the payload with its co-moving air, and m dV
    = (W cos(theta) - F_r) dt for the payload alone, so the riser load exceeds the drag by the
    force that accelerates the added air.
    """
    v_t = _v_t(C9, C9.cd_steady)
    c_init, v_i = 3.12 * C9.cd_steady, 1.33 * v_t
    beta = _eq10_beta(c_init, C9.cd_steady, v_i, v_t)
    f = forecast(C9, c_init, v_i, beta, 0.0, v0, theta0, horizon=3.0, output_dt=2e-4,
                 stop_fraction=None)
    m = C9.payload_mass
    added = C9.air_density * C9.chute_air_volume
    np.testing.assert_allclose(
        f.drag, model.model_drag_force(f.speed, C9.air_density, C9.canopy_area, c_init, v_i,
                                       beta), rtol=1e-12)
    w_cos = m * G * np.cos(f.theta)
    dv = f.speed - f.speed[0]
    scale = np.max(np.abs(dv))
    assert scale > 1.0
    impulse_total = cumulative_simpson(w_cos - f.drag, x=f.t, initial=0.0)
    impulse_payload = cumulative_simpson(w_cos - f.riser_load, x=f.t, initial=0.0)
    np.testing.assert_allclose((m + added) * dv, impulse_total, rtol=0, atol=1e-4 * (m + added)
                               * scale)
    np.testing.assert_allclose(m * dv, impulse_payload, rtol=0, atol=1e-4 * m * scale)


# ------------------------------------------------------------------------------ Eqs. 19-20

@pytest.mark.parametrize('v0, theta0, beta', [(8.9, 0.3, None), (25.0, 1.2, None),
                                              (2.0, 0.0, None), (9.0, 2.4, None),
                                              (12.0, 0.8, 2.0)],
                         ids=['end_of_inflation', 'fast_shallow', 'accelerating', 'climbing',
                              'constant_c'])
def test_forecast_agrees_with_an_independent_integration_of_eqs_19_20(v0, theta0, beta):
    v_t = _v_t(C9, C9.cd_steady)
    c_init, v_i = 3.12 * C9.cd_steady, 1.33 * v_t
    beta = _eq10_beta(c_init, C9.cd_steady, v_i, v_t) if beta is None else beta
    f = forecast(C9, c_init, v_i, beta, 2.0, v0, theta0, horizon=5.0, stop_fraction=None)
    speed, theta, riser = _eq19_20_reference(C9, c_init, v_i, beta, v0, theta0, f.t)
    np.testing.assert_allclose(f.speed, speed, rtol=2e-5)
    np.testing.assert_allclose(f.theta, theta, rtol=2e-5, atol=1e-6)
    np.testing.assert_allclose(f.riser_load, riser, rtol=1e-4, atol=1e-4 * C9.weight)


# ------------------------------------------------------------------------------ Table 3

#: Table 3 rows with a tabulated C_init / C_D^steady: (ratio, V_i / V_f, beta), 3 digits
TABLE3 = {'half_scale_cross': (3.25, 1.43, 5.29), 'half_scale_c9': (3.12, 1.33, 5.98),
          'full_scale_cross': (1.06, 1.63, 2.12)}


@pytest.mark.parametrize('row', sorted(TABLE3))
def test_beta_exponent_reproduces_table3(row):
    """
    Eq. 10 on Table 3's rounded ratios gives its beta.

    The tabulated value lies within the range beta takes over the rounding box of the two ratios
    (+-0.005 each, and of beta).
    """
    c_ratio, v_ratio, beta_table = TABLE3[row]
    cd, v_t = 1.3, 7.0
    beta = model.beta_exponent(c_ratio * cd, cd, v_ratio * v_t, v_t)
    corners = [_eq10_beta(c * cd, cd, v * v_t, v_t)
               for c, v in product((c_ratio - 0.005, c_ratio + 0.005),
                                   (v_ratio - 0.005, v_ratio + 0.005))]
    assert min(corners) - 0.005 <= beta_table <= max(corners) + 0.005
    assert min(corners) <= beta <= max(corners)
    # the law of Eq. 9 with that beta reaches C_D^steady at V_f = V_T
    assert model.drag_function(v_t, c_ratio * cd, v_ratio * v_t, beta) == pytest.approx(cd,
                                                                                        rel=1e-9)


@pytest.mark.parametrize('row', sorted(TABLE3))
def test_forecast_with_table3_drag_law_ends_at_v_i_over_table3_ratio(row):
    """Started at V_i with Table 3's drag law, the forecast ends at V_f = V_i / (V_i / V_f)."""
    c_ratio, v_ratio, beta_table = TABLE3[row]
    v_t = _v_t(C9, C9.cd_steady)
    v_i = v_ratio * v_t
    beta = model.beta_exponent(c_ratio * C9.cd_steady, C9.cd_steady, v_i, v_t)
    f = forecast(C9, c_ratio * C9.cd_steady, v_i, beta, 0.0, v_i, 0.0, horizon=40.0,
                 stop_fraction=None)
    assert f.speed[0] / f.speed[-1] == pytest.approx(v_ratio, rel=1e-5)


# ------------------------------------------------------------------------------ Eqs. 17-19

def _eq17_19_reference(drop, b0, b1, t_fill, v0, theta0, tau, gravity=G):
    """
    solve_ivp of Eqs. 17-19 written here, in two pieces split at t_fill.

    (where S C stops growing); returns (V, theta, h, F_r = W cos(theta) - m dV/dt) at ``tau``.
    """
    m, rho = drop.payload_mass, drop.air_density

    def area(t):
        return b1 * min(t, t_fill) ** 6 + b0

    def accel(t, v, th):
        return gravity * math.cos(th) - 0.5 * rho * area(t) * v * v / m

    def rhs(t, y):
        v, th = y[0], y[1]
        return [accel(t, v, th), -gravity * math.sin(th) / v, -v * math.cos(th)]

    out = np.empty((4, len(tau)))
    y0, start = [v0, theta0, 0.0], 0.0
    for end in (t_fill, tau[-1]):
        sel = (tau >= start) & (tau <= end)
        if end > start:
            sol = solve_ivp(rhs, (start, end), y0, method='DOP853', rtol=1e-11, atol=1e-11,
                            dense_output=True)
            assert sol.success
            y = sol.sol(tau[sel])
            out[:3, sel] = y
            out[3, sel] = [m * gravity * math.cos(th) - m * accel(t, v, th)
                           for t, v, th in zip(tau[sel], y[0], y[1])]
            y0, start = sol.y[:, -1], end
    return out


@pytest.mark.parametrize('b0, sc_f, t_fill, v0, theta0', [
    (0.5, 52.0, 1.0, 35.0, 1.2), (0.4, 3.12 * 1.02 * 16.4, 0.915, 40.0, 0.6),
    (1.2, 30.0, 2.4, 30.0, 0.0)])
def test_inflation_agrees_with_an_independent_integration_of_eqs_17_19(b0, sc_f, t_fill, v0,
                                                                       theta0):
    b1 = (sc_f - b0) / t_fill ** 6
    tau = np.linspace(0.0, 1.5 * t_fill, 301)
    run = integrate_inflation(C9, b0, b1, t_fill, v0, theta0, tau)
    v, th, h, riser = _eq17_19_reference(C9, b0, b1, t_fill, v0, theta0, tau)
    np.testing.assert_allclose(run.speed, v, rtol=1e-6)
    np.testing.assert_allclose(run.theta, th, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(run.altitude, h, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(run.riser_load, riser, rtol=1e-5, atol=1e-6 * C9.weight)
    np.testing.assert_allclose(run.drag_area, [b1 * min(t, t_fill) ** 6 + b0 for t in tau],
                               rtol=1e-12)
    assert run.riser_load.max() > 3 * C9.weight                     # the opening shock


def test_inflation_at_constant_drag_area_without_gravity_is_eq15():
    """b1 = 0, g = 0: Eq. 17 is Eq. 14 with S C = b0; the load is -m dV/dt of Eq. 15."""
    b0, v0 = 2.0, 40.0
    tau = np.linspace(0.0, 2.0, 41)
    run = integrate_inflation(C9, b0, 0.0, 1.0, v0, 0.0, tau, gravity=0.0)
    # Eq. 15 with S C_init = b0 and no added mass (the t^6 law holds the co-accelerated air)
    speed, dv_dt = _eq15(tau, NO_ADDED_MASS, b0 / C9.canopy_area, v0)
    np.testing.assert_allclose(run.speed, speed, rtol=1e-7)
    np.testing.assert_allclose(run.riser_load, -C9.payload_mass * dv_dt, rtol=1e-6)


# ------------------------------------------------------------------------------ the estimate

@pytest.fixture(scope='module')
def synthetic_replay(tmp_path_factory):
    """
    Return the replay of the noise-free synthetic drop and its truth at the end of inflation.

    The truth is V_i, the acceleration there and the t^6 law it was simulated with.
    """
    import synthetic_drop as sd
    path = tmp_path_factory.mktemp('references') / 'synthetic.mcap'
    sd.write_recording(path)
    samples = sd.motion()
    t = np.array([x[0] for x in samples])
    v = np.array([x[1] for x in samples])
    k = int(np.argmax(t - sd.T_LINE_STRETCH >= sd.FILL_TIME - 1e-9))   # first sample after t_f
    accel = (v[k + 1] - v[k]) / (t[k + 1] - t[k])                       # the Euler step's own a
    drop = sd.DROP
    truth = {'v_i': float(v[k]), 'c_init': sd.C_INIT, 'b0': 0.3, 'fill_time': sd.FILL_TIME,
             't_line_stretch': sd.T_LINE_STRETCH,
             'b1': (sd.C_INIT * drop.canopy_area - 0.3) / sd.FILL_TIME ** 6,
             'delta_i': drop.canopy_diameter * abs(accel) / float(v[k]) ** 2}
    return replay_recording(path), truth, drop


def _estimates(result):
    """(label, estimate) for the first published and the final estimate."""
    return [('first published', result.first_estimate), ('final', result.estimate)]


def test_replayed_v_i_and_beta_meet_their_requirements(synthetic_replay):
    """
    V_i is within 3 % of the airspeed at full inflation, beta within 5 % of the exponent.

    The exponent is the simulated one; both in the summary and the first published estimate.
    """
    import synthetic_drop as sd
    result, truth, _ = synthetic_replay
    for summary in (result.summary, result.summary['first_published']):
        assert summary['v_i'] == pytest.approx(truth['v_i'], rel=0.03)
        assert summary['beta'] == pytest.approx(sd.BETA, rel=0.05)


def test_estimated_drag_area_history_follows_the_true_t6_law(synthetic_replay):
    """
    The estimate's Eq. 18, b0 + b1 tau^6, follows the true drag area.

    It stays within C_init's 5 % of S C_init of the true drag area over the whole inflation (so b1
    is held to 5 % of the area it builds), and b0, measured where the load and speed give the area
    directly, is within 5 % of the true drag area at line stretch.
    """
    result, truth, drop = synthetic_replay
    area_f = truth['c_init'] * drop.canopy_area
    for label, est in _estimates(result):
        tau = np.linspace(0.0, truth['fill_time'], 101)
        true_area = truth['b0'] + truth['b1'] * tau ** 6
        tau_f = est.t_inflation_end - est.t_line_stretch
        est_area = est.b0 + est.b1 * np.minimum(tau, tau_f) ** 6
        worst = float(np.max(np.abs(est_area - true_area)))
        assert worst <= 0.05 * area_f, (label, worst / area_f)
        assert est.b0 == pytest.approx(truth['b0'], rel=0.05), label
        # at its own end of inflation the law reaches its own S C_init (Eq. 18 continuity)
        assert est.b0 + est.b1 * tau_f ** 6 == pytest.approx(est.c_init * drop.canopy_area,
                                                             rel=1e-3), label


def test_estimated_delta_i_tracks_c_init(synthetic_replay):
    """
    delta(t_i) = D |a_i| / V_i^2 with |a_i| ~ rho S C_init V_i^2 / 2 M.

    Once the drag dominates the weight, delta(t_i) / C_init is a constant of the drop, so the
    estimate's delta(t_i) must be off the truth by C_init's own relative error (within 1 %), and
    within C_init's 5 % requirement of the truth.
    """
    result, truth, _ = synthetic_replay
    for label, est in _estimates(result):
        assert est.delta_i == pytest.approx(truth['delta_i'], rel=0.05), label
        assert (est.delta_i / truth['delta_i']) == pytest.approx(
            est.c_init / truth['c_init'], rel=0.01), label
    assert result.summary['delta_i'] == pytest.approx(truth['delta_i'], rel=0.05)
    assert result.summary['first_published']['delta_i'] == pytest.approx(
        result.first_estimate.delta_i, rel=1e-12)
