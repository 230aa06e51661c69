"""
Property-based tests (hypothesis) of the closed-form model and the forecast.

Valid input never gives NaN or Inf; invalid input raises ValueError naming the quantity; the
speed of a free deceleration (Eq. 15) and of a forecast started above V_T (Eqs. 19-20) never
rises; beta (Eq. 10) is continuous in C_init and V_i and tends to 2 as C_init -> C_D^steady;
F_D scales as V^beta (Eqs. 1, 9); the disk law of Eqs. 11-12 steps by less than 3 % at
delta = 0.3. Expected values come from the equations rearranged, not from the code under test.
"""
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st

from decel_drag_ros import model
from decel_drag_ros.drop import STANDARD_GRAVITY, DropParameters
from decel_drag_ros.physics.forecast import forecast, forecast_reference

pytestmark = pytest.mark.unit

FAST = settings(max_examples=60, deadline=None)
SLOW = settings(max_examples=20, deadline=None)


def between(low, high, **kwargs):
    """Finite floats in [low, high]."""
    return st.floats(min_value=low, max_value=high, allow_nan=False, allow_infinity=False,
                     **kwargs)


#: physically sensible ranges (SI): suspended mass, area, diameter, density, drag coefficients,
#: speeds; wide enough to reach the corners (tiny drogues, heavy cargo, thin air)
MASS = between(0.01, 1.0e5)
AREA = between(0.01, 1.0e4)
DIAMETER = between(0.05, 1.0e3)
DENSITY = between(1.0e-3, 2.0)
CD = between(0.05, 10.0)
SPEED = between(0.1, 500.0)
#: V_i / V_T, above 1 (a deceleration) up to the paper's requirement-4 bound and beyond
SPEED_RATIO = between(1.0, 10.0, exclude_min=True)
#: V_i / V_T far enough from 1 that beta stays below ~1e3 and (V/V_i)^beta is well conditioned
WELL_POSED_RATIO = between(1.01, 10.0)
BETA = between(0.5, 12.0)
#: values no physical positive quantity may take
NON_POSITIVE = st.one_of(st.floats(max_value=0.0, allow_nan=False),
                         st.sampled_from([math.nan, math.inf, -math.inf]))
NOT_FINITE = st.sampled_from([math.nan, math.inf, -math.inf])


def rejects(call, name):
    """``call()`` raises ValueError whose message names ``name`` (as ``name=<value>``)."""
    with pytest.raises(ValueError) as info:
        call()
    assert f'{name}=' in str(info.value), str(info.value)


# --------------------------------------------------------------------------- beta, Eq. 10

@FAST
@given(c_init=CD, cd=CD, v_t=SPEED, ratio=SPEED_RATIO)
def test_beta_is_finite_for_any_deceleration(c_init, cd, v_t, ratio):
    v_i = v_t * ratio
    assume(v_i > v_t)
    beta = model.beta_exponent(c_init, cd, v_i, v_t)
    assert math.isfinite(beta)
    # its sign of beta - 2 is that of ln(C_init / C_D^steady): Eq. 10's denominator is > 0
    assert np.sign(beta - 2.0) == np.sign(math.log(c_init / cd)) or beta == 2.0


@FAST
@given(mass=MASS, rho=DENSITY, area=AREA, cd=CD, c_ratio=between(0.2, 20.0),
       ratio=WELL_POSED_RATIO)
def test_eq9_with_eq10_beta_balances_the_weight_at_terminal_speed(mass, rho, area, cd, c_ratio,
                                                                  ratio):
    """C(V_T) = C_D^steady (Eq. 9 at V = V_T), so F_D(V_T) = W (Eq. 4 with a = 0)."""
    v_t = model.terminal_speed(mass, rho, area, cd)
    c_init, v_i = c_ratio * cd, ratio * v_t
    beta = model.beta_exponent(c_init, cd, v_i, v_t)
    assert math.isclose(model.drag_function(v_t, c_init, v_i, beta), cd, rel_tol=1e-9)
    assert math.isclose(model.model_drag_force(v_t, rho, area, c_init, v_i, beta),
                        mass * STANDARD_GRAVITY, rel_tol=1e-9)
    assert model.drag_function(v_i, c_init, v_i, beta) == c_init


