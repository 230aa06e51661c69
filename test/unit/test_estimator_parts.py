"""
The estimator's parts, each built alone with named arguments and fed a few samples.

The knob table, the input gate (value and stamp checks, clock jumps), the phase detector, the
output scheduler, the drag-law tests of an identified end of inflation and the estimate status.
"""
import math
from dataclasses import fields
from types import SimpleNamespace

import numpy as np
import pytest

from decel_drag_ros.estimation.drag_law import (InflationPeak, TfVotes,
                                                acceleration_modulus_at_t_i, drag_area_growing,
                                                drag_area_stops_growing, early_drag_area,
                                                early_level)
from decel_drag_ros.drop import DropParameters
from decel_drag_ros.estimation.estimate_status import ESTIMATE_STATUS, estimate_status
from decel_drag_ros.estimation.estimator_config import EstimatorConfig
from decel_drag_ros.estimation.fusion import robust_inliers
from decel_drag_ros.events import ERROR, OK, WARN, AirspeedSample, Estimate, RiserLoadSample
from decel_drag_ros.estimation.input_gate import (JUMP_SAMPLES, STAMP_AHEAD, STAMP_BEHIND,
                                                  StampGate, airspeed_value, load_reject_reason)
from decel_drag_ros.estimation.input_monitor import InputMonitor
from decel_drag_ros.ros.parameters import PARAMETERS
from decel_drag_ros.estimation.phases import (DECELERATION, INFLATION, JOINED_AFTER_LINE_STRETCH,
                                              LINE_STRETCH, TERMINAL, WAITING, PhaseDetector)
from decel_drag_ros.estimation.scheduler import OutputScheduler

pytestmark = pytest.mark.unit


# ----------------------------------------------------------------------------- knobs

def test_every_knob_carries_its_unit_range_and_description():
    for f in fields(EstimatorConfig):
        assert set(f.metadata) == {'unit', 'limits', 'description'}, f.name
        assert f.metadata['description'].endswith('.'), f.name
        assert '\n' not in f.metadata['description'], f.name
    limits = {f.name: f.metadata['limits'] for f in fields(EstimatorConfig)}
    assert limits['forecast_period'] == (0.0, 0.05)
    assert limits['dead_cell_samples'] == (1, 100000)
    assert limits['riser_cells'] is None


def test_the_knob_parameters_are_made_from_the_field_data():
    spec = PARAMETERS['min_slope_change']
    assert (spec.kind, spec.default, spec.unit, spec.limits) == ('double', 0.5, '1/s',
                                                                 (0.0, 1000.0))
    assert spec.description.startswith('Smallest drop of d ln F_r/dt')
    assert PARAMETERS['airspeed_spike_samples'][:4] == ('int', 5, '', (0, 1000))
    assert 'riser_cells' not in PARAMETERS and 'forecast_period' not in PARAMETERS


def test_the_range_check_reads_the_field_limits():
    EstimatorConfig(forecast_horizon=600.0)
    with pytest.raises(ValueError, match=r'^forecast_horizon=600.5 is outside the allowed range '
                                         r'0 < forecast_horizon <= 600$'):
        EstimatorConfig(forecast_horizon=600.5)


def test_the_class_documents_each_knob_from_its_data():
    doc = EstimatorConfig.__doc__
    assert '    airspeed_lag : float or None\n        First-order time constant' in doc
    assert doc.count(' : ') == len(fields(EstimatorConfig))


# ----------------------------------------------------------------------------- input gate

@pytest.mark.parametrize('tension, reason', [
    (100.0, ''), (-4.0, ''), (-6.0, 'negative load'), (math.nan, 'non-finite load'),
    (math.inf, 'non-finite load'), (2.0e3, 'absurd load > 2000 N'), (1999.0, '')])
def test_load_values_are_checked_against_the_weight_and_the_limit(tension, reason):
    assert load_reject_reason(tension, weight=50.0, negative_load_limit=0.1,
                              max_load=2.0e3) == reason


def _air(stamp, vx=0.0, vy=0.0, vz=-20.0, topic='air'):
    return AirspeedSample(topic, stamp, vx, vy, vz, 'map')


