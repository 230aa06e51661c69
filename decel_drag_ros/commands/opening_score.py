"""
Score the opening-load prediction and the limit-load alarm on simulated drops.

The prediction (``/decel_drag/opening``) and the alarm are scored against the drops' truth.
Per drop (:func:`score_drop`): the recording is replayed with its outputs written to a
temporary MCAP, the ``/decel_drag/opening`` values are read back, and, with the true peak
(the truth's ``peak_riser_load``; its time the measured total riser load's maximum between
line stretch and the end of inflation):

- at :data:`FILL_SHARE` of the fill time, whether the peak is still ahead and the latest
  prediction then is within :data:`PEAK_TOLERANCE` of it;
- the alarm (95 % bound mean + 1.645 sigma above the limit) with the limit at
  :data:`ALARM_LIMITS` times the peak: the first prediction raising it and whether that came
  before the peak.

:func:`summarize` gives the campaign's shares. No rclpy here: the values are the last four
doubles of each ``Float64MultiArray`` message (its data sequence ends the message).
"""
import json
import struct
import tempfile
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np

from ..estimation.opening import ALARM_Z, OPENING_FIELDS

#: share of the fill time at which the prediction is judged
FILL_SHARE = 0.7
#: a predicted peak within this relative error of the true one is a hit
PEAK_TOLERANCE = 0.10
#: limits as multiples of the true peak: below 1 the alarm must come before the peak, at or
#: above 1.25 it must never come
ALARM_LIMITS = (0.9, 1.25)
#: a peak within this share of the fill time after line stretch is the line-stretch snatch
#: (b0 at the deployment speed), which no prediction from the inflation can precede
SNATCH_SHARE = 0.1


def opening_values(path) -> np.ndarray:
    """
    Return the ``/decel_drag/opening`` messages of an output recording.

    Rows of (log time s, the :data:`~decel_drag_ros.estimation.opening.OPENING_FIELDS` values).
    """
    from ..recording.bag import Recording
    from ..ros.ros_messages import OPENING_TOPIC
    rows = [(m.log_time_ns * 1e-9,) + struct.unpack('<4d', bytes(m.data)[-32:])
            for m in Recording(path).messages(topics=[OPENING_TOPIC])]
    return np.array(rows, dtype=float).reshape(-1, 1 + len(OPENING_FIELDS))


def score_predictions(predictions: np.ndarray, *, t_line_stretch: float,
                      t_inflation_end: float, peak: float, t_peak: float) -> Dict[str, object]:
    """
    One drop's scores from its predictions (rows of stamp, peak, peak time, sigma, end).

    Returns a dict: ``ahead`` (the peak is still ahead at :data:`FILL_SHARE` of the fill),
    ``snatch`` (the peak is the line-stretch snatch, :data:`SNATCH_SHARE`),
    ``predicted`` (the prediction then, N, or None), ``error`` (its relative error), ``hit``;
    per limit factor f of :data:`ALARM_LIMITS`, ``alarm_<f>`` (the stamp of the first
    prediction whose bound exceeds f x peak, or None) and ``alarm_<f>_before_peak``.
    """
    t_judge = t_line_stretch + FILL_SHARE * (t_inflation_end - t_line_stretch)
    stamps = predictions[:, 0] if len(predictions) else np.empty(0)
    before = predictions[stamps <= t_judge]
    predicted = float(before[-1, 1]) if len(before) else None
    error = None if predicted is None else (predicted - peak) / peak
    snatch = t_peak < t_line_stretch + SNATCH_SHARE * (t_inflation_end - t_line_stretch)
    out = {'peak': peak, 't_peak': t_peak, 'ahead': bool(t_peak > t_judge),
           'snatch': bool(snatch),
           'predicted': predicted, 'error': error,
           'hit': error is not None and abs(error) <= PEAK_TOLERANCE,
           'predictions': int(len(predictions)),
           'first_prediction': float(stamps[0]) if len(stamps) else None}
    bound = predictions[:, 1] + ALARM_Z * predictions[:, 3] if len(predictions) else np.empty(0)
    for factor in ALARM_LIMITS:
        raised = np.flatnonzero(bound > factor * peak)
        stamp = float(stamps[raised[0]]) if len(raised) else None
        out[f'alarm_{factor:g}'] = stamp
        out[f'alarm_{factor:g}_before_peak'] = stamp is not None and stamp < t_peak
    return out


def score_drop(path) -> Dict[str, object]:
    """
    Replay a simulated drop and score its opening prediction (:func:`score_predictions`).

    The drop is ``drop_NNN.mcap`` with its ``.json`` truth; ``failure`` names a failure.
    """
    from .replay import replay_recording
    path = Path(path)
    row: Dict[str, object] = {'drop': path.stem}
    try:
        truth = json.loads(path.with_suffix('.json').read_text(encoding='utf-8'))['truth']
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / 'out.mcap'
            result = replay_recording(path, output=out)
            predictions = opening_values(out)
        t_ls, t_f = truth['t_line_stretch'], truth['t_inflation_end']
        t, load = result.measured_t, result.measured_load
        inside = (t >= t_ls) & (t <= t_f) & np.isfinite(load)
        t_peak = float(t[inside][np.argmax(load[inside])])
        row.update(score_predictions(predictions, t_line_stretch=t_ls, t_inflation_end=t_f,
                                     peak=float(truth['peak_riser_load']), t_peak=t_peak))
        row['measured_peak'] = float(load[inside].max())
        row['fill_time'] = t_f - t_ls
    except Exception as exc:  # a row, never a traceback
        row['failure'] = f'{type(exc).__name__}: {exc}'
    return row


def summarize(rows: List[dict]) -> Dict[str, Optional[float]]:
    """
    Return the campaign's shares.

    ``peak_within_10pct`` of the drops whose peak is still ahead at :data:`FILL_SHARE` of the fill,
    ``alarm_before_peak`` at 0.9 x peak (of every drop, and ``alarm_before_inflation_peak`` of
    those whose peak is no line-stretch snatch), ``false_alarm`` at 1.25 x peak (any alarm), with
    the drop counts.
    """
    good = [r for r in rows if 'failure' not in r]
    ahead = [r for r in good if r['ahead']]
    low, high = (f'{f:g}' for f in ALARM_LIMITS)

    def share(hits, total):
        return None if not total else hits / total

    inflation = [r for r in good if not r['snatch']]
    return {'drops': len(rows), 'errors': len(rows) - len(good), 'peak_ahead': len(ahead),
            'inflation_peak': len(inflation),
            'peak_within_10pct': share(sum(r['hit'] for r in ahead), len(ahead)),
            'alarm_before_peak': share(sum(r[f'alarm_{low}_before_peak'] for r in good),
                                       len(good)),
            'alarm_before_inflation_peak': share(
                sum(r[f'alarm_{low}_before_peak'] for r in inflation), len(inflation)),
            'false_alarm': share(sum(r[f'alarm_{high}'] is not None for r in good), len(good))}
