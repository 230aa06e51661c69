"""The chained ideal drop: inflation into Eq. 20, Table-3 row and validity checks."""
import math

import numpy as np
import pytest

from decel_drag_ros import model
from decel_drag_ros.drop import DropParameters
from decel_drag_ros.physics.trajectory import paper_drop

pytestmark = pytest.mark.unit

C9 = DropParameters(payload_mass=45.36, canopy_area=16.4, canopy_diameter=4.57,
                    chute_air_volume=8.6, cd_steady=1.02, air_density=1.186)


@pytest.fixture(scope='module')
def run():
    return paper_drop(C9, b0=0.5, sc_f=52.0, t_fill=0.8, v0=35.0, theta0=1.2, dt=0.001)


def test_end_of_inflation_fixes_the_post_inflation_law(run):
    j = int(np.argmax(run.inflated))                      # first post-inflation sample
    assert run.t[j] == run.t[j - 1] == 0.8
    assert run.c_init == pytest.approx(52.0 / C9.canopy_area)
    assert run.v_i == run.speed[j] == run.speed[j - 1]
    assert run.theta[j] == run.theta[j - 1]
    assert run.drag[j] == pytest.approx(run.drag[j - 1])  # F_D continuous: C(t_f) = C_init
    v_t = math.sqrt(2 * C9.weight / (C9.air_density * C9.canopy_area * C9.cd_steady))
    assert run.v_terminal == pytest.approx(v_t)
    row = run.table3
    assert row.c_init_ratio == pytest.approx(52.0 / (C9.canopy_area * C9.cd_steady))
    assert row.speed_ratio == pytest.approx(run.v_i / v_t)
    assert row.beta == pytest.approx(2 + math.log(row.c_init_ratio) / math.log(row.speed_ratio))
    # the added air mass starts to act: F_r drops by rho v_chute |a| at t_f (Eq. 20 vs Eq. 17)
    a_post = (run.speed[j + 1] - run.speed[j]) / (run.t[j + 1] - run.t[j])
    jump = run.riser_load[j - 1] - run.riser_load[j]
    assert jump == pytest.approx(-C9.air_density * C9.chute_air_volume * a_post, rel=0.02)
    assert row.delta_i == pytest.approx(C9.canopy_diameter * abs(a_post) / run.v_i ** 2, rel=0.02)


def test_drag_function_decays_to_cd_steady(run):
    post = run.inflated
    eq9 = run.c_init * (run.speed[post] / run.v_i) ** (run.beta - 2)
    np.testing.assert_allclose(run.drag_function[post], eq9, rtol=1e-9)
    assert run.drag_function[-1] == pytest.approx(C9.cd_steady, rel=0.01 * run.beta)
    assert abs(run.speed[-1] - run.v_terminal) <= 0.01 * run.v_terminal
    assert run.riser_load[-1] == pytest.approx(C9.weight, rel=0.03)
    infl = ~run.inflated
    np.testing.assert_allclose(run.drag_function[infl] * C9.canopy_area,
                               0.5 + 51.5 * (run.t[infl] / 0.8) ** 6, rtol=1e-9)


def test_series_are_finite_and_continuous(run):
    for name in ('speed', 'theta', 'altitude', 'downrange', 'drag', 'riser_load', 'drag_function'):
        assert np.isfinite(getattr(run, name)).all(), name
    assert np.all(np.diff(run.t) >= 0)
    assert np.max(np.abs(np.diff(run.altitude))) < 0.1 and np.all(np.diff(run.altitude) <= 0)
    assert np.max(np.abs(np.diff(run.speed))) < 1.0


def test_checks_and_fixed_end():
    short = paper_drop(C9, 0.5, 52.0, 0.8, 35.0, 1.2, t_end=1.5)
    assert short.t[-1] == pytest.approx(1.5)
    names = [c.name for c in short.checks]
    assert names == ['v_i_above_v_terminal', 'c_init_positive', 'speed_ratio_below_4',
                     'delta_i_below_1']
    levels = {c.name: c.level for c in short.checks}
    assert levels['v_i_above_v_terminal'] == 'ok'
    assert levels['delta_i_below_1'] == ('ok' if short.delta_i <= 1 else 'warn')
    assert model.worst_level(short.checks) in ('ok', 'warn')


def test_no_deceleration_is_a_value_error():
    # a very slow, long inflation ends below V_T: beta is undefined (Eq. 10)
    with pytest.raises(ValueError, match='must exceed v_terminal'):
        paper_drop(C9, 0.5, 52.0, 3.0, 8.0, 0.2)
    with pytest.raises(ValueError, match='sc_f'):
        paper_drop(C9, 0.5, 0.4, 0.8, 35.0, 1.2)