@pytest.mark.parametrize('velocity, speed, reason', [
    ((3.0, 0.0, -4.0), 5.0, ''),
    ((0.1, 0.0, -0.1), math.nan, 'zero airspeed (< 0.5 m/s)'),
    ((300.0, 0.0, 0.0), math.nan, 'airspeed above 200 m/s'),
    ((math.inf, 0.0, -1.0), math.nan, 'non-finite airspeed'),
    ((0.0, 0.0, 20.0), math.nan, 'negative airspeed (velocity points upwards)')])
def test_airspeed_values_are_checked(velocity, speed, reason):
    got_speed, got_reason = airspeed_value(_air(1.0, *velocity), min_airspeed=0.5,
                                           max_airspeed=200.0)
    assert got_reason == reason
    assert got_speed == pytest.approx(speed, nan_ok=True)


class _Gate:
    """
    A StampGate on its own monitor, recording its resets and the samples it releases.

    (each pushed again, as the estimator does).
    """

    def __init__(self, threshold=0.5):
        self.monitor = InputMonitor(stale_timeout=0.5, hold=1.0)
        self.resets, self.released = [], []
        self.gate = StampGate(monitor=self.monitor, time_jump_threshold=threshold,
                              reset=self._reset, dispatch=self._dispatch)
        self.now = -math.inf

    def _reset(self, reason):
        """Forget the topics' clocks, as the estimator's reset does."""
        self.resets.append(reason)
        self.monitor.clear()
        self.gate.restart()
        self.now = -math.inf

    def _dispatch(self, sample):
        self.released.append(sample)
        self.push(sample, airspeed=type(sample) is AirspeedSample)

    def push(self, sample, airspeed=False):
        """
        Return the stamp the gate takes ``sample`` at.

        (None: dropped or held), taken as a consumer would: accepted and the latest input time
        advanced.
        """
        ts = self.monitor.stats(sample.topic)
        stamp = self.gate.check(ts, sample.topic, sample, self.now, airspeed=airspeed)
        if stamp is not None:
            self.gate.accept(ts, stamp, airspeed=airspeed)
            self.now = max(self.now, stamp)
        return stamp

    def faults(self, topic):
        return sorted(reason for (t, reason) in self.monitor.faults if t == topic)


def _load(stamp, topic='/drop/riser_load/r0'):
    return RiserLoadSample(topic, stamp, 'r0', 400.0)


def test_bad_duplicate_and_out_of_order_stamps_are_rejected_and_counted():
    g = _Gate()
    assert g.push(_load(0.0)) is None
    assert g.push(_load(math.nan)) is None
    assert [g.push(_load(t)) for t in (1.000, 1.002, 1.002, 1.001, 1.004)] == \
        [1.000, 1.002, None, None, 1.004]
    ts = g.monitor.topics['/drop/riser_load/r0']
    assert (ts.count, ts.invalid, ts.stamp_outliers) == (3, 4, 0)
    assert g.faults('/drop/riser_load/r0') == [
        'duplicate stamp', 'invalid stamp nan', 'out-of-order stamp', 'zero stamp']


def test_a_few_stamps_far_ahead_are_held_then_rejected_as_outliers():
    g = _Gate()
    stamps = [1.0 + 0.002 * k for k in range(20)]
    assert all(g.push(_load(t)) == t for t in stamps)
    assert g.push(_load(9.0)) is None and g.push(_load(9.002)) is None   # held
    assert g.push(_load(1.040)) == 1.040       # the old clock goes on: the held were outliers
    ts = g.monitor.topics['/drop/riser_load/r0']
    assert (ts.invalid, ts.stamp_outliers) == (2, 2)
    assert g.faults('/drop/riser_load/r0') == [STAMP_AHEAD]
    assert g.released == [] and g.resets == []


def test_jump_samples_on_a_new_clock_ahead_are_released_as_a_gap():
    g = _Gate()
    for k in range(20):
        g.push(_load(1.0 + 0.002 * k))
    ahead = [_load(9.0 + 0.002 * k) for k in range(JUMP_SAMPLES)]
    assert [g.push(s) for s in ahead] == [None] * JUMP_SAMPLES
    assert g.released == ahead and g.resets == []
    ts = g.monitor.topics['/drop/riser_load/r0']
    assert (ts.count, ts.last_stamp, ts.stamp_outliers) == (25, ahead[-1].stamp, 0)
    assert g.push(_load(9.010)) == 9.010


