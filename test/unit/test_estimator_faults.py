"""
Bad telemetry through the core.

It never raises, never yields non-finite output, is named in the diagnostics (topic and reason),
degrades or withholds the estimate, and recovery follows; stamp outliers and clock jumps, frozen
cells, a drop joined mid-way and lost input.
"""
import math
import re

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from decel_drag_ros.estimation.estimator import DropEstimator, EstimatorConfig
from decel_drag_ros.events import (ERROR, OK, WARN, AirspeedSample, DiagnosticsOutput, DragOutput,
                                   ForecastOutput, RiserLoadSample)
from decel_drag_ros.commands.simulate import simulate_drop

pytestmark = pytest.mark.unit

AIR = '/drop/airspeed'


@pytest.fixture(scope='module')
def sim():
    return simulate_drop('half_scale_cross', seed=0)


def _first_after(events, kind, stamp: float) -> int:
    """Index of the first ``kind`` sample of ``events`` stamped after ``stamp`` s."""
    return next(i for i, e in enumerate(events) if isinstance(e, kind) and e.stamp > stamp)


def _run(drop, events, **config):
    est = DropEstimator(drop, EstimatorConfig(**config))
    outputs = []
    for e in events:
        outputs.extend(est.push(e))
    for out in outputs:
        if isinstance(out, DragOutput):
            assert all(math.isfinite(x) for x in out[1:4])
        elif isinstance(out, ForecastOutput):
            assert np.isfinite(out.points).all()
    return est, outputs


class _Inputs:
    """The inputs statuses over a run: highest level and all messages."""

    def __init__(self, level, message):
        self.level, self.message = level, message


def _inputs_message(est, outputs=()):
    statuses = [o.statuses[1] for o in outputs if isinstance(o, DiagnosticsOutput)]
    statuses.append(est.diagnostics(est._now).statuses[1])
    return _Inputs(max(s.level for s in statuses), ' | '.join(s.message for s in statuses))


def _until(sim, dt):
    end = sim.truth['t_inflation_end'] + dt
    return [e for e in sim.events() if e.stamp <= end]


@pytest.mark.parametrize('values, reason', [
    ((math.nan, 0.0, -5.0), 'non-finite airspeed'), ((math.inf, 0.0, -5.0), 'non-finite airspeed'),
    ((0.0, 0.0, 0.0), 'zero airspeed'), ((-40.0, 0.0, 30.0), 'negative airspeed')])
def test_bad_airspeed_is_rejected_and_named(sim, values, reason):
    events = _until(sim, 0.2)
    k = _first_after(events, AirspeedSample, sim.truth['t_line_stretch'])
    events[k] = events[k]._replace(vx=values[0], vy=values[1], vz=values[2])
    est, outputs = _run(sim.drop, events)
    status = _inputs_message(est, outputs)
    assert status.level == WARN and AIR in status.message and reason in status.message
    assert est.estimate.t_inflation_end == pytest.approx(sim.truth['t_inflation_end'], abs=0.02)


@pytest.mark.parametrize('tension, reason', [(-5000.0, 'negative load'), (2e7, 'absurd load'),
                                             (math.nan, 'non-finite load')])
def test_bad_loads_are_rejected_and_named(sim, tension, reason):
    events = _until(sim, 0.2)
    k = _first_after(events, RiserLoadSample, sim.truth['t_line_stretch'] + 0.3)
    topic = events[k].topic
    events[k] = events[k]._replace(tension=tension)
    est, outputs = _run(sim.drop, events)
    status = _inputs_message(est, outputs)
    assert topic in status.message and reason in status.message
    assert est.estimate.t_inflation_end == pytest.approx(sim.truth['t_inflation_end'], abs=0.02)


def test_small_negative_cell_noise_is_kept():
    from decel_drag_ros.drop import DropParameters
    drop = DropParameters(45.4, 9.6, 3.5, 3.0, 0.8, 1.1868)
    seen = []
    est = DropEstimator(drop, observer=lambda t, f, v: seen.append(f))
    for k in range(5):
        est.push(RiserLoadSample('/drop/riser_load/r0', 1.0 + 0.002 * k, 'r0', -2.0))
    assert seen and seen[0] == -2.0
    assert est.monitor.topics['/drop/riser_load/r0'].invalid == 0


