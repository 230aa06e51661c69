"""
Every bundled drop's ``decel-drag replay --json`` against the truth its recording stores.

``replay --json`` is the path other tools read; the check is at the requirement tolerances,
for the first published estimate (what a range engineer acts on) and the final one. The
requirements and the measured misses are defined here once: the live node's ``/diagnostics``
(``test_live_truth.py``) and the report's tables (``test_report.py``) are checked against the
same truth with them.

Tolerances are the requirements: C_init 5 %, V_i 3 %, beta 5 %, V_T 2 %, t_f 20 ms. delta(t_i)
= D a_i / V_i^2 with the deceleration a_i proportional to C_init V_i^2 at a given drop, so it
carries C_init's error: its tolerance is C_init's, 5 %. Where today's estimate misses one, the
case is a strict expected failure stating the measured miss.
"""
import json

import pytest

import ros_helpers
from conftest import BAGS, CONFIG
from decel_drag_ros.recording.bag import Recording

pytestmark = pytest.mark.integration

#: relative tolerances (t_f: absolute, s)
RELATIVE = {'c_init': 0.05, 'v_i': 0.03, 'beta': 0.05, 'delta_i': 0.05}
T_F = 0.020
V_TERMINAL = 0.02
#: (bag, estimate) -> the measured miss today (strict expected failures)
MISSES = {
    ('full_scale_navy', 'first'): 'measured: first beta +6.9 %',
    ('half_scale_c9', 'first'): 'measured: first beta -5.5 %',
}
NAMES = sorted(path.stem for path in BAGS.glob('*.mcap'))


@pytest.fixture(scope='module')
def replays():
    """Return name -> (replay --json, stored truth) of every bundled drop."""
    found = {}
    for name in NAMES:
        run = ros_helpers.run('decel-drag', 'replay', BAGS / f'{name}.mcap', '--params-file',
                              CONFIG / f'{name}.yaml', '--json')
        assert run.returncode == 0, run.stderr
        found[name] = json.loads(run.stdout), Recording(BAGS / f'{name}.mcap').truth()
    return found


def requirement_misses(values, truth, v_terminal):
    """
    Return the quantities outside their requirements, {name: signed miss as text, or 'unknown'}.

    Parameters
    ----------
    values : mapping
        An estimate: ``c_init``, ``v_i`` (m/s), ``beta``, ``delta_i`` and ``t_inflation_end``
        (s, the recording's clock); None where unknown.
    truth : mapping
        The recording's stored truth (the same keys, and ``v_terminal``).
    v_terminal : float or None
        The estimated terminal speed, m/s.

    """
    estimate = {**values, 'v_terminal': v_terminal}
    found = {key: 'unknown' for key in (*RELATIVE, 't_inflation_end', 'v_terminal')
             if estimate[key] is None}
    for key, tolerance in {**RELATIVE, 'v_terminal': V_TERMINAL}.items():
        error = None if key in found else estimate[key] / truth[key] - 1.0
        if error is not None and not abs(error) <= tolerance:
            found[key] = f'{error:+.1%}'
    if 't_inflation_end' not in found:
        t_f_error = values['t_inflation_end'] - truth['t_inflation_end']
        if not abs(t_f_error) <= T_F:
            found['t_inflation_end'] = f'{1e3 * t_f_error:+.1f} ms'
    return found


def truth_case(name, which):
    """
    Return the test case of drop ``name``'s ``which`` ('first' or 'final') estimate.

    A strict expected failure where :data:`MISSES` states a measured miss.
    """
    miss = MISSES.get((name, which))
    marks = [pytest.mark.xfail(strict=True, reason=miss)] if miss else []
    return pytest.param(name, which, marks=marks, id=f'{name}-{which}')


#: every bundled drop's first published and final estimate
CASES = [truth_case(name, which) for name in NAMES for which in ('first', 'final')]


@pytest.mark.parametrize('name, which', CASES)
def test_replay_json_meets_the_stored_truth(replays, name, which):
    summary, truth = replays[name]
    values = summary['first_published'] if which == 'first' else summary
    assert values is not None, 'no estimate published'
    assert not requirement_misses(values, truth, summary['v_terminal'])