def test_a_riser_clock_jumping_back_resets():
    g = _Gate()
    for k in range(20):
        g.push(_load(5.0 + 0.002 * k))
    back = [_load(1.0 + 0.002 * k) for k in range(JUMP_SAMPLES)]
    for s in back:
        g.push(s)
    assert g.resets == ['time jumped backwards from 5.038 s to 1.000 s on /drop/riser_load/r0']
    assert g.released == back
    ts = g.monitor.topics['/drop/riser_load/r0']
    assert (ts.count, ts.last_stamp) == (JUMP_SAMPLES, back[-1].stamp)


def test_an_airspeed_clock_jumping_back_is_rebased_on_the_loads():
    g = _Gate()
    for k in range(10):
        g.push(_air(5.0 + 0.02 * k), airspeed=True)
        g.push(_load(5.0 + 0.02 * k + 0.01))
    for k in range(JUMP_SAMPLES):
        g.push(_air(2.0 + 0.02 * k), airspeed=True)
    assert g.resets == []
    # the jump's first sample comes one airspeed period after the last accepted one
    assert g.gate.airspeed_offset == pytest.approx(5.18 + g.gate.airspeed_period - 2.0)
    assert g.faults('air') == [f'sensor clock jumped by {-g.gate.airspeed_offset:+.3f} s: '
                               'stamps re-based']
    assert g.push(_air(2.0 + 0.02 * JUMP_SAMPLES), airspeed=True) == pytest.approx(
        2.0 + 0.02 * JUMP_SAMPLES + g.gate.airspeed_offset)


def test_an_airspeed_clock_jumping_back_after_the_loads_stopped_resets():
    g = _Gate()
    for k in range(10):
        g.push(_load(5.0 + 0.02 * k + 0.01))
        g.push(_air(5.0 + 0.02 * k), airspeed=True)
    for k in range(3):                          # the loads have stopped: no clock to re-base on
        g.push(_air(5.2 + 0.02 * k), airspeed=True)
    for k in range(JUMP_SAMPLES):
        g.push(_air(2.0 + 0.02 * k), airspeed=True)
    assert g.resets == ['time jumped backwards from 5.240 s to 2.000 s on air']
    assert g.gate.airspeed_offset == 0.0


def test_a_stamp_far_behind_its_own_clock_is_an_outlier():
    g = _Gate(threshold=0.5)
    for k in range(10):
        g.push(_air(5.0 + 0.02 * k), airspeed=True)
    assert g.push(_air(3.0), airspeed=True) is None
    assert g.push(_air(5.2), airspeed=True) == 5.2
    assert g.faults('air') == [STAMP_BEHIND]


def test_restart_forgets_the_held_samples_and_the_sensor_clock():
    g = _Gate()
    for k in range(20):
        g.push(_load(1.0 + 0.002 * k))
    g.push(_load(9.0))
    g.gate.airspeed_offset = 3.0
    g.gate.restart()
    assert g.gate.airspeed_offset == 0.0
    assert g.push(_load(1.040)) == 1.040
    assert g.monitor.topics['/drop/riser_load/r0'].stamp_outliers == 0


def test_lost_messages_are_counted_from_the_running_period():
    g = _Gate()
    ts = g.monitor.stats('t')
    lost = [g.gate.accept(ts, stamp) for stamp in (1.00, 1.01, 1.02, 1.03, 1.07, 1.08)]
    assert lost == [0, 0, 0, 0, 3, 0]
    assert (ts.lost, ts.count, ts.last_stamp) == (3, 6, 1.08)
    assert ts.period == pytest.approx(0.01)
    assert g.gate.loads_since_airspeed == 6


def test_the_airspeed_period_is_a_running_mean_of_its_intervals():
    g = _Gate()
    ts = g.monitor.stats('air')
    for k in range(40):
        g.gate.accept(ts, 1.0 + 0.05 * k, airspeed=True)
    assert g.gate.airspeed_period == pytest.approx(0.05, rel=0.02)
    assert g.gate.loads_since_airspeed == 0


# ----------------------------------------------------------------------------- phase detector

W = 100.0      # weight in the phase tests, N


def _phases(threshold=0.1, timeout=10.0):
    return PhaseDetector(weight=W, v_terminal=7.0, line_stretch_threshold=threshold,
                         rearm_timeout=timeout)


def _feed(detector, loads, t0=1.0, dt=0.002):
    """Return what watch_line_stretch says for each of ``loads`` (N), one every ``dt`` s."""
    return [detector.watch_line_stretch(t0 + dt * k, f) for k, f in enumerate(loads)]