def test_spike_duplicates_and_out_of_order_stamps(sim):
    events = _until(sim, 0.2)
    k = _first_after(events, RiserLoadSample, sim.truth['t_line_stretch'] + 0.3)
    events[k] = events[k]._replace(tension=events[k].tension + 20000.0)    # single-sample spike
    events.insert(k + 8, events[k + 8])                                    # duplicate
    events.insert(k + 20, events[k + 10])                                  # out of order
    est, outputs = _run(sim.drop, events)
    message = _inputs_message(est, outputs).message
    for reason in ('spike', 'duplicate stamp', 'out-of-order stamp'):
        assert reason in message
    assert est.estimate.t_inflation_end == pytest.approx(sim.truth['t_inflation_end'], abs=0.02)


@pytest.mark.parametrize('gap', [0.1, 1.0])
def test_riser_gap_is_reported_and_estimation_recovers(sim, gap):
    t_a = sim.truth['t_line_stretch'] + 0.2
    events = [e for e in _until(sim, 0.3) if not (isinstance(e, RiserLoadSample)
                                                  and t_a <= e.stamp < t_a + gap)]
    est, outputs = _run(sim.drop, events)
    found = re.findall(r'gap of (\d+) ms', _inputs_message(est, outputs).message)
    assert found and abs(int(found[0]) - gap * 1e3) <= 5
    assert est.estimate.phase != 'waiting'


@pytest.mark.parametrize('stuck_from', [None, 0.3])
def test_dead_cell_is_named_and_compensated(sim, stuck_from):
    """r2 dead from the start (reads 0) or stuck at its reading 0.3 s after t_f."""
    t_stuck = None if stuck_from is None else sim.truth['t_inflation_end'] + stuck_from
    events, value = [], 0.0
    for e in _until(sim, 0.6):
        if isinstance(e, RiserLoadSample) and e.cell == 'r2':
            if t_stuck is None or e.stamp >= t_stuck:
                e = e._replace(tension=value)
            else:
                value = e.tension
        events.append(e)
    est, outputs = _run(sim.drop, events)
    status = _inputs_message(est, outputs)
    assert status.level == ERROR and 'r2' in status.message and 'dead cell' in status.message
    assert est.estimate.t_inflation_end == pytest.approx(sim.truth['t_inflation_end'], abs=0.02)


def test_riser_topic_that_never_publishes(sim):
    est, outputs = _run(sim.drop, _until(sim, 0.2), riser_cells=('r0', 'r1', 'r2', 'r3', 'r4'))
    status = _inputs_message(est, outputs)
    assert status.level == ERROR and 'r4' in status.message and 'never published' in status.message


def test_silent_airspeed_withholds_the_estimate(sim):
    events = [e for e in _until(sim, 0.2) if not isinstance(e, AirspeedSample)]
    est, outputs = _run(sim.drop, events)
    assert est.estimate.c_init is None and est.first_forecast is None
    assert not any(isinstance(o, (DragOutput, ForecastOutput)) for o in outputs)
    status = _inputs_message(est, outputs)
    assert status.level == ERROR and 'no airspeed' in status.message


def test_zero_stamps_are_rejected(sim):
    events = _until(sim, 0.2)
    events[100] = events[100]._replace(stamp=0.0)
    est, outputs = _run(sim.drop, events)
    assert 'zero stamp' in _inputs_message(est, outputs).message


def test_backward_time_jump_resets_and_the_estimate_returns(sim):
    events = _until(sim, 0.2)
    est, outputs = _run(sim.drop, events + events)      # a looped replay
    assert est.resets == 1
    assert 'time jumped backwards' in _inputs_message(est, outputs).message
    assert est.estimate.t_inflation_end == pytest.approx(sim.truth['t_inflation_end'], abs=0.02)


_finite = st.floats(allow_nan=True, allow_infinity=True, width=64)
_stamp = st.one_of(st.floats(0.0, 20.0), st.just(0.0), st.just(math.nan))
_sample = st.one_of(
    st.builds(AirspeedSample, st.just(AIR), _stamp, _finite, _finite, _finite, st.just('f')),
    st.builds(lambda t, c, x: RiserLoadSample(f'/drop/riser_load/{c}', t, c, x), _stamp,
              st.sampled_from(['r0', 'r1', 'r2']), _finite))


