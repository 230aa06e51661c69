"""The opening-load prediction (``/decel_drag/opening``) and the riser limit-load alarm."""
import pytest
from conftest import BAGS
from synthetic_drop import DROP, FILL_TIME, T_LINE_STRETCH, motion, write_recording

from decel_drag_ros.estimation.opening import OPENING_STATUS, OpeningPredictor
from decel_drag_ros.commands.opening_score import (ALARM_LIMITS, FILL_SHARE, opening_values,
                                                   score_drop, summarize)
from decel_drag_ros.commands.replay import replay_recording

pytestmark = pytest.mark.integration


def _inflation():
    """
    Return the synthetic drop's (t, V, theta, riser load) from line stretch to full inflation.

    Its own Euler integration of Eqs. 17-19, independent of the package.
    """
    return [row for row in motion(duration=1.0)
            if T_LINE_STRETCH <= row[0] <= T_LINE_STRETCH + FILL_TIME]


def test_the_peak_predicted_at_70_percent_of_the_fill_is_the_simulated_one():
    rows = _inflation()
    peak = max(row[3] for row in rows)
    t_peak = next(row[0] for row in rows if row[3] == peak)
    assert t_peak > T_LINE_STRETCH + FILL_SHARE * FILL_TIME   # (still ahead)
    predictor = OpeningPredictor(DROP, T_LINE_STRETCH, theta0=rows[0][2])
    for t, v, _, load in rows:
        if t > T_LINE_STRETCH + FILL_SHARE * FILL_TIME:
            break
        predictor.add(t, load, v)
    prediction = predictor.predict()
    assert prediction is not None
    # within 10 % and within 2 sigma (the fill time itself is known only from the priors)
    assert prediction.peak_riser_load == pytest.approx(peak, rel=0.10)
    assert abs(prediction.peak_riser_load - peak) <= 2.0 * prediction.peak_riser_load_std
    assert prediction.peak_time == pytest.approx(t_peak, abs=0.1 * FILL_TIME)
    assert 0.0 < prediction.peak_riser_load_std < 0.1 * peak
    assert prediction.t_inflation_end == pytest.approx(T_LINE_STRETCH + FILL_TIME,
                                                       abs=0.1 * FILL_TIME)


def test_no_prediction_before_the_t6_growth_is_seen():
    rows = _inflation()
    predictor = OpeningPredictor(DROP, T_LINE_STRETCH, theta0=rows[0][2])
    for t, v, _, load in rows:
        if t > T_LINE_STRETCH + 0.2 * FILL_TIME:
            break
        predictor.add(t, load, v)
    assert predictor.samples > 50
    assert predictor.predict() is None


def _opening_statuses(path, tmp_path, limit):
    """
    Return (stamp, level, message) of each ``decel_drag: opening`` status of a replay.

    The replay runs with ``riser_limit_load`` = ``limit``.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    from decel_drag_ros.recording.bag import Recording
    from decel_drag_ros.commands.replay import replay_recording
    out = tmp_path / f'out_{limit:.0f}.mcap'
    replay_recording(path, overrides={'riser_limit_load': limit}, output=out)
    statuses = []
    for message in Recording(out).messages(topics=['/diagnostics']):
        msg = deserialize_message(bytes(message.data), DiagnosticArray)
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        statuses += [(stamp, status.level[0], status.message) for status in msg.status
                     if status.name == OPENING_STATUS]
    return statuses


def test_the_alarm_is_raised_before_the_peak_above_the_limit_and_never_below_it(tmp_path):
    rows = _inflation()
    peak = max(row[3] for row in rows)
    t_peak = next(row[0] for row in rows if row[3] == peak)
    path = tmp_path / 'synthetic.mcap'
    write_recording(path)
    low, high = ALARM_LIMITS
    raised = [(stamp, text) for stamp, level, text in
              _opening_statuses(path, tmp_path, low * peak) if level == 2]
    assert raised and raised[0][0] < t_peak
    assert f'riser_limit_load {low * peak:.4g} N' in raised[0][1]
    statuses = _opening_statuses(path, tmp_path, high * peak)
    assert any('predicted peak riser load' in text for _, _, text in statuses)
    assert all(level == 0 for _, level, _ in statuses)


@pytest.fixture(scope='module')
def small_campaign(tmp_path_factory):
    from decel_drag_ros.commands.campaign import write_campaign
    directory = tmp_path_factory.mktemp('opening_campaign')
    return [score_drop(path) for path in write_campaign(4, seed=5150, directory=directory)]


def test_the_campaign_prediction_is_within_10_percent_at_70_percent_of_the_fill(small_campaign):
    summary = summarize(small_campaign)
    assert summary['errors'] == 0 and summary['peak_ahead'] >= 3
    assert summary['peak_within_10pct'] >= 0.9


def test_the_campaign_alarm_comes_before_the_peak_and_never_20_percent_below(small_campaign):
    summary = summarize(small_campaign)
    assert summary['inflation_peak'] >= 3
    assert summary['alarm_before_inflation_peak'] >= 0.95
    assert summary['false_alarm'] == 0.0


@pytest.mark.parametrize('name', ['half_scale_cross', 'full_scale_navy'])
def test_every_prediction_of_a_bundled_drop_is_near_its_peak(name, tmp_path):
    """Each published prediction, from the first on, within 5 % of the drop's simulated peak."""
    out = tmp_path / 'out.mcap'
    result = replay_recording(BAGS / f'{name}.mcap', output=out)
    predictions = opening_values(out)
    assert len(predictions) >= 40
    errors = predictions[:, 1] / result.truth['peak_riser_load'] - 1.0
    assert abs(errors).max() <= 0.05, f'{errors.min():+.1%} .. {errors.max():+.1%}'