@FAST
@given(c_init=CD, cd=CD, v_t=SPEED, ratio=WELL_POSED_RATIO, eps=between(-1e-3, 1e-3))
def test_beta_is_continuous_in_c_init(c_init, cd, v_t, ratio, eps):
    """beta(C (1 + e)) - beta(C) = ln(1 + e) / ln(V_i / V_T): Lipschitz in ln C_init."""
    v_i = ratio * v_t
    beta = model.beta_exponent(c_init, cd, v_i, v_t)
    moved = model.beta_exponent(c_init * (1.0 + eps), cd, v_i, v_t)
    expected = math.log1p(eps) / math.log(v_i / v_t)
    assert abs((moved - beta) - expected) <= 1e-9 * (1.0 + abs(beta))
    assert abs(moved - beta) <= 1.01 * abs(math.log1p(eps)) / math.log(1.01) + 1e-9


@FAST
@given(c_init=CD, cd=CD, v_t=SPEED, ratio=WELL_POSED_RATIO, eps=between(-1e-3, 1e-3))
def test_beta_is_continuous_in_v_i(c_init, cd, v_t, ratio, eps):
    """
    Beta is continuous in V_i: beta - 2 = L / ln r.

    So moving V_i by a factor (1 + e) changes beta by -(beta - 2) ln(1 + e) / (ln r + ln(1 + e)),
    which vanishes with e.
    """
    v_i = ratio * v_t
    beta = model.beta_exponent(c_init, cd, v_i, v_t)
    moved = model.beta_exponent(c_init, cd, v_i * (1.0 + eps), v_t)
    ln_r, ln_e = math.log(v_i / v_t), math.log1p(eps)
    expected = -(beta - 2.0) * ln_e / (ln_r + ln_e)
    assert abs((moved - beta) - expected) <= 1e-9 * (1.0 + abs(beta))


@FAST
@given(cd=CD, v_t=SPEED, ratio=WELL_POSED_RATIO, exponent=st.integers(min_value=1, max_value=12))
def test_beta_tends_to_2_as_c_init_tends_to_cd_steady(cd, v_t, ratio, exponent):
    v_i = ratio * v_t
    assert model.beta_exponent(cd, cd, v_i, v_t) == 2.0     # C_init = C_D^steady: beta = 2
    eps = 10.0 ** -exponent
    near = model.beta_exponent(cd * (1.0 + eps), cd, v_i, v_t) - 2.0
    nearer = model.beta_exponent(cd * (1.0 + eps / 10.0), cd, v_i, v_t) - 2.0
    assert 0.0 < near <= 1.01 * eps / math.log(v_i / v_t)
    assert 0.0 <= nearer <= 0.11 * near + 1e-15


@FAST
@given(cd=CD, v_t=SPEED, below=between(1e-3, 1.0))
def test_beta_refuses_an_acceleration(cd, v_t, below):
    """V_i <= V_T is no deceleration (after Eq. 10): a ValueError naming v_i."""
    rejects(lambda: model.beta_exponent(2.0 * cd, cd, v_t * below, v_t), 'v_i')


@FAST
@given(argument=st.sampled_from(['c_init', 'cd_steady', 'v_i', 'v_terminal']), bad=NON_POSITIVE)
def test_beta_refuses_non_physical_input(argument, bad):
    values = {'c_init': 3.0, 'cd_steady': 1.0, 'v_i': 9.0, 'v_terminal': 6.7, argument: bad}
    rejects(lambda: model.beta_exponent(**values), argument)


# ------------------------------------------------------------------------- F_D ~ V^beta, Eqs. 1, 9

@FAST
@given(v=SPEED, k=between(0.01, 10.0), rho=DENSITY, area=AREA, c_init=CD, v_i=SPEED, beta=BETA)
def test_drag_force_scales_as_speed_to_the_beta(v, k, rho, area, c_init, v_i, beta):
    """Eqs. 1 + 9: F_D = 1/2 rho S C_init V_i^(2 - beta) V^beta, so F_D(kV) / F_D(V) = k^beta."""
    force = model.model_drag_force(v, rho, area, c_init, v_i, beta)
    scaled = model.model_drag_force(k * v, rho, area, c_init, v_i, beta)
    assert math.isfinite(force) and force > 0.0 and math.isfinite(scaled)
    assert math.isclose(scaled / force, k ** beta, rel_tol=1e-9)
    # independent of the drag-function route: the closed V^beta form
    assert math.isclose(force, 0.5 * rho * area * c_init * v_i ** 2 * (v / v_i) ** beta,
                        rel_tol=1e-9)