@settings(max_examples=60, deadline=None)
@given(st.lists(_sample, max_size=300))
def test_random_streams_never_raise_nor_emit_non_finite(samples):
    from decel_drag_ros.drop import DropParameters
    drop = DropParameters(45.4, 9.6, 3.5, 3.0, 0.8, 1.1868)
    est = DropEstimator(drop)
    for s in sorted(samples, key=lambda s: s.stamp if s.stamp == s.stamp else 0.0):
        for out in est.push(s):
            if isinstance(out, DragOutput):
                assert all(math.isfinite(x) for x in out[1:4])
            elif isinstance(out, ForecastOutput):
                assert np.isfinite(out.points).all()
            else:
                for status in out.statuses:
                    assert status.level in (OK, WARN, ERROR)
    assert not any('internal error' in r for (_, r) in est.monitor.faults)
    fusion = est._fusion
    assert len(fusion.t) <= fusion.history and len(est.monitor.faults) <= 64


def test_inputs_status_recovers_when_good_data_returns(sim):
    events = _until(sim, 1.0)
    k = _first_after(events, AirspeedSample, sim.truth['t_line_stretch'])
    events[k] = events[k]._replace(vx=math.nan)
    est, outputs = _run(sim.drop, events)
    diag = [o for o in outputs if isinstance(o, DiagnosticsOutput)]
    bad = [d for d in diag if 'non-finite airspeed' in d.statuses[1].message]
    assert bad and bad[0].statuses[1].level == WARN
    last = est.diagnostics(est._now).statuses[1]
    assert last.level == OK and last.message == 'ok'           # the fault has aged out


def test_airspeed_returning_during_inflation_releases_the_estimate(sim):
    t_back = sim.truth['t_line_stretch'] + 0.5
    events = [e for e in _until(sim, 0.3) if not (isinstance(e, AirspeedSample)
                                                  and e.stamp < t_back)]
    est, outputs = _run(sim.drop, events)
    e = est.estimate
    assert e.c_init is not None and e.t_inflation_end == pytest.approx(
        sim.truth['t_inflation_end'], abs=0.02)
    assert 'withheld' not in est.diagnostics(est._now).statuses[0].message


def test_unexpected_cell_is_reported_and_ignored(sim):
    events = []
    for e in _until(sim, 0.2):
        events.append(e)
        if isinstance(e, RiserLoadSample) and e.cell == 'r0':
            events.append(RiserLoadSample('/drop/riser_load/zz', e.stamp, 'zz', 1000.0))
    est, outputs = _run(sim.drop, events, riser_cells=('r0', 'r1', 'r2', 'r3'))
    assert 'zz: not an expected cell' in _inputs_message(est, outputs).message
    assert est.estimate.t_inflation_end == pytest.approx(sim.truth['t_inflation_end'], abs=0.02)


def test_memory_stays_bounded_over_a_long_descent(sim):
    """20 s of steady descent after the drop: every buffer stops at its bound."""
    import tracemalloc
    events = sim.events()
    est, _ = _run(sim.drop, events)
    t_end = events[-1].stamp
    w = sim.drop.weight / 4.0

    def tail(t0, seconds):
        for k in range(int(seconds / 0.002)):
            t = t0 + 0.002 * k
            for cell in ('r0', 'r1', 'r2', 'r3'):
                yield RiserLoadSample(f'/drop/riser_load/{cell}', t, cell, w + 0.1 * (k % 7))
            if k % 10 == 0:
                yield AirspeedSample(AIR, t, 0.5, 0.0, -est.v_terminal, 'f')

    for s in tail(t_end + 0.002, 9.0):
        est.push(s)
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    for s in tail(t_end + 9.002, 11.0):
        est.push(s)
    grown = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    fusion = est._fusion
    assert len(fusion.t) == fusion.t.maxlen and len(fusion.at) == fusion.at.maxlen
    assert grown < 2_000_000          # bytes: nothing accumulates per message


