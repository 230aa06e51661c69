"""The closed-form model (Eqs. 1-16, Tables 1-3) against the paper's own numbers."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from decel_drag_ros import model

pytestmark = pytest.mark.unit


def _rounding_interval(f, c_ratio, v_ratio, half_unit=0.005):
    """Range of f over the inputs' rounding intervals (Table 3 prints 3 significant digits)."""
    values = [f(c, v) for c in (c_ratio - half_unit, c_ratio + half_unit)
              for v in (v_ratio - half_unit, v_ratio + half_unit)]
    return min(values), max(values)


@pytest.mark.parametrize('c_ratio, v_ratio, beta_paper', [
    (3.25, 1.43, 5.29),   # half-scale cross
    (3.12, 1.33, 5.98),   # half-scale C-9
    (1.06, 1.63, 2.12),   # full-scale cross
])
def test_table3_beta_follows_from_its_ratios(c_ratio, v_ratio, beta_paper):
    beta = model.beta_exponent(c_ratio, 1.0, v_ratio, 1.0)
    assert beta == pytest.approx(beta_paper, abs=0.011)
    low, high = _rounding_interval(lambda c, v: model.beta_exponent(c, 1.0, v, 1.0),
                                   c_ratio, v_ratio)
    assert low <= beta_paper <= high


@pytest.mark.parametrize('v_ratio, beta_paper', [(1.52, 1.95), (1.41, 2.13)])
def test_table3_navy_beta_consistent_with_c_ratio_about_one(v_ratio, beta_paper):
    # Table 3 lists C_init/C_D ~ 1.00 for the Navy chute; invert Eq. 10 for the ratio
    c_ratio = v_ratio ** (beta_paper - 2.0)
    assert c_ratio == pytest.approx(1.0, abs=0.05)
    assert model.beta_exponent(c_ratio, 1.0, v_ratio, 1.0) == pytest.approx(beta_paper)


def test_worked_example_towed_disk():
    # "delta(t_i - eps) ~ 0.5 ... C_init = 2.88 according to Table 2"
    c_init = model.towed_c_init(0.5)
    assert round(c_init, 2) == 2.88
    assert c_init == pytest.approx(10.0 ** 0.46)  # (20 * 0.5)^0.46 by hand
    # "beta - 2 ~ 0.6, 1.39 ... for speed ratios V_i/V_T ~ 5.0, 2.0" with C_D^steady = 1.1
    assert round(model.towed_beta_minus_2(0.5, 5.0, 1.0), 2) == 0.60
    assert round(model.towed_beta_minus_2(0.5, 2.0, 1.0), 2) == 1.39
    # The paper prints 5.33 for V_i/V_T = 1.20, which does not follow from its own numbers:
    # ln(2.884/1.1)/ln(1.2) = 5.287 (F_D ~ V^7.29, not V^7.33). 5.33 would need C_D^steady
    # = 1.091 (which would turn the 1.39 above into 1.40) or V_i/V_T = 1.198.
    at_1_2 = model.towed_beta_minus_2(0.5, 1.2, 1.0)
    assert at_1_2 == pytest.approx(math.log(2.884 / 1.1) / math.log(1.2), rel=2e-4)
    assert round(at_1_2, 2) in (5.28, 5.29)
    assert abs(at_1_2 - 5.33) > 0.03
    # Table 1 row 1 (delta <= 0.3): delta^0.65 ln 4.67 / ln(V_i/V_T)
    assert model.towed_beta_minus_2(0.2, 2.0, 1.0) == pytest.approx(
        0.2 ** 0.65 * math.log(4.67) / math.log(2.0))


def test_eq11_and_eq12_meet_near_delta_0_3():
    below = model.disk_drag_coefficient(0.3 - 1e-12)
    above = model.disk_drag_coefficient(0.3)
    assert below == pytest.approx(1.1 * 4.67 ** (0.3 ** 0.65))
    assert above == pytest.approx(6.0 ** 0.46)
    # The paper says both equations have "the same value and the same slope at delta = 0.3".
    # With its rounded constants they differ by 2.5 % in value (2.225 vs 2.280) and 2.9 % in
    # slope (3.40 vs 3.50 per unit delta): close, not equal.
    assert above / below - 1.0 == pytest.approx(0.0247, abs=0.001)
    eps = 1e-6
    slope11 = (model.disk_drag_coefficient(0.3 - eps)
               - model.disk_drag_coefficient(0.3 - 2 * eps)) / eps
    slope12 = (model.disk_drag_coefficient(0.3 + eps) - above) / eps
    assert slope11 == pytest.approx(3.40, abs=0.01)
    assert slope12 == pytest.approx(0.46 * above / 0.3, rel=1e-4)
    assert slope12 / slope11 - 1.0 == pytest.approx(0.029, abs=0.002)