@FAST
@given(v=st.lists(between(0.0, 500.0), min_size=1, max_size=20), c_init=CD, v_i=SPEED,
       beta=between(2.0, 12.0))
def test_drag_function_arrays_are_finite_and_match_scalars(v, c_init, v_i, beta):
    c = model.drag_function(np.array(v), c_init, v_i, beta)
    assert np.isfinite(c).all() and (c >= 0.0).all()
    np.testing.assert_allclose(c, [model.drag_function(x, c_init, v_i, beta) for x in v],
                               rtol=1e-12)


@FAST
@given(argument=st.sampled_from(['v', 'c_init', 'v_i', 'beta']), bad=NOT_FINITE)
def test_drag_function_refuses_non_finite_input(argument, bad):
    values = {'v': 7.0, 'c_init': 3.0, 'v_i': 9.0, 'beta': 4.0, argument: bad}
    rejects(lambda: model.drag_function(**values), argument)


@FAST
@given(v_i=NON_POSITIVE, beta_below_2=between(0.0, 2.0, exclude_max=True))
def test_drag_function_refuses_bad_v_i_and_zero_speed_below_beta_2(v_i, beta_below_2):
    rejects(lambda: model.drag_function(5.0, 3.0, v_i, 4.0), 'v_i')
    # beta < 2: C = C_init (V/V_i)^(beta - 2) diverges at V = 0
    rejects(lambda: model.drag_function(0.0, 3.0, 9.0, beta_below_2), 'v')


@FAST
@given(argument=st.sampled_from(['air_density', 'area']), bad=NON_POSITIVE)
def test_model_drag_force_refuses_non_physical_density_or_area(argument, bad):
    values = {'v': 7.0, 'air_density': 1.2, 'area': 16.0, 'c_init': 3.0, 'v_i': 9.0,
              'beta': 4.0, argument: bad}
    rejects(lambda: model.model_drag_force(**values), argument)


# -------------------------------------------------------------------------- V_T, delta (Eqs. 4, 6)

@FAST
@given(mass=MASS, rho=DENSITY, area=AREA, cd=CD, k=between(0.01, 100.0))
def test_terminal_speed_is_finite_and_grows_as_the_root_of_the_mass(mass, rho, area, cd, k):
    v_t = model.terminal_speed(mass, rho, area, cd)
    assert math.isfinite(v_t) and v_t > 0.0
    assert math.isclose(model.terminal_speed(k * mass, rho, area, cd), math.sqrt(k) * v_t,
                        rel_tol=1e-12)
    assert math.isclose(model.terminal_speed(mass, k * rho, area, cd), v_t / math.sqrt(k),
                        rel_tol=1e-12)


@FAST
@given(argument=st.sampled_from(['mass', 'air_density', 'area', 'cd_steady', 'gravity']),
       bad=NON_POSITIVE)
def test_terminal_speed_refuses_non_physical_input(argument, bad):
    values = {'mass': 45.4, 'air_density': 1.19, 'area': 16.4, 'cd_steady': 1.0,
              'gravity': STANDARD_GRAVITY, argument: bad}
    rejects(lambda: model.terminal_speed(**values), argument)


@FAST
@given(diameter=DIAMETER, a=between(-1e3, 1e3), v=st.one_of(SPEED, SPEED.map(lambda x: -x)),
       k=between(0.01, 100.0))
