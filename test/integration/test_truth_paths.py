"""
Every bundled drop's ``decel-drag replay --json`` against the truth its recording stores.

``replay --json`` is the path other tools read; the check is at the requirement tolerances,
for the first published estimate (what a range engineer acts on) and the final one. The live
node's path is checked against the same truth in ``test_live.py``; the report's tables in
``test_report.py``.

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
    ('control_beta2', 'first'): 'measured: first beta -5.7 %',
    ('fault_injection', 'first'): 'measured: first C_init -7.4 %, V_i +4.2 %, beta -7.3 %, '
                                  'delta_i -6.9 %',
    ('full_scale_cross', 'first'): 'measured: first C_init -7.9 %, V_i +4.7 %, beta -7.8 %, '
                                   'delta_i -7.2 %',
    ('half_scale_c9', 'first'): 'measured: first C_init -7.5 %, V_i +4.4 %, beta -12.1 %, '
                                'delta_i -7.4 %',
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


def _case(name, which):
    miss = MISSES.get((name, which))
    marks = [pytest.mark.xfail(strict=True, reason=miss)] if miss else []
    return pytest.param(name, which, marks=marks, id=f'{name}-{which}')


@pytest.mark.parametrize('name, which', [_case(name, which) for name in NAMES
                                         for which in ('first', 'final')])
def test_replay_json_meets_the_stored_truth(replays, name, which):
    summary, truth = replays[name]
    values = summary['first_published'] if which == 'first' else summary
    assert values is not None, 'no estimate published'
    errors = {key: values[key] / truth[key] - 1.0 for key in RELATIVE}
    misses = {key: f'{error:+.1%}' for key, error in errors.items()
              if abs(error) > RELATIVE[key]}
    assert not misses, misses
    assert abs(values['t_inflation_end'] - truth['t_inflation_end']) <= T_F
    assert summary['v_terminal'] == pytest.approx(truth['v_terminal'], rel=V_TERMINAL)