def test_line_stretch_after_three_totals_above_the_learned_level():
    detector = _phases()
    said = _feed(detector, [W, W + 0.5, W - 0.5] * 20 + [W + 30.0] * 3)
    assert said[:-1] == [''] * 62 and said[-1] == LINE_STRETCH
    assert detector.phase == INFLATION and not detector.joined
    assert detector.t_quiet == pytest.approx(1.0 + 0.002 * 59)     # the last quiet total
    assert detector.base == pytest.approx(W, abs=0.5)


def test_two_totals_above_are_no_line_stretch():
    detector = _phases()
    said = _feed(detector, [W] * 30 + [W + 30.0] * 2 + [W] * 5)
    assert set(said) == {''} and detector.phase == WAITING


def test_first_loads_past_line_stretch_are_a_drop_joined_after_it():
    detector = _phases()
    said = _feed(detector, [3.0 * W, 3.1 * W, 3.2 * W])
    assert said == ['', '', JOINED_AFTER_LINE_STRETCH]
    assert detector.phase == INFLATION and detector.joined and detector.t_quiet == 1.0


def test_a_level_falling_well_below_is_learned_again():
    detector = _phases()
    _feed(detector, [W] * 30)
    _feed(detector, [0.0] * 30, t0=2.0)                 # released from hanging at the weight
    assert detector.base == pytest.approx(0.0, abs=1e-9) and detector.phase == WAITING
    assert _feed(detector, [0.5 * W] * 3, t0=3.0)[-1] == LINE_STRETCH


def test_terminal_once_the_speed_is_within_one_percent_of_v_t():
    detector = _phases()
    _feed(detector, [W] * 10 + [2.0 * W] * 3)
    detector.watch_terminal(3.0, 7.0)
    assert detector.phase == INFLATION                   # not before the end of inflation
    detector.end_inflation()
    detector.watch_terminal(3.1, 7.1)
    assert detector.phase == DECELERATION
    detector.watch_terminal(3.2, 7.05)
    assert (detector.phase, detector.t_terminal) == (TERMINAL, 3.2)


def test_rearm_after_terminal_descent_held_and_after_quiet_loads():
    detector = _phases(timeout=10.0)
    _feed(detector, [W] * 10 + [2.0 * W] * 3)
    detector.note_total(1.5, 2.0 * W)
    detector.end_inflation()
    detector.watch_terminal(4.0, 7.0)
    assert detector.rearm_due(8.9, refining=False) == ''
    assert detector.rearm_due(9.0, refining=True) == ''
    assert detector.rearm_due(9.0, refining=False) == 'terminal descent for 5.0 s'
    detector.note_total(9.5, 1.1 * W)                    # quiet: within 0.2 W of the weight
    assert detector.rearm_due(11.5, refining=True) == 'quiet loads for 10 s'


def test_a_terminal_descent_joined_while_waiting_is_said_once():
    detector = _phases()
    _feed(detector, [W] * 10)
    descending = SimpleNamespace(ready=True, speed=7.2, theta=0.1)
    said = [detector.joined_descent(2.0 + 0.2 * k, fusion=descending) for k in range(10)]
    assert said == [False] * 5 + [True] + [False] * 4
    hanging = SimpleNamespace(ready=True, speed=7.0, theta=1.2)
    other = _phases()
    _feed(other, [W] * 10)
    assert not any(other.joined_descent(2.0 + 0.2 * k, fusion=hanging) for k in range(10))


# ----------------------------------------------------------------------------- output scheduler

def test_diagnostics_are_due_a_period_after_the_start_and_after_each_output():
    schedule = OutputScheduler()
    assert not schedule.diagnostics_due(1.0)            # nothing before the first input
    schedule.start(1.0, diagnostics_period=0.5)
    assert schedule.t_start == 1.0
    assert [schedule.diagnostics_due(t) for t in (1.2, 1.49, 1.5)] == [False, False, True]
    schedule.diagnostics_made(1.5, diagnostics_period=0.25)  # a period changed at run time
    assert [schedule.diagnostics_due(t) for t in (1.7, 1.75)] == [False, True]