def test_disk_drag_coefficient_arrays_and_eq13():
    deltas = np.array([0.0, 0.1, 0.3, 1.0, 10.0])
    values = model.disk_drag_coefficient(deltas)
    assert values[0] == pytest.approx(1.1)  # steady value at zero modulus
    assert values[1] == pytest.approx(1.1 * 4.67 ** (0.1 ** 0.65))
    assert values[3] == pytest.approx(20.0 ** 0.46)
    assert np.all(np.diff(values) > 0)
    # Eq. 13 with a disk: v_disk = pi D^3 / 6, S = pi D^2 / 4 -> 2 K v_disk / (S D) = 4 K / 3
    d = 2.0
    v_disk, area = math.pi * d ** 3 / 6, math.pi * d ** 2 / 4
    assert model.disk_drag_coefficient_eq13(30.0, 0.5, v_disk, area, d) == pytest.approx(
        1.1 + 4.0 / 3.0 * 0.5 * 30.0)
    assert model.towed_c_init(30.0, k=0.5, v_disk=v_disk, area=area, diameter=d) == pytest.approx(
        1.1 + 20.0)
    with pytest.raises(ValueError, match='k, v_disk'):
        model.towed_c_init(30.0)


def test_eq15_matches_numerical_integration_of_eq14():
    m, rho, s, c_init, v_i = 45.0, 1.2, 10.0, 2.5, 40.0
    t = np.linspace(0.0, 3.0, 31)
    sol = solve_ivp(lambda _t, y: [-0.5 * c_init * s * rho * y[0] ** 2 / m], (0, 3.0), [v_i],
                    t_eval=t, rtol=1e-11, atol=1e-12)
    closed = model.free_deceleration_speed(t, v_i, rho, s, c_init, m)
    np.testing.assert_allclose(closed, sol.y[0], rtol=1e-8)
    t_decel = model.deceleration_timescale(v_i, rho, s, c_init, m)
    assert t_decel == pytest.approx(2 * m / (v_i * rho * s * c_init))
    assert model.free_deceleration_speed(t_decel, v_i, rho, s, c_init, m) == pytest.approx(v_i / 2)
    # after a towed acceleration at 0.3 < delta < 10 the paper prints T_decel =
    # 2m / V_i rho S [208(t_i - eps)]^0.46, a typesetting slip for [20 delta(t_i - eps)]^0.46
    assert model.deceleration_timescale(v_i, rho, s, model.towed_c_init(2.0), m) == pytest.approx(
        2 * m / (v_i * rho * s * (20 * 2.0) ** 0.46))


def test_acceleration_modulus_constant_along_free_deceleration():
    m, rho, s, d, c_init, v_i = 45.0, 1.2, 10.0, 3.6, 2.5, 40.0
    t = np.linspace(0.0, 5.0, 51)
    h = 1e-6
    accel = (model.free_deceleration_speed(t + h, v_i, rho, s, c_init, m)
             - model.free_deceleration_speed(t, v_i, rho, s, c_init, m)) / h
    speed = model.free_deceleration_speed(t, v_i, rho, s, c_init, m)
    delta = model.acceleration_modulus(d, accel, speed)
    delta_i = model.free_deceleration_modulus(c_init, d, s, rho, m)
    assert delta_i == pytest.approx(c_init * d * s * rho / (2 * m))
    np.testing.assert_allclose(delta, delta_i, rtol=1e-4)
    # after a towed acceleration at 0.3 < delta < 10:
    # delta_i = [20 delta(t_i - eps)]^0.46 D S rho / 2m
    assert model.free_deceleration_modulus(model.towed_c_init(2.0), d, s, rho, m) == pytest.approx(
        40.0 ** 0.46 * d * s * rho / (2 * m))