@pytest.mark.parametrize('skew', [-0.6, 0.6])
def test_topics_delivered_with_different_latencies(sim, skew):
    """Airspeed delivered 0.6 s late (or early) against the loads: no reset, no clock fault."""
    events = _until(sim, 0.3)
    air = [e for e in events if isinstance(e, AirspeedSample)]
    loads = [e for e in events if not isinstance(e, AirspeedSample)]
    key = [(e.stamp + (skew if isinstance(e, AirspeedSample) else 0.0), i)
           for i, e in enumerate(air + loads)]
    stream = [(air + loads)[i] for _, i in sorted(key)]
    est, outputs = _run(sim.drop, stream)
    message = _inputs_message(est, outputs).message
    assert est.resets == 0 and 'clock' not in message
    assert est.estimate.t_inflation_end == pytest.approx(sim.truth['t_inflation_end'], abs=0.02)


def test_an_airspeed_believed_again_after_its_spike_limit_gets_a_drag_output(sim):
    """
    A sensor that steps to +40 % for good (after the deceleration).

    The first ``airspeed_spike_samples`` samples are rejected as spikes without a drag output, the
    next one is believed again and gets one (at its stamp).
    """
    t_step = sim.truth['t_inflation_end'] + 3.0
    events = []
    for e in sim.events():
        if isinstance(e, AirspeedSample) and e.stamp >= t_step:
            e = e._replace(vx=1.4 * e.vx, vy=1.4 * e.vy, vz=1.4 * e.vz)
        events.append(e)
    est, outputs = _run(sim.drop, events)
    stepped = sorted(e.stamp for e in events
                     if isinstance(e, AirspeedSample) and e.stamp >= t_step)
    drags = {out.stamp for out in outputs if isinstance(out, DragOutput)}
    limit = EstimatorConfig().airspeed_spike_samples
    assert not drags & set(stepped[:limit])
    assert stepped[limit] in drags


def _clean(sim):
    est, _ = _run(sim.drop, sim.events())
    return est.estimate


def _outliers(est, topic):
    values = est.diagnostics(est._now).statuses[1].values
    return int(values.get(f'{topic} stamp outliers', '0'))


@pytest.mark.parametrize('shift', [0.06, 0.3, 0.6, -0.8, 3.0, -1.7e9])
def test_an_isolated_stamp_outlier_is_rejected_and_never_resets(sim, shift):
    """
    One riser sample stamped far ahead, far behind or in 1970 is rejected.

    The sample is 0.3 s after t_f; ahead is by 30 or more of its periods. It is counted on its
    topic, no reset, the estimate as on the clean drop.
    """
    events = sim.events()
    k = _first_after(events, RiserLoadSample, sim.truth['t_inflation_end'] + 0.3)
    topic = events[k].topic
    events[k] = events[k]._replace(stamp=events[k].stamp + shift)
    est, outputs = _run(sim.drop, events)
    assert est.resets == 0
    assert _outliers(est, topic) == 1
    assert 'stamp far' in _inputs_message(est, outputs).message
    clean = _clean(sim)
    assert est.estimate.c_init == pytest.approx(clean.c_init, rel=1e-3)
    assert est.estimate.t_inflation_end == pytest.approx(clean.t_inflation_end, abs=1e-3)
    assert est.estimate.phase == 'terminal'


def test_one_percent_of_stamps_in_1970(sim):
    """
    Every 100th sample of every topic stamped in 1970 (the epoch lost).

    Each one rejected and counted on its topic, no reset, the estimate as on the clean drop.
    """
    events = sim.events()
    injected = {}
    for i in range(50, len(events), 100):
        events[i] = events[i]._replace(stamp=events[i].stamp - 1.75e9 + 1.0)
        injected[events[i].topic] = injected.get(events[i].topic, 0) + 1
    est, outputs = _run(sim.drop, events)
    assert est.resets == 0
    for topic, count in injected.items():
        assert _outliers(est, topic) == count
    clean = _clean(sim)
    assert est.estimate.c_init == pytest.approx(clean.c_init, rel=0.01)
    assert est.estimate.beta == pytest.approx(clean.beta, rel=0.01)


