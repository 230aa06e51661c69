"""
Every bundled drop's ``decel-drag replay --json`` against the truth its recording stores.

``replay --json`` is the path other tools read; the check is at the requirement tolerances,
for the first published estimate (what a range engineer acts on) and the final one. The
requirements and the measured misses are defined here once: the live node's ``/diagnostics``
(``test_live_truth.py``) and the report's tables (``test_report.py``) are checked against the
same truth with them.

Tolerances are the requirements: C_init 5 %, V_i 3 %, beta 5 %, V_T 2 %, t_f 20 ms. delta(t_i)
= D a_i / V_i^2 with the deceleration a_i proportional to C_init V_i^2 at a given drop, so it
carries C_init's error: its tolerance is C_init's, 5 %. The inflation law S C = b0 + b1 tau^6
(Eq. 18) is judged by the two drag areas it is made of, each a measured load over a dynamic
pressure as C_init is, so at C_init's 5 %: b0, the drag area at line stretch, and the law at the
estimate's own end of inflation, b0 + b1 t_fill^6, which is S C_init there (b1 alone carries
six times the fill time's error besides: 20 ms of a 1 s fill is 12 %, no requirement of its
own). Where today's estimate misses one, the case is a strict expected failure stating the
measured miss.
"""
import json

import pytest
from mcap.reader import make_reader

import ros_helpers
from conftest import BAGS, CONFIG
from decel_drag_ros.commands import campaign
from decel_drag_ros.recording.bag import Recording
from decel_drag_ros.sim.presets import write_params_file

pytestmark = pytest.mark.integration

#: relative tolerances (t_f: absolute, s)
RELATIVE = {'c_init': 0.05, 'v_i': 0.03, 'beta': 0.05, 'delta_i': 0.05}
T_F = 0.020
V_TERMINAL = 0.02
#: relative tolerance of the inflation law's drag areas: b0, and b0 + b1 t_fill^6 (C_init's)
DRAG_AREA = RELATIVE['c_init']
#: (bag, estimate) -> the measured miss today (strict expected failures)
MISSES = {
    ('full_scale_navy', 'first'): 'measured: first beta +6.9 %',
    ('half_scale_c9', 'first'): 'measured: first beta -5.5 %',
}
NAMES = sorted(path.stem for path in BAGS.glob('*.mcap'))


@pytest.fixture(scope='module')
def replays():
    """Return name -> (replay --json, stored truth, true inflation) of every bundled drop."""
    found = {}
    for name in NAMES:
        run = ros_helpers.run('decel-drag', 'replay', BAGS / f'{name}.mcap', '--params-file',
                              CONFIG / f'{name}.yaml', '--json')
        assert run.returncode == 0, run.stderr
        found[name] = (json.loads(run.stdout), Recording(BAGS / f'{name}.mcap').truth(),
                       inflation_truth(BAGS / f'{name}.mcap'))
    return found


def replay_values(summary, which):
    """Return the ``which`` ('first', 'final') estimate of a ``replay --json`` summary."""
    if which == 'final':
        return summary
    first = summary['first_published']
    return None if first is None else {**first, 't_line_stretch': summary['t_line_stretch']}


def inflation_areas(b0, b1, fill_time):
    """Return the inflation law's drag areas (m^2): {'b0': at line stretch, 'area_f': at t_f}."""
    return {'b0': b0, 'area_f': b0 + b1 * fill_time ** 6}


def inflation_truth(recording):
    """Return the simulated inflation law's drag areas, read from the MCAP file independently."""
    with open(recording, 'rb') as f:
        simulation = {m.name: m.metadata for m in make_reader(f).iter_metadata()}['simulation']
    return inflation_areas(float(simulation['b0']), float(simulation['b1']),
                           float(simulation['fill_time']))