def test_eq5_wind_drifter_equals_decelerating_body():
    """Simulate both motions independently; CV^2 must be the same at every instant (Eq. 5)."""
    m, rho, s, f_ext = 50.0, 1.2, 8.0, 300.0
    c_init, v_i, beta = 3.0, 14.0, 4.5
    v_ref = 20.0                      # primed frame moves at +20 m/s through still air
    wind = -v_ref                     # so in it the air blows at -20 m/s
    k = 0.5 * rho * s * c_init * v_i ** (2 - beta)

    def body(_t, y):                  # still air, Eqs. 4, 9
        return [(f_ext - model.model_drag_force(y[0], rho, s, c_init, v_i, beta)) / m]

    def drifter(_t, y):               # wind frame, drag ~ |V' - V'_wind|^beta (Eq. 7)
        rel = y[0] - wind
        return [(f_ext - k * abs(rel) ** beta * math.copysign(1.0, rel)) / m]

    t = np.linspace(0.0, 4.0, 4001)   # fine enough for 2nd-order finite-difference forces
    b = solve_ivp(body, (0, 4), [v_i], t_eval=t, rtol=1e-11, atol=1e-12).y[0]
    dr = solve_ivp(drifter, (0, 4), [model.galilean_speed(v_i, v_ref)], t_eval=t,
                   rtol=1e-11, atol=1e-12).y[0]
    np.testing.assert_allclose(dr, model.galilean_speed(b, v_ref), rtol=1e-8)   # Eq. 2
    assert dr[0] == pytest.approx(-6.0) and dr[-1] < dr[0]      # accelerates downwind
    f_body = f_ext - m * np.gradient(b, t, edge_order=2)
    c_body = model.drag_function_from_force(f_body, b, rho, s)
    np.testing.assert_allclose(c_body, model.drag_function(b, c_init, v_i, beta), rtol=3e-4)
    f_drifter = f_ext - m * np.gradient(dr, t, edge_order=2)
    c_drifter = model.drag_function_from_force(f_drifter, dr, rho, s)
    np.testing.assert_allclose(c_drifter, model.galilean_drag_function(c_body, b, dr), rtol=1e-6)
    np.testing.assert_allclose(c_drifter * dr ** 2, c_body * b ** 2, rtol=1e-6)
    assert not np.allclose(c_drifter, c_body, rtol=0.1)         # C alone is not invariant


def test_drag_force_law_and_inverse():
    assert model.drag_force(10.0, 1.2, 2.0, 1.5) == pytest.approx(0.5 * 1.5 * 1.2 * 2.0 * 100.0)
    assert model.drag_function_from_force(180.0, 10.0, 1.2, 2.0) == pytest.approx(1.5)
    # F_D ~ V^beta: doubling the speed multiplies drag by 2^beta (Eq. 9 in Eq. 1)
    f1 = model.model_drag_force(5.0, 1.2, 2.0, 3.0, 10.0, 5.29)
    f2 = model.model_drag_force(10.0, 1.2, 2.0, 3.0, 10.0, 5.29)
    assert f2 / f1 == pytest.approx(2 ** 5.29)
    assert model.drag_function(10.0, 3.0, 10.0, 5.29) == 3.0
    np.testing.assert_allclose(model.drag_function(np.array([5.0, 20.0]), 3.0, 10.0, 4.0),
                               [0.75, 12.0])


def test_drag_function_reaches_cd_steady_at_terminal_speed():
    cd, v_t, v_i, c_init = 1.1, 6.7, 8.9, 3.4
    beta = model.beta_exponent(c_init, cd, v_i, v_t)
    assert model.drag_function(v_t, c_init, v_i, beta) == pytest.approx(cd)


def test_terminal_speed_scales_as_one_over_root_density():
    m, rho, s, cd = 45.36, 1.186, 16.4, 1.0
    v_t = model.terminal_speed(m, rho, s, cd)
    # where a free fall settles: test_physics_references
    np.testing.assert_allclose(model.terminal_speed(m, np.array([rho, rho / 4]), s, cd),
                               [v_t, 2 * v_t])