def test_a_sustained_forward_jump_of_every_input_is_a_gap_not_a_reset(sim):
    """
    Every input 1 s ahead from 2 s after t_f on (the node paused).

    No reset, the estimate kept, the gap reported.
    """
    t_jump = sim.truth['t_inflation_end'] + 2.0
    events = [e._replace(stamp=e.stamp + 1.0) if e.stamp >= t_jump else e for e in sim.events()]
    est, outputs = _run(sim.drop, events)
    assert est.resets == 0 and est.rearms == 0
    clean = _clean(sim)
    assert est.estimate.c_init == pytest.approx(clean.c_init, rel=1e-3)
    assert est.estimate.phase == 'terminal'
    assert re.search(r'gap of 100\d ms', _inputs_message(est, outputs).message)


def test_a_sustained_backward_jump_of_one_cell_resets_with_a_warning(sim):
    """
    A riser clock that jumps 1 s back for good.

    After a few samples on the new clock the estimator resets, at WARN, naming the jump.
    """
    t_jump = sim.truth['t_inflation_end'] + 1.0
    events = sim.events()
    events = [e._replace(stamp=e.stamp - 1.0) if e.stamp >= t_jump and e.topic.endswith('r1')
              else e for e in events]
    est, outputs = _run(sim.drop, events)
    assert est.resets == 1
    reasons = [r for (topic, r), entry in est.monitor.faults.items()
               if topic == 'estimator' and entry[0] == WARN]
    assert any(r.startswith('reset: time jumped backwards') and r.endswith('/drop/riser_load/r1')
               for r in reasons)
    assert 'estimator: reset: time jumped backwards' in _inputs_message(est, outputs).message
    assert est.diagnostics(est._now).statuses[0].values['resets'] == '1'


def _rewrite_stamps(source, target, shift):
    """
    Copy the recording ``source`` to ``target`` with the input topics' stamps moved.

    The header stamp of message number i of the input topics moves by
    ``shift(i, message, stamp)`` s.
    """
    from decel_drag_ros.recording.bag import Recording, RecordingWriter
    from decel_drag_ros.recording.cdr import decode_stamped6, encode_stamped6
    recording = Recording(source)
    with RecordingWriter(target, chunk_size=1 << 16) as writer:
        for topic, msgtype in sorted(recording.channels.items()):
            writer.add_channel(topic, msgtype)
        writer.add_metadata('drop', recording.metadata['drop'])
        for i, message in enumerate(recording.messages()):
            data = bytes(message.data)
            if message.topic.startswith('/drop/'):
                stamp, frame_id, *values = decode_stamped6(data)
                data = encode_stamped6(round((stamp + shift(i, message, stamp)) * 1e9),
                                       frame_id, values)
            writer.write(message.topic, message.log_time_ns, data)


@pytest.mark.integration
def test_a_replay_with_one_percent_of_stamps_in_1970(tmp_path):
    """
    A bundled drop with every 100th message stamped in 1970, replayed.

    The estimate within 0.2 % of the clean replay's, each outlier counted on its topic, no reset.
    """
    from conftest import BAGS, CONFIG
    from decel_drag_ros.ros.parameters import load_params_file
    from decel_drag_ros.commands.replay import replay_recording
    source = BAGS / 'half_scale_cross.mcap'
    params = load_params_file(CONFIG / 'half_scale_cross.yaml')
    clean = replay_recording(source, overrides=params).summary
    injected = {}

    def epoch(i, message, stamp):
        if i % 100 != 50:
            return 0.0
        injected[message.topic] = injected.get(message.topic, 0) + 1
        return 1.0 - 1.75e9

    _rewrite_stamps(source, tmp_path / 'epoch.mcap', epoch)
    result = replay_recording(tmp_path / 'epoch.mcap', overrides=params)
    for key in ('c_init', 'beta', 'v_i'):
        assert result.summary[key] == pytest.approx(clean[key], rel=2e-3)
    values = result.diagnostics.statuses[1].values
    assert sum(injected.values()) > 80
    for topic, count in injected.items():
        assert values[f'{topic} stamp outliers'] == str(count)
    assert 'reset' not in result.diagnostics.statuses[1].message