def requirement_misses(values, truth, v_terminal, inflation=None):
    """
    Return the quantities outside their requirements, {name: signed miss as text, or 'unknown'}.

    Parameters
    ----------
    values : mapping
        An estimate: ``c_init``, ``v_i`` (m/s), ``beta``, ``delta_i``, ``t_line_stretch`` and
        ``t_inflation_end`` (s, the recording's clock), ``b0`` (m^2), ``b1`` (m^2/s^6); None
        where unknown.
    truth : mapping
        The recording's stored truth (the same keys, and ``v_terminal``).
    v_terminal : float or None
        The estimated terminal speed, m/s.
    inflation : mapping, optional
        The true inflation law's drag areas (:func:`inflation_truth`); without it, the
        estimate's b0 and b1 are not judged.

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
    if inflation is not None:
        keys = ('b0', 'b1', 't_line_stretch', 't_inflation_end')
        if any(values[key] is None for key in keys):
            found['inflation law'] = 'unknown'
        else:
            areas = inflation_areas(values['b0'], values['b1'],
                                    values['t_inflation_end'] - values['t_line_stretch'])
            for key, area in areas.items():
                error = area / inflation[key] - 1.0
                if not abs(error) <= DRAG_AREA:
                    found[key] = f'{error:+.1%}'
    return found


def truth_case(name, which, misses=MISSES):
    """
    Return the test case of drop ``name``'s ``which`` ('first' or 'final') estimate.

    A strict expected failure where ``misses`` (:data:`MISSES`, :data:`CAMPAIGN_MISSES`) states a
    measured miss.
    """
    miss = misses.get((name, which))
    marks = [pytest.mark.xfail(strict=True, reason=miss)] if miss else []
    return pytest.param(name, which, marks=marks, id=f'{name}-{which}')


#: every bundled drop's first published and final estimate
CASES = [truth_case(name, which) for name in NAMES for which in ('first', 'final')]

#: the small campaign every test run draws (``decel-drag simulate --campaign N --seed``)
SMALL_SEED = 2025
#: drops of the small campaign inside the paper's validity (V_i / V_T), among its first ten,
#: judged against their stored truth through replay, the report and the live node
JUDGED = ('drop_000', 'drop_003', 'drop_004', 'drop_006', 'drop_007', 'drop_009')
#: (drop, estimate) -> the measured miss today (strict expected failures)
CAMPAIGN_MISSES = {
    ('drop_004', 'first'): 'measured: first C_init +5.1 %, beta +10.2 %',
    ('drop_004', 'final'): 'measured: final C_init +6.2 %, V_i -5.0 %, beta +16.3 %',
    ('drop_006', 'first'): 'measured: first C_init -8.9 %, V_i +7.3 %, beta -6.7 %, '
                           'delta_i -8.8 %',
    ('drop_006', 'final'): 'measured: final C_init -10.3 %, V_i +7.4 %, beta -7.3 %, '
                           'delta_i -10.0 %',
    ('drop_009', 'first'): 'measured: first C_init +34.3 %, V_i -12.6 %, beta +21.6 %, '
                           'delta_i +34.2 %, t_f +45.7 ms',
    ('drop_009', 'final'): 'measured: final C_init +34.3 %, V_i -12.6 %, beta +21.6 %, '
                           'delta_i +34.2 %, t_f +45.7 ms',
}
#: every judged campaign drop's first published and final estimate
CAMPAIGN_CASES = [truth_case(drop, which, CAMPAIGN_MISSES) for drop in JUDGED
                  for which in ('first', 'final')]


def write_judged_drops(directory):
    """
    Write the :data:`JUDGED` drops of the small campaign into ``directory``.

    Returns drop -> (recording, the node's params file: the drop's parameters and inputs).
    """
    paths = {}
    for drop in JUDGED:
        sim, _ = campaign.campaign_drop(SMALL_SEED, int(drop.split('_')[1]))
        paths[drop] = (sim.write(directory / f'{drop}.mcap'),
                       write_params_file(sim.drop, directory / f'{drop}.yaml',
                                         sim.field_parameters()))
    return paths


@pytest.mark.parametrize('name, which', CASES)
def test_replay_json_meets_the_stored_truth(replays, name, which):
    summary, truth, inflation = replays[name]
    values = replay_values(summary, which)
    assert values is not None, 'no estimate published'
    assert not requirement_misses(values, truth, summary['v_terminal'], inflation)