@pytest.mark.parametrize('altitude, rho', [
    (0.0, 1.2250), (1000.0, 1.1117), (5000.0, 0.73643), (11000.0, 0.36480), (15000.0, 0.19475)])
def test_isa_density_table(altitude, rho):
    # U.S. Standard Atmosphere 1976 at geometric altitude
    assert model.isa_density(altitude) == pytest.approx(rho, rel=2e-4)


def test_validity_checks_on_table3_rows():
    def levels(c_ratio, v_ratio, delta):
        return {c.name: c.level for c in model.validity_checks(c_ratio, v_ratio, 1.0, delta)}

    assert levels(3.25, 1.43, 0.64) == {'v_i_above_v_terminal': 'ok', 'c_init_positive': 'ok',
                                        'speed_ratio_below_4': 'ok', 'delta_i_below_1': 'ok'}
    assert levels(3.12, 1.33, 2.31)['delta_i_below_1'] == 'warn'
    assert levels(1.0, 1.52, 3.17)['delta_i_below_1'] == 'warn'   # the paper's worst, still usable
    bad = levels(-0.2, 4.5, 6.0)
    assert bad == {'v_i_above_v_terminal': 'ok', 'c_init_positive': 'error',
                   'speed_ratio_below_4': 'error', 'delta_i_below_1': 'error'}
    assert levels(3.0, 0.9, None) == {'v_i_above_v_terminal': 'error', 'c_init_positive': 'ok',
                                      'speed_ratio_below_4': 'ok'}
    near = {c.name: c for c in model.validity_checks(3.0, 1.1, 1.0, 0.5)}
    assert near['v_i_above_v_terminal'].level == 'warn'
    assert 'V_i/V_T=1.1 < 1.15' in near['v_i_above_v_terminal'].message
    assert levels(3.0, 1.15, None)['v_i_above_v_terminal'] == 'ok'
    nan = model.validity_checks(float('nan'), 10.0, 5.0, float('nan'))
    assert {c.name: c.level for c in nan}['c_init_positive'] == 'error'
    assert model.worst_level(nan) == 'error'
    assert model.worst_level(model.validity_checks(3.12, 1.33, 1.0, 2.31)) == 'warn'
    assert all(c.message for c in nan)


@pytest.mark.parametrize('call, text', [
    (lambda: model.terminal_speed(0.0, 1.2, 10.0, 1.0), 'mass=0.0'),
    (lambda: model.terminal_speed(45.0, -1.2, 10.0, 1.0), 'air_density=-1.2'),
    (lambda: model.terminal_speed(45.0, 1.2, float('nan'), 1.0), 'area=nan'),
    (lambda: model.acceleration_modulus(0.0, 3.0, 10.0), 'diameter=0.0'),
    (lambda: model.acceleration_modulus(2.0, 3.0, 0.0), 'v_rel=0.0'),
    (lambda: model.beta_exponent(3.0, 1.0, 6.0, 6.7), 'v_i=6.0 must exceed v_terminal=6.7'),
    (lambda: model.beta_exponent(-3.0, 1.0, 9.0, 6.7), 'c_init=-3.0'),
    (lambda: model.drag_function(5.0, 3.0, 0.0, 4.0), 'v_i=0.0'),
    (lambda: model.drag_function(0.0, 3.0, 8.0, 1.5), 'v=0'),
    (lambda: model.disk_drag_coefficient(12.0), 'delta=12.0'),
    (lambda: model.disk_drag_coefficient(-0.1), 'delta=-0.1'),
    (lambda: model.free_deceleration_speed(1.0, 10.0, 1.2, 10.0, 2.0, -5.0), 'mass=-5.0'),
    (lambda: model.free_deceleration_modulus(2.0, 3.0, 10.0, 1.2, np.array([45.0, 0.0])),
     'mass=0.0'),
    (lambda: model.drag_function_from_force(100.0, 0.0, 1.2, 2.0), 'v=0'),
    (lambda: model.isa_density(30000.0), 'altitude=30000.0'),
    (lambda: model.galilean_drag_function(1.0, 5.0, 0.0), 'v_prime=0.0'),
])
def test_non_physical_input_raises_value_error_naming_it(call, text):
    with pytest.raises(ValueError, match=text.replace('(', r'\(')):
        call()