def test_acceleration_modulus_is_finite_and_scales(diameter, a, v, k):
    """Eq. 6: delta = D |a| / V_rel^2 >= 0, linear in D and |a|, inverse square in V_rel."""
    delta = model.acceleration_modulus(diameter, a, v)
    assert math.isfinite(delta) and delta >= 0.0
    assert model.acceleration_modulus(diameter, -a, -v) == delta
    assert math.isclose(model.acceleration_modulus(k * diameter, a, v), k * delta, rel_tol=1e-12,
                        abs_tol=1e-300)   # subnormal |a| loses relative precision
    assert math.isclose(model.acceleration_modulus(diameter, a, k * v), delta / k ** 2,
                        rel_tol=1e-12, abs_tol=1e-300)


@FAST
@given(bad=NON_POSITIVE, not_finite=NOT_FINITE)
def test_acceleration_modulus_refuses_non_physical_input(bad, not_finite):
    rejects(lambda: model.acceleration_modulus(bad, 3.0, 10.0), 'diameter')
    rejects(lambda: model.acceleration_modulus(2.0, not_finite, 10.0), 'acceleration')
    rejects(lambda: model.acceleration_modulus(2.0, 3.0, not_finite), 'v_rel')
    rejects(lambda: model.acceleration_modulus(2.0, 3.0, 0.0), 'v_rel')


# --------------------------------------------------------------------------- disk, Eqs. 11-12

@FAST
@given(d1=between(0.0, 10.0), d2=between(0.0, 10.0))
def test_disk_drag_coefficient_is_finite_and_non_decreasing(d1, d2):
    low, high = sorted((d1, d2))
    c_low, c_high = model.disk_drag_coefficient(low), model.disk_drag_coefficient(high)
    assert math.isfinite(c_low) and math.isfinite(c_high)
    assert model.DISK_CD_STEADY <= c_low <= c_high
    np.testing.assert_allclose(model.disk_drag_coefficient(np.array([low, high])), [c_low, c_high],
                               rtol=1e-15)


@FAST
@given(delta=between(0.0, 10.0 - 1e-6), h=between(0.0, 1e-6))
def test_disk_drag_coefficient_changes_by_less_than_3_percent_on_any_tiny_step(delta, h):
    """Eqs. 11-12 are meant to meet at delta = 0.3; rounded as printed they step by 2.4 % there."""
    here = model.disk_drag_coefficient(delta)
    assert abs(model.disk_drag_coefficient(delta + h) - here) < 0.03 * here


def test_disk_drag_coefficient_step_at_0_3_is_the_papers_rounding():
    below = model.disk_drag_coefficient(math.nextafter(0.3, 0.0))
    at = model.disk_drag_coefficient(0.3)
    eq11 = 1.1 * 4.67 ** (0.3 ** 0.65)          # 2.226
    eq12 = (20.0 * 0.3) ** 0.46                  # 2.280
    assert below == pytest.approx(eq11, rel=1e-12) and at == pytest.approx(eq12, rel=1e-12)
    assert 0.01 < (at - below) / at < 0.03       # not continuous, but within the rounding


@FAST
@given(below=st.floats(max_value=0.0, exclude_max=True, allow_nan=False),
       above=st.floats(min_value=10.0, exclude_min=True, allow_nan=False), bad_cd=NON_POSITIVE,
       not_finite=NOT_FINITE)
def test_disk_drag_coefficient_refuses_delta_outside_eqs_11_12(below, above, bad_cd, not_finite):
    rejects(lambda: model.disk_drag_coefficient(below), 'delta')
    rejects(lambda: model.disk_drag_coefficient(above), 'delta')
    rejects(lambda: model.disk_drag_coefficient(not_finite), 'delta')
    rejects(lambda: model.disk_drag_coefficient(0.5, bad_cd), 'cd_steady')


# --------------------------------------------------------------------------- Eqs. 14-16

@FAST
@given(v_i=SPEED, rho=DENSITY, area=AREA, c_init=CD, mass=MASS, u1=between(0.0, 1e3),
       u2=between(0.0, 1e3))