def test_periodic_work_is_due_at_the_start_then_every_forecast_period():
    schedule = OutputScheduler()
    assert not schedule.periodic_due(1.0)
    schedule.start(1.0, diagnostics_period=0.5)
    due = []
    for k in range(11):
        t = 1.0 + 0.01 * k
        due.append(schedule.periodic_due(t))
        if due[-1]:
            schedule.periodic_done(t, forecast_period=0.05)
    assert due == [True] + [False] * 4 + [True] + [False] * 4 + [True]


def test_identifications_and_anchorings_are_due_at_line_stretch_then_periodically():
    schedule = OutputScheduler()
    assert not schedule.check_due(2.0, inflation_check_period=0.25)
    assert schedule.anchor_due(2.0) and not schedule.anchor_due(2.125)
    schedule.line_stretch(2.125)
    assert schedule.anchor_due(2.125) and not schedule.anchor_due(2.32)
    assert schedule.anchor_due(2.33)
    checks = [schedule.check_due(2.125 + 0.0625 * k, inflation_check_period=0.25)
              for k in range(9)]
    assert checks == [True, False, False, False, True, False, False, False, True]


def test_the_refinement_is_due_once_and_waits_for_the_airspeed():
    schedule = OutputScheduler()
    schedule.schedule_refinement(3.0, refine_delay=1.5)
    assert schedule.refine_at == 4.5

    def due(now, samples, last):
        return schedule.refinement_due(now, airspeed_samples=samples, last_airspeed=last,
                                       refine_delay=1.5, forecast_period=0.05)

    assert not due(4.4, samples=100, last=4.4)          # not yet
    assert not due(4.5, samples=30, last=4.5)           # too few airspeed samples: put off
    assert schedule.refine_at == pytest.approx(4.55)
    assert not due(4.55, samples=100, last=4.4)         # the last one too old: put off
    assert schedule.refine_at == pytest.approx(4.60)
    assert due(4.6, samples=100, last=4.59)
    assert schedule.refine_at is None and not due(5.0, samples=100, last=5.0)
    schedule.schedule_refinement(3.0, refine_delay=1.5)
    assert due(7.5, samples=0, last=-math.inf)          # 2 refine_delay past due: no more waiting


# ----------------------------------------------------------------------------- drag-law tests

class _History:
    """
    A fused history.

    Loads every ``dt`` s from line stretch at 0 s until ``end`` s (now) at a constant 20 m/s, the
    drag area growing as t^6 until ``fill`` s, constant after (``load`` overrides F).
    """

    def __init__(self, fill=1.0, end=1.5, dt=0.002, load=None):
        self.t = np.arange(0.0, end + 1e-9, dt)
        area = np.minimum(np.maximum(self.t, 1e-3) / fill, 1.0) ** 6
        self.f = 400.0 * area if load is None else load(self.t)
        self.v = np.full_like(self.t, 20.0)

    def arrays(self, t0):
        sel = self.t >= t0
        return self.t[sel], self.v[sel], self.f[sel], np.zeros(sel.sum())


def test_the_drag_area_grows_during_the_inflation_and_not_after_it():
    assert drag_area_growing(_History(fill=1.0, end=0.5), now=0.5, window=0.03,
                             t_line_stretch=0.0)
    assert not drag_area_growing(_History(fill=1.0, end=1.2), now=1.2, window=0.03,
                                 t_line_stretch=0.0)
    slow = _History(end=1.2, load=lambda t: 400.0 * np.exp(0.5 * t))   # below 3 / tau
    assert not drag_area_growing(slow, now=1.2, window=0.03, t_line_stretch=0.0)


def test_the_drag_area_stops_growing_at_the_end_of_inflation_only():
    history = _History(fill=1.0)

    def stops(t_f, min_slope_change=0.5):
        return drag_area_stops_growing(history, t_f=t_f, t_line_stretch=0.0, peak_load=400.0,
                                       min_slope_change=min_slope_change)

    assert stops(1.0)
    assert not stops(1.3)                              # flat before: no end there
    assert not stops(1.0, min_slope_change=100.0)      # the rate must drop by at least this
    history = _History(load=lambda t: np.where(t <= 1.0, 400.0, 400.0 * np.exp(10.0 - 10.0 * t)))
    assert not stops(1.0)                              # a falling load with no growth before