def _frozen(sim, cells, start, seconds=1.0):
    """
    Return the drop's events with ``cells`` stuck, and the span they are stuck.

    They are stuck at their reading from ``start`` s after t_f on, for ``seconds``.
    """
    t0 = sim.truth['t_inflation_end'] + start
    t1 = t0 + seconds
    stuck, events = {}, []
    for e in sim.events():
        if isinstance(e, RiserLoadSample) and e.cell in cells and t0 <= e.stamp < t1:
            e = e._replace(tension=stuck.setdefault(e.cell, e.tension))
        events.append(e)
    return events, (t0, t1)


def _drag_magnitudes(outputs):
    return {o.stamp: math.sqrt(o.fx * o.fx + o.fy * o.fy + o.fz * o.fz)
            for o in outputs if isinstance(o, DragOutput)}


@pytest.mark.parametrize('start', [0.1, 0.3])
def test_every_cell_frozen_falls_back_to_the_model_drag(sim, start):
    """
    All four cells stuck for 1 s after the estimate.

    Named at ERROR, the estimate degraded (WARN), every drag output there within 20 % of the clean
    drop's (the model at the fused speed), no airspeed sample rejected, the final estimate within
    the requirements against the truth, C_init and beta 5 % (the refinement fits a history whose
    frozen part carries no information).
    """
    events, (t0, t1) = _frozen(sim, ('r0', 'r1', 'r2', 'r3'), start)
    clean, clean_out = _run(sim.drop, sim.events())
    est, outputs = _run(sim.drop, events)
    clean_drag, drag = _drag_magnitudes(clean_out), _drag_magnitudes(outputs)
    span = [t for t in clean_drag if t0 <= t < t1 + 0.5]
    assert len(span) > 50 and all(t in drag for t in span)
    assert max(abs(drag[t] / clean_drag[t] - 1.0) for t in span) < 0.2
    assert est.monitor.topics[AIR].invalid == 0
    inputs = _inputs_message(est, outputs)
    assert inputs.level == ERROR and 'every cell dead (r0, r1, r2, r3)' in inputs.message
    during = [o.statuses[0] for o in outputs
              if isinstance(o, DiagnosticsOutput) and t0 + 0.1 < o.stamp < t1]
    assert during and all(s.level == WARN and 'no riser load measured' in s.message
                          for s in during)
    assert est.estimate.c_init == pytest.approx(sim.truth['c_init'], rel=0.05)
    assert est.estimate.beta == pytest.approx(sim.truth['beta'], rel=0.05)


def test_one_frozen_cell_is_excluded_and_the_drag_kept(sim):
    """
    One cell stuck for 1 s after t_f while the load changes.

    Named dead at ERROR, its share restored, the drag within 5 % of the clean drop's.
    """
    events, (t0, t1) = _frozen(sim, ('r1',), 0.3)
    clean, clean_out = _run(sim.drop, sim.events())
    est, outputs = _run(sim.drop, events)
    clean_drag, drag = _drag_magnitudes(clean_out), _drag_magnitudes(outputs)
    span = [t for t in clean_drag if t0 <= t < t1 + 0.5]
    assert max(abs(drag[t] / clean_drag[t] - 1.0) for t in span) < 0.05
    inputs = _inputs_message(est, outputs)
    assert inputs.level == ERROR and 'riser cell r1: dead cell: stuck' in inputs.message
    assert est.monitor.topics[AIR].invalid == 0


def _estimate_statuses(outputs):
    return [o.statuses[0] for o in outputs if isinstance(o, DiagnosticsOutput)]


@pytest.mark.parametrize('start', [-0.3, -0.1, 0.05])
def test_joined_past_line_stretch_says_so_and_fits_no_drag_law(sim, start):
    """
    A node started ``start`` s from t_f (the first loads far above the weight).

    WARN 'joined mid-drop: line stretch not seen', no drag law fitted to part of an inflation (it
    would be tens of % off), the measured riser load as the drag output.
    """
    t0 = sim.truth['t_inflation_end'] + start
    est, outputs = _run(sim.drop, [e for e in sim.events() if e.stamp >= t0])
    status = est.diagnostics(est._now).statuses[0]
    assert status.level == WARN and 'joined mid-drop: line stretch not seen' in status.message
    assert est.estimate.c_init is None and est.estimate.phase == 'inflation'
    assert est.estimate.t_line_stretch == pytest.approx(t0, abs=0.003)
    assert all(s.level == WARN for s in _estimate_statuses(outputs))
    loads = {}
    est_loads = DropEstimator(sim.drop, observer=lambda t, f, v: loads.setdefault(t, f))
    for e in sim.events():
        if e.stamp >= t0:
            est_loads.push(e)
    drags = [o for o in outputs if isinstance(o, DragOutput)]
    assert len(drags) > 100
    t, f = np.array(sorted(loads)), np.array([loads[t] for t in sorted(loads)])
    for o in drags:
        assert math.sqrt(o.fx ** 2 + o.fy ** 2 + o.fz ** 2) == pytest.approx(
            np.interp(o.stamp, t, f), rel=0.05, abs=0.05 * sim.drop.weight)