def test_free_deceleration_speed_falls_monotonically_from_v_i(v_i, rho, area, c_init, mass, u1,
                                                              u2):
    t_decel = model.deceleration_timescale(v_i, rho, area, c_init, mass)
    t1, t2 = sorted((u1 * t_decel, u2 * t_decel))
    v1 = model.free_deceleration_speed(t1, v_i, rho, area, c_init, mass)
    v2 = model.free_deceleration_speed(t2, v_i, rho, area, c_init, mass)
    assert math.isfinite(v1) and math.isfinite(v2)
    assert 0.0 < v2 <= v1 <= v_i
    assert model.free_deceleration_speed(0.0, v_i, rho, area, c_init, mass) == v_i
    # at t = T_decel the speed has halved (Eq. 15)
    assert math.isclose(model.free_deceleration_speed(t_decel, v_i, rho, area, c_init, mass),
                        v_i / 2.0, rel_tol=1e-12)


@FAST
@given(v_i=SPEED, rho=DENSITY, area=AREA, c_init=CD, mass=MASS, diameter=DIAMETER,
       u=between(1e-3, 100.0))
def test_free_deceleration_obeys_eq14_at_the_constant_modulus_of_eq16(v_i, rho, area, c_init,
                                                                      mass, diameter, u):
    """
    Eq. 15 differentiated numerically satisfies Eq. 14, m a = -1/2 C_init S rho V^2.

    Its acceleration modulus (Eq. 6) is Eq. 16's constant delta_i = C_init D S rho / 2m.
    """
    t_decel = model.deceleration_timescale(v_i, rho, area, c_init, mass)
    t, h = u * t_decel, 1e-4 * t_decel * (1.0 + u)
    speed = model.free_deceleration_speed(t, v_i, rho, area, c_init, mass)
    a = (model.free_deceleration_speed(t + h, v_i, rho, area, c_init, mass)
         - model.free_deceleration_speed(t - h, v_i, rho, area, c_init, mass)) / (2.0 * h)
    assert a < 0.0
    assert math.isclose(mass * a, -0.5 * c_init * area * rho * speed ** 2, rel_tol=1e-5)
    delta_i = model.free_deceleration_modulus(c_init, diameter, area, rho, mass)
    assert math.isfinite(delta_i) and delta_i > 0.0
    assert math.isclose(model.acceleration_modulus(diameter, a, speed), delta_i, rel_tol=1e-5)


@FAST
@given(argument=st.sampled_from(['v_i', 'air_density', 'area', 'c_init', 'mass']),
       bad=NON_POSITIVE, t_bad=st.one_of(st.floats(max_value=0.0, exclude_max=True,
                                                   allow_nan=False), NOT_FINITE))
def test_free_deceleration_refuses_non_physical_input(argument, bad, t_bad):
    values = {'v_i': 20.0, 'air_density': 1.19, 'area': 16.4, 'c_init': 3.0, 'mass': 45.4}
    rejects(lambda: model.free_deceleration_speed(1.0, **{**values, argument: bad}), argument)
    rejects(lambda: model.free_deceleration_speed(t_bad, **values), 't')


@FAST
@given(argument=st.sampled_from(['c_init', 'diameter', 'area', 'air_density', 'mass']),
       bad=NON_POSITIVE)
def test_free_deceleration_modulus_refuses_non_physical_input(argument, bad):
    values = {'c_init': 3.0, 'diameter': 4.6, 'area': 16.4, 'air_density': 1.19, 'mass': 45.4,
              argument: bad}
    rejects(lambda: model.free_deceleration_modulus(**values), argument)


# --------------------------------------------------------------------------- atmosphere

@FAST
@given(h1=between(*model.ISA_ALTITUDE_RANGE), h2=between(*model.ISA_ALTITUDE_RANGE))
def test_isa_density_is_finite_positive_and_falls_with_altitude(h1, h2):
    low, high = sorted((h1, h2))
    rho_low, rho_high = model.isa_density(low), model.isa_density(high)
    assert 0.0 < rho_high <= rho_low < 1.5
    if high - low >= 1.0:
        assert rho_high < rho_low
    # continuous, through the tropopause too: 1 mm changes it by far less than 1e-6
    assert abs(model.isa_density(min(low + 1e-3, model.ISA_ALTITUDE_RANGE[1])) - rho_low) \
        < 1e-6 * rho_low


@FAST
@given(bad=st.one_of(st.floats(max_value=model.ISA_ALTITUDE_RANGE[0], exclude_max=True),
                     st.floats(min_value=model.ISA_ALTITUDE_RANGE[1], exclude_min=True),
                     NOT_FINITE))