def test_the_early_level_is_the_mean_load_just_after_line_stretch():
    window_load = _History(end=0.2, load=lambda t: np.where((t >= 0.05) & (t <= 0.15), 100.0,
                                                            500.0))
    assert early_level(window_load, t_line_stretch=0.0) == pytest.approx(100.0)
    assert early_level(_History(end=0.1), t_line_stretch=0.0) is None   # not yet in
    sparse = _History(end=0.2, dt=0.08, load=lambda t: 10.0 + t * t)    # one sample inside
    assert early_level(sparse, t_line_stretch=0.0) == pytest.approx(10.0 + 0.032 / 3)


def test_the_early_drag_area_is_the_mean_load_over_the_speed_squared_then():
    history = _History(end=0.2, load=lambda t: np.where((t >= 0.05) & (t <= 0.15), 100.0, 5.0))
    assert early_drag_area(history, t_line_stretch=0.0) == pytest.approx(100.0 / 20.0 ** 2)
    assert early_drag_area(_History(end=0.1), t_line_stretch=0.0) is None


def _peak_passed(t, load, speed, *, early_load, early_area, wait=0.012):
    """Feed an :class:`InflationPeak` a load history; return the times it reads passed."""
    peak = InflationPeak()
    passed = []
    for k in range(len(t)):
        peak.note(t[k], load[k], drag_area=load[k] / speed[k] ** 2, early_area=early_area)
        if peak.passed(now=t[k], load=load[k], early_load=early_load, wait=wait):
            passed.append(t[k])
    return np.array(passed), peak


def test_the_inflation_peak_is_the_opening_peak_or_the_peak_after_the_area_grew():
    t = np.arange(0.0, 3.0, 0.002)
    # the opening peak at 1 s, 3x the early level: passed 12 ms after it
    opening = 100.0 + 200.0 * np.exp(-((t - 1.0) / 0.2) ** 2)
    passed, peak = _peak_passed(t, opening, np.full_like(t, 40.0), early_load=100.0,
                                early_area=100.0 / 40.0 ** 2)
    # 98 % of the 300 N peak: 6 N below it, 0.175 s of the bell's width after it
    assert passed[0] == pytest.approx(1.0 + 0.2 * math.sqrt(-math.log(1.0 - 6.0 / 200.0)),
                                      abs=0.003)
    assert peak.t == pytest.approx(1.0) and peak.load == pytest.approx(300.0)
    # the line-stretch snatch (0.1 s) stays the largest load; the speed falls from 48 to 8 m/s
    # while the drag area grows 30 times; the second peak (1.6 s) is the one waited for
    speed = 48.0 - 40.0 * np.clip(t / 1.8, 0.0, 1.0)
    snatch = (26000.0 * np.exp(-((t - 0.1) / 0.1) ** 2)
              + 23000.0 * np.exp(-((t - 1.6) / 0.25) ** 2))
    early_area = 26000.0 / 47.0 ** 2
    passed, _ = _peak_passed(t, snatch, speed, early_load=26000.0, early_area=early_area)
    second = (t > 1.0) & (snatch < 0.98 * snatch[t > 1.0].max())
    assert passed[0] == pytest.approx(t[second & (t > 1.6)][0], abs=0.003)
    # the same loads at a constant speed: the area never grows 3 times, nothing is waited for
    passed, _ = _peak_passed(t, snatch, np.full_like(t, 48.0), early_load=26000.0,
                             early_area=early_area)
    assert len(passed) == 0


def test_identifications_agree_within_two_load_periods_and_at_least_6_ms():
    votes = TfVotes()
    assert [votes.vote(t_f, load_period=0.002) for t_f in (1.000, 1.005, 1.010, 1.020)] == \
        [1, 2, 3, 1]
    assert votes.vote(1.035, load_period=0.01) == 2    # 20 Hz loads: 20 ms agree
    votes.clear()
    assert votes.count == 0 and votes.vote(1.035, load_period=0.01) == 1


def test_delta_at_t_i_vanishes_where_the_drag_balances_the_weight():
    drop = DropParameters(payload_mass=45.4, canopy_area=9.6, canopy_diameter=3.5,
                          chute_air_volume=3.0, cd_steady=0.8, air_density=1.1868)
    v_balance = math.sqrt(2.0 * drop.weight / (drop.air_density * drop.canopy_area * 0.9))
    assert acceleration_modulus_at_t_i(drop, c_init=0.9, v_i=v_balance, theta_f=0.0) == \
        pytest.approx(0.0, abs=1e-12)
    # flying level, the whole drag decelerates the payload and the canopy's air
    v = 40.0
    drag = 0.5 * drop.air_density * drop.canopy_area * 0.9 * v * v
    a = drag / (drop.payload_mass + drop.air_density * drop.chute_air_volume)
    assert acceleration_modulus_at_t_i(drop, c_init=0.9, v_i=v, theta_f=math.pi / 2) == \
        pytest.approx(drop.canopy_diameter * a / v ** 2)