def test_joined_in_the_terminal_descent_says_so(sim):
    """
    A node started 0.5 s after t_f (loads near the weight, speed near V_T).

    Within 2 s the estimate status is WARN 'joined mid-drop: line stretch not seen', not OK
    'waiting'.
    """
    t0 = sim.truth['t_inflation_end'] + 0.5
    est, outputs = _run(sim.drop, [e for e in sim.events() if e.stamp >= t0])
    status = est.diagnostics(est._now).statuses[0]
    assert status.level == WARN and 'joined mid-drop: line stretch not seen' in status.message
    assert est.estimate.phase == 'waiting' and est.estimate.c_init is None
    late = [s for o, s in zip([o for o in outputs if isinstance(o, DiagnosticsOutput)],
                              _estimate_statuses(outputs)) if o.stamp > t0 + 2.0]
    assert late and all('joined mid-drop' in s.message for s in late)


def test_a_whole_drop_and_its_re_arm_never_say_joined(sim):
    """The clean drop, then 8 s of terminal descent (a re-arm after 5 s): never 'joined'."""
    events = sim.events()
    t_end, w = events[-1].stamp, sim.drop.weight / 4.0
    est, outputs = _run(sim.drop, events)
    for k in range(4000):
        t = t_end + 0.002 * (k + 1)
        for cell in ('r0', 'r1', 'r2', 'r3'):
            outputs += est.push(RiserLoadSample(f'/drop/riser_load/{cell}', t, cell,
                                                w + 0.1 * (k % 7)))
        if k % 10 == 0:
            outputs += est.push(AirspeedSample(AIR, t, 0.5, 0.0, -est.v_terminal, 'f'))
    assert est.rearms == 1
    assert not any('joined' in s.message for s in _estimate_statuses(outputs))
    assert 'joined' not in est.diagnostics(est._now).statuses[0].message


def test_messages_lost_during_inflation_degrade_the_estimate_with_their_count(sim):
    """
    Every 20th riser message lost during the inflation (as DDS loses them under load).

    The estimate is published with the WARN check ``input_loss`` saying how many were lost; each
    topic counts its own.
    """
    t_ls, t_f = sim.truth['t_line_stretch'], sim.truth['t_inflation_end']
    events, lost = [], {}
    for i, e in enumerate(sim.events()):
        if isinstance(e, RiserLoadSample) and t_ls + 0.1 < e.stamp < t_f and i % 20 == 7:
            lost[e.topic] = lost.get(e.topic, 0) + 1
            continue
        events.append(e)
    est, outputs = _run(sim.drop, events)
    assert est.first_estimate is not None
    assert est.first_estimate.checks.get('input_loss') == 'warn'
    status = est.diagnostics(est._now).statuses[0]
    assert status.level == WARN
    count = int(re.search(r'(\d+) input message\(s\) lost during the inflation',
                          status.message).group(1))
    assert count == sum(lost.values())
    values = est.diagnostics(est._now).statuses[1].values
    for topic, n in lost.items():
        assert int(values[f'{topic} lost']) == n


def test_a_clean_drop_loses_no_message(sim):
    est, _ = _run(sim.drop, sim.events())
    assert 'input_loss' not in est.estimate.checks and 'late_cell' not in est.estimate.checks
    values = est.diagnostics(est._now).statuses[1].values
    assert all(values[k] == '0' for k in values if k.endswith(' lost'))