def test_isa_density_refuses_altitudes_outside_the_isa_range(bad):
    rejects(lambda: model.isa_density(bad), 'altitude')


# --------------------------------------------------------------------------- validity checks

ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)


@FAST
@given(c_init=ANY_FLOAT, v_i=ANY_FLOAT, v_f=ANY_FLOAT, delta_i=st.none() | ANY_FLOAT)
def test_validity_checks_never_raise_and_judge_by_the_papers_bounds(c_init, v_i, v_f, delta_i):
    checks = model.validity_checks(c_init, v_i, v_f, delta_i)
    names = ['v_i_above_v_terminal', 'c_init_positive', 'speed_ratio_below_4']
    assert [c.name for c in checks] == names + ([] if delta_i is None else ['delta_i_below_1'])
    assert all(c.level in model.LEVELS and c.message for c in checks)
    level = {c.name: c.level for c in checks}
    assert model.worst_level(checks) == max(level.values(), key=model.LEVELS.index)
    finite = math.isfinite(v_i) and math.isfinite(v_f)
    near_terminal = finite and 0.0 < v_f < v_i < 1.15 * v_f
    assert (level['v_i_above_v_terminal'] == 'warn') == near_terminal
    assert (level['v_i_above_v_terminal'] == 'error') == (not finite or v_i <= v_f)
    assert (level['c_init_positive'] == 'ok') == (math.isfinite(c_init) and c_init > 0.0)
    assert (level['speed_ratio_below_4'] == 'ok') == (finite and v_f > 0.0 and v_i / v_f < 4.0)
    if delta_i is not None:
        expected = ('ok' if delta_i <= 1.0 else 'warn' if delta_i <= 5.0 else 'error') \
            if math.isfinite(delta_i) else 'error'
        assert level['delta_i_below_1'] == expected


# --------------------------------------------------------------------------- forecast, Eqs. 19-20

@st.composite
def decelerations(draw, theta0=st.just(0.0)):
    """
    (drop, c_init, v_i, beta, v0, theta0).

    A post-inflation state above V_T, beta from Eq. 10.
    """
    mass, cd, rho = draw(between(1.0, 5000.0)), draw(between(0.3, 2.0)), draw(between(0.1, 1.3))
    # the canopy sized for a terminal speed of a parachute (2-50 m/s), Eq. 4 with a = 0
    v_t = draw(between(2.0, 50.0))
    area = 2.0 * mass * STANDARD_GRAVITY / (rho * cd * v_t ** 2)
    assume(area <= 1.0e4)
    drop = DropParameters(payload_mass=mass, canopy_area=area,
                          canopy_diameter=draw(between(0.5, 60.0)),
                          # enclosed air up to the payload's mass (the C-9's is 1/5 of it)
                          chute_air_volume=draw(between(0.0, 1.0)) * mass / rho, cd_steady=cd,
                          air_density=rho)
    c_init = drop.cd_steady * draw(between(0.8, 5.0))
    v_i = v_t * draw(between(1.02, 3.9))
    beta = model.beta_exponent(c_init, drop.cd_steady, v_i, v_t)
    assume(0.5 <= beta <= 40.0)
    return drop, c_init, v_i, beta, v_t * draw(between(1.02, 4.0)), draw(theta0)


@SLOW
@given(case=decelerations())
def test_vertical_forecast_from_above_v_t_falls_monotonically_to_v_t(case):
    drop, c_init, v_i, beta, v0, theta0 = case
    v_t = model.terminal_speed(drop.payload_mass, drop.air_density, drop.canopy_area,
                               drop.cd_steady)
    f = forecast(drop, c_init, v_i, beta, 0.0, v0, theta0, horizon=120.0)
    assert np.isfinite(f.points()).all()
    assert f.speed[0] == v0
    assert (np.diff(f.speed) <= 1e-6 * v0).all()
    # it never undershoots V_T going straight down
    assert (f.speed >= v_t * (1.0 - 1e-5)).all()
    assert math.isclose(f.v_terminal, v_t, rel_tol=1e-9)
    assert f.reached_terminal and abs(f.speed[-1] - v_t) <= 0.0101 * v_t
    # decelerating straight down the risers carry more than the weight: F_r = W - m a > W
    assert (f.riser_load >= drop.weight * (1.0 - 1e-6)).all()
    np.testing.assert_array_equal(f.theta, 0.0)