# ----------------------------------------------------------------------------- estimate status

def _status(estimate, **overrides):
    arguments = dict(airspeed_lag=None, load_scale=None, refined_stamp=None, rearms=0, resets=0,
                     drops=0, rearm_note=None, check_messages={}, every_cell_dead=False,
                     drag_law_known=False, withheld='')
    arguments.update(overrides)
    return estimate_status(estimate, **arguments)


def test_the_status_says_what_the_estimator_waits_for_with_empty_unknowns():
    status = _status(Estimate(cd_steady=0.8, v_terminal=7.0))
    assert (status.name, status.level) == (ESTIMATE_STATUS, OK)
    assert status.message == 'waiting for line stretch'
    assert status.values['c_init'] == '' and status.values['v_terminal'] == '7'
    assert status.values['drops'] == '0' and 'nan' not in status.values.values()


def test_the_status_names_the_drag_law_and_each_failed_check_worst_level_first():
    est = Estimate(phase='deceleration', c_init=0.91234, beta=1.5, cd_steady=0.8,
                   t_inflation_end=12.3456789, checks={'v_i': 'ok', 'delta_i': 'warn'})
    ok = _status(Estimate(phase='deceleration', c_init=0.91234, beta=1.5))
    assert ok.message == 'drag law: C_init=0.9123, beta=1.5'
    status = _status(est, check_messages={'delta_i': 'delta_i too large'}, refined_stamp=14.0,
                     rearms=2, drops=3, drag_law_known=True)
    assert (status.level, status.message) == (WARN, 'delta_i too large')
    assert status.values['check delta_i'] == 'warn' and status.values['check v_i'] == 'ok'
    assert status.values['t_inflation_end'] == '12.345679'
    assert (status.values['rearms'], status.values['drops']) == ('2', '3')
    assert status.values['refined_stamp'] == '14.000000'


def test_a_withheld_estimate_and_dead_cells_lead_the_message():
    withheld = _status(Estimate(phase='inflation'), withheld='no airspeed sample',
                       every_cell_dead=True)
    assert withheld.level == ERROR
    assert withheld.message == ('estimate withheld: no airspeed sample; no riser load measured '
                                '(every cell dead): the end of inflation cannot be identified')
    assert _status(Estimate(phase='inflation'), every_cell_dead=True).level == ERROR
    degraded = _status(Estimate(phase='deceleration', c_init=0.9, beta=1.5),
                       withheld='riser-load gap', every_cell_dead=True, drag_law_known=True)
    assert degraded.level == WARN
    assert degraded.message.startswith('estimate degraded: riser-load gap; no riser load '
                                       'measured (every cell dead): drag and forecasts from')


def test_after_a_rearm_the_note_comes_with_what_the_estimator_waits_for():
    status = _status(Estimate(), rearm_note=(WARN, 're-armed for the next drop (quiet)'))
    assert status.level == WARN
    assert status.message == 're-armed for the next drop (quiet); waiting for line stretch'


def test_the_speed_fits_leave_out_the_samples_far_off_the_fit():
    rng = np.random.default_rng(7)
    residual = rng.normal(0.3, 0.5, 200)
    residual[[20, 120]] = [0.3 + 5.0, 0.3 - 4.0]
    # 6 scaled MADs of a 0.5 m/s scatter: 3 m/s about the median keeps everything but the spikes
    kept = robust_inliers(residual)
    assert list(np.flatnonzero(~kept)) == [20, 120]
    # about 0 instead of the median, the floor of 1 m/s holds a spread that small
    tight = np.array([0.0, 0.01, -0.01, 0.02, -0.02, 0.9, -0.95, 1.2])
    assert list(robust_inliers(tight, centre=0.0)) == [True] * 7 + [False]
    assert list(robust_inliers(tight + 0.5, centre=0.0)) == [True] * 5 + [False, True, False]