def test_a_cell_joining_mid_inflation_flags_the_estimate(sim):
    """
    Cell r3 silent until 0.3 s before t_f.

    The estimate carries the WARN check ``late_cell`` naming it.
    """
    t_join = sim.truth['t_inflation_end'] - 0.3
    events = [e for e in sim.events() if not (isinstance(e, RiserLoadSample) and e.cell == 'r3'
                                              and e.stamp < t_join)]
    est, outputs = _run(sim.drop, events)
    assert est.first_estimate is not None
    assert est.first_estimate.checks.get('late_cell') == 'warn'
    status = est.diagnostics(est._now).statuses[0]
    assert status.level == WARN and re.search(r'riser cell\(s\) r3 first published 0\.[78]\d s '
                                              r'after line stretch', status.message)


@pytest.mark.parametrize('shift', [0.06, 0.3, 0.45])
def test_one_sample_ahead_during_inflation_costs_no_good_sample(sim, shift):
    """
    One riser sample stamped ``shift`` s ahead in mid-inflation.

    Only it is rejected (not the good samples after it, as out of order: every other sample of
    every topic is accepted, as in the clean drop), t_f is the clean drop's and the estimate meets
    the requirements against the truth (C_init, beta 5 %, V_i 3 %).
    """
    events = sim.events()
    k = _first_after(events, RiserLoadSample, sim.truth['t_line_stretch'] + 0.5)
    topic = events[k].topic
    events[k] = events[k]._replace(stamp=events[k].stamp + shift)
    est, _ = _run(sim.drop, events)
    assert est.monitor.topics[topic].invalid == 1 and _outliers(est, topic) == 1
    clean_est, _ = _run(sim.drop, sim.events())
    accepted = {name: t.count for name, t in est.monitor.topics.items()}
    assert accepted == {name: t.count - (name == topic)
                        for name, t in clean_est.monitor.topics.items()}
    assert est.estimate.t_inflation_end == pytest.approx(clean_est.estimate.t_inflation_end,
                                                         abs=2e-3)
    truth = sim.truth
    assert est.estimate.c_init == pytest.approx(truth['c_init'], rel=0.05)
    assert est.estimate.beta == pytest.approx(truth['beta'], rel=0.05)
    assert est.estimate.v_i == pytest.approx(truth['v_i'], rel=0.03)


def test_every_cell_frozen_during_the_inflation_flags_the_estimate(sim):
    """
    All four cells stuck for 1 s from 0.5 s before t_f.

    ERROR while nothing is measured (no identification then), no airspeed sample rejected against
    the unmeasured speed, and the estimate published afterwards carries the ERROR check
    ``riser_dead`` (its fit spans the unmeasured part).
    """
    events, (t0, t1) = _frozen(sim, ('r0', 'r1', 'r2', 'r3'), -0.5)
    est, outputs = _run(sim.drop, events)
    assert est.monitor.topics[AIR].invalid == 0
    during = [o.statuses[0] for o in outputs
              if isinstance(o, DiagnosticsOutput) and t0 + 0.1 < o.stamp < t1]
    assert during and all(s.level == ERROR and 'the end of inflation cannot be identified'
                          in s.message for s in during)
    assert est.first_estimate is not None
    assert est.first_estimate.checks.get('riser_dead') == 'error'
    status = est.diagnostics(est._now).statuses[0]
    assert status.level == ERROR and re.search(
        r'no riser load measured \(every cell dead\) from 0\.\d\d s after line stretch on, for '
        r'0\.9\d s of the inflation: the drag law is unreliable', status.message)


def test_a_sample_far_ahead_advances_no_clock(sim):
    """
    A riser sample 0.6 s ahead after t_f is held.

    The input time, the loads' time and the phase stay as they were until the next sample on the
    old clock rejects it.
    """
    events = sim.events()
    k = _first_after(events, RiserLoadSample, sim.truth['t_inflation_end'] + 0.3)
    est, _ = _run(sim.drop, events[:k])
    now, loads, phase = est._now, est.loads_time, est.estimate.phase
    assert est.push(events[k]._replace(stamp=events[k].stamp + 0.6)) == []
    assert (est._now, est.loads_time, est.estimate.phase) == (now, loads, phase)
    for e in events[k + 1:k + 20]:
        est.push(e)
    assert est._now == max(e.stamp for e in events[:k + 20] if e is not events[k])
    assert _outliers(est, events[k].topic) == 1