@SLOW
@given(case=decelerations(theta0=between(0.05, 1.5)))
def test_inclined_forecast_falls_while_above_v_t_and_turns_downward(case):
    """
    With theta > 0 the weight's component W cos(theta) < W: above V_T the speed falls (Eq. 20).

    The path turns towards the vertical (Eq. 19) and the altitude falls.
    """
    drop, c_init, v_i, beta, v0, theta0 = case
    f = forecast(drop, c_init, v_i, beta, 0.0, v0, theta0, horizon=120.0)
    assert np.isfinite(f.points()).all()
    above = f.speed > f.v_terminal
    first_below = int(np.argmin(above)) if not above.all() else len(above)
    assert (np.diff(f.speed[:first_below]) <= 1e-6 * v0).all()
    assert (np.diff(f.theta) <= 1e-9).all() and (f.theta > 0.0).all()
    assert (np.diff(f.altitude) <= 1e-9).all()


@SLOW
@given(case=decelerations(), rate=between(0.05, 0.95))
def test_vertical_forecast_from_below_v_t_rises_monotonically(case, rate):
    drop, c_init, v_i, beta, _, theta0 = case
    v_t = model.terminal_speed(drop.payload_mass, drop.air_density, drop.canopy_area,
                               drop.cd_steady)
    f = forecast(drop, c_init, v_i, beta, 0.0, rate * v_t, theta0, horizon=120.0)
    assert np.isfinite(f.points()).all()
    assert (np.diff(f.speed) >= -1e-6 * v_t).all()
    assert (f.speed <= v_t * (1.0 + 1e-5)).all()


def assert_same_motion(fast, ref, horizon, rtol=1e-4):
    """
    Two integrations of one motion agree on their common time span.

    Both stop at the first output point where the motion has settled, so where the speed
    crosses the stop band between two output points one may stop a point before the other:
    their point counts may differ by one, and the end of one need not be an output time of the
    other. The speed and theta are compared on the shorter span, each interpolated onto the
    output times of the fast forecast within it.
    """
    end = min(fast.t[-1], ref.t[-1])
    assert max(fast.t[-1], ref.t[-1]) - end <= 1.01 * (fast.t[1] - fast.t[0])
    if fast.reached_terminal != ref.reached_terminal:
        # only when the motion settles within one output step of the horizon
        assert end >= fast.t[0] + horizon - 1.01 * (fast.t[1] - fast.t[0])
    grid = fast.t[fast.t <= end]
    assert len(grid) >= 2
    for name in ('speed', 'theta'):
        a = np.interp(grid, fast.t, getattr(fast, name))
        b = np.interp(grid, ref.t, getattr(ref, name))
        np.testing.assert_allclose(a, b, rtol=rtol, atol=1e-6 if name == 'theta' else 0.0,
                                   err_msg=name)


@settings(max_examples=30, deadline=None)
@given(case=decelerations(theta0=between(0.0, 1.5)))
def test_fast_forecast_agrees_with_solve_ivp_on_random_drops(case):
    drop, c_init, v_i, beta, v0, theta0 = case
    fast = forecast(drop, c_init, v_i, beta, 0.0, v0, theta0, horizon=10.0)
    ref = forecast_reference(drop, c_init, v_i, beta, 0.0, v0, theta0, horizon=10.0)
    assert_same_motion(fast, ref, horizon=10.0)


@pytest.mark.parametrize('theta0', [0.0, 1.0])
def test_random_drop_comparison_catches_a_one_percent_drag_error(monkeypatch, theta0):
    """The comparison above can fail: a fast forecast whose drag is 1 % high is refused."""
    import decel_drag_ros.physics.forecast as forecast_module
    steps = forecast_module._STEPS
    monkeypatch.setattr(forecast_module, '_STEPS', lambda f_i, *rest: steps(1.01 * f_i, *rest))
    drop = DropParameters(payload_mass=45.36, canopy_area=16.4, canopy_diameter=4.57,
                          chute_air_volume=7.5, cd_steady=1.02, air_density=1.186)
    v_t = model.terminal_speed(drop.payload_mass, drop.air_density, drop.canopy_area,
                               drop.cd_steady)
    c_init, v_i = 3.12 * drop.cd_steady, 1.33 * v_t
    beta = model.beta_exponent(c_init, drop.cd_steady, v_i, v_t)
    fast = forecast(drop, c_init, v_i, beta, 0.0, v_i, theta0, horizon=10.0)
    ref = forecast_reference(drop, c_init, v_i, beta, 0.0, v_i, theta0, horizon=10.0)
    with pytest.raises(AssertionError):
        assert_same_motion(fast, ref, horizon=10.0)


@SLOW
@given(mass=between(1.0, 5000.0), area=between(0.5, 2000.0), rho=between(0.1, 1.3),
       c_init=between(0.3, 5.0), v_i=between(1.0, 200.0), t0=between(-1e6, 1e6))
def test_force_free_constant_c_forecast_is_eq15(mass, area, rho, c_init, v_i, t0):
    """No weight, no added air, beta = 2: Eq. 20 is Eq. 14, whose solution is Eq. 15."""
    drop = DropParameters(payload_mass=mass, canopy_area=area, canopy_diameter=1.0,
                          chute_air_volume=0.0, cd_steady=1.0, air_density=rho)
    t_decel = model.deceleration_timescale(v_i, rho, area, c_init, mass)
    f = forecast(drop, c_init, v_i, 2.0, t0, v_i, 0.0, horizon=20.0 * t_decel,
                 output_dt=t_decel / 10.0, gravity=0.0)
    assert np.isfinite(f.points()).all()
    exact = model.free_deceleration_speed(np.maximum(f.t - t0, 0.0), v_i, rho, area, c_init, mass)
    np.testing.assert_allclose(f.speed, exact, rtol=1e-4)


@FAST
@given(argument=st.sampled_from(['c_init', 'v_i', 'beta', 'v0', 'output_dt']), bad=NON_POSITIVE)
def test_forecast_refuses_non_physical_state(argument, bad):
    drop = DropParameters(payload_mass=45.4, canopy_area=16.4, canopy_diameter=4.6,
                          chute_air_volume=7.5, cd_steady=1.0, air_density=1.19)
    values = {'c_init': 3.0, 'v_i': 9.0, 'beta': 5.0, 't0': 0.0, 'v0': 9.0, 'theta0': 0.3,
              argument: bad}
    rejects(lambda: forecast(drop, **values, horizon=1.0), argument)


@FAST
@given(theta0=st.one_of(st.floats(max_value=0.0, exclude_max=True), st.floats(min_value=math.pi),
                        st.just(math.nan)),
       horizon=NON_POSITIVE, stop=st.one_of(st.floats(max_value=0.0), st.floats(min_value=1.0)),
       gravity=st.one_of(st.floats(max_value=0.0, exclude_max=True), NOT_FINITE),
       t0=NOT_FINITE)
def test_forecast_refuses_bad_angle_horizon_tolerance_gravity_and_start(theta0, horizon, stop,
                                                                        gravity, t0):
    drop = DropParameters(payload_mass=45.4, canopy_area=16.4, canopy_diameter=4.6,
                          chute_air_volume=7.5, cd_steady=1.0, air_density=1.19)
    state = (drop, 3.0, 9.0, 5.0)
    rejects(lambda: forecast(*state, 0.0, 9.0, theta0, horizon=1.0), 'theta0')
    rejects(lambda: forecast(*state, 0.0, 9.0, 0.3, horizon=horizon), 'horizon')
    rejects(lambda: forecast(*state, 0.0, 9.0, 0.3, horizon=1.0, stop_fraction=stop),
            'stop_fraction')
    rejects(lambda: forecast(*state, 0.0, 9.0, 0.3, horizon=1.0, gravity=gravity), 'gravity')
    rejects(lambda: forecast(*state, t0, 9.0, 0.3, horizon=1.0), 't0')
    rejects(lambda: forecast(None, 3.0, 9.0, 5.0, 0.0, 9.0, 0.3), 'drop')
