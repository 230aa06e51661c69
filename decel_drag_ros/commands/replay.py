"""
``decel-drag replay``: the node's estimator run offline over a recording, without DDS.

Each contract input message goes, in log-time order, through the same
:class:`ros_messages.TelemetryPipeline` the live node uses (raw CDR decode, estimator, ROS
output messages), so the replay publishes what the node would have. The drop parameters come
from the recording's ``drop`` metadata, overridden by ``--params-file``. With
``-o OUT.mcap`` every output message is recorded in the recording contract's conventions, its log
time being the log time of the input message that produced it.

The first post-inflation forecast is scored against the measured total riser load over the
following :data:`SCORE_WINDOW` s, beside the two constant-coefficient baselines (constant
C_D^steady and constant C_init, both beta = 2, i.e. what RocketPy/OpenRocket-style constant C*S
models predict) integrated from the same initial state.

A recording of several drops (the estimator re-arms after each: terminal descent, quiet loads)
gets one summary per drop, in ``drops``; the top-level values are the first drop's (the
message counts: the whole recording's).
"""
import array
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np

from ..recording.bag import Recording, RecordingError, RecordingWriter
from ..recording.cdr import CdrError, decode_stamped6
from ..drop import DropParameters
from ..estimation.estimator import DropRecord
from ..estimation.opening import OPENING_FIELDS
from ..estimation.uncertainty import STD_FIELDS
from ..events import DiagnosticsOutput, Estimate, ForecastOutput
from ..physics.forecast import Forecast, forecast
from ..ros.parameters import load_params_file, merge, metadata_values, resolve, split_known
from ..ros.ros_messages import OUTPUT_TYPES, TelemetryPipeline, serialize

#: length of the forecast scoring window after the first post-inflation forecast, s
SCORE_WINDOW = 2.0
#: keys of ``replay --json``, in order
SUMMARY_KEYS = ('c_init', 'cd_steady', 'beta', 'v_i', 'v_terminal', 'delta_i', 't_line_stretch',
                't_inflation_end', 'estimate_stamp', 'peak_riser_load', 'forecast_rms_error',
                'baseline_steady_rms_error', 'baseline_cinit_rms_error', 'checks',
                'messages_in', 'messages_out', 'b0', 'b1', 'first_published', *STD_FIELDS,
                'drops')
#: keys of each entry of ``drops``: the top-level keys of one drop
DROP_KEYS = SUMMARY_KEYS[:-1]
#: keys of ``first_published``: the estimate as first published, before any refinement
FIRST_PUBLISHED_KEYS = ('c_init', 'beta', 'v_i', 'delta_i', 't_inflation_end', 'estimate_stamp',
                        'b0', 'b1', *STD_FIELDS)
#: columns of :attr:`ReplayResult.openings`: the prediction's stamp, then the values of its
#: ``/decel_drag/opening`` message
OPENING_COLUMNS = ('stamp', *OPENING_FIELDS)


@dataclass
class ReplayResult:
    """
    What one replay produced: the JSON summary plus the series a report plots.

    Attributes
    ----------
    path : Path
        The recording.
    drop : DropParameters
        The drop parameters used.
    summary : dict
        Exactly :data:`SUMMARY_KEYS`; numbers or None, never NaN; ``drops`` a list of dicts
        with :data:`DROP_KEYS`, one per drop.
    estimate : events.Estimate
        The first drop's final estimate (the estimator's, when no drop started).
    first_estimate : events.Estimate or None
        The estimate as first published (the first diagnostics that carried numbers).
    measured_t, measured_load, fused_speed : numpy.ndarray
        Per completed riser-load sum: stamp (s), measured total riser load (N) and the
        estimator's fused speed (m/s, NaN where not yet known).
    airspeed_t, airspeed : numpy.ndarray
        The airspeed sensor's samples: stamp (s) and |velocity| (m/s).
    first_forecast : events.ForecastOutput or None
        The first post-inflation forecast.
    baselines : dict
        'steady' (constant C_D^steady) and 'cinit' (constant C_init) -> forecast.Forecast.
    diagnostics : events.DiagnosticsOutput or None
        The last diagnostics, with the inputs' counts.
    warnings : list of str
        Survivable problems of the recording (e.g. truncation).
    truth : dict or None
        The recording's ``truth`` metadata (simulated drops).
    openings : numpy.ndarray
        Every opening prediction published on ``/decel_drag/opening``, every drop's, in order:
        rows of :data:`OPENING_COLUMNS` (stamp of the last load sample used, s; peak total
        riser load, N; its time, s; its 1 sigma, N; end of inflation, s).
    riser_limit_load : float or None
        The ``riser_limit_load`` parameter the alarm used, N.

    """

    path: Path
    drop: DropParameters
    summary: Dict[str, object]
    estimate: Estimate
    measured_t: np.ndarray
    measured_load: np.ndarray
    fused_speed: np.ndarray
    airspeed_t: np.ndarray
    airspeed: np.ndarray
    first_forecast: Optional[ForecastOutput]
    baselines: Dict[str, Forecast] = field(default_factory=dict)
    diagnostics: Optional[DiagnosticsOutput] = None
    warnings: List[str] = field(default_factory=list)
    truth: Optional[Dict[str, float]] = None
    first_estimate: Optional[Estimate] = None
    openings: np.ndarray = field(default_factory=lambda: np.empty((0, len(OPENING_COLUMNS))))
    riser_limit_load: Optional[float] = None


class _Series:
    """
    Observer collecting (stamp, total riser load, fused speed) in compact arrays.

    And the opening predictions of ``pipeline.opening`` (set before the first sample): the
    pipeline's opening watch observes each sample before this observer does, and each
    prediction it makes (its ``last``) is one ``/decel_drag/opening`` output.
    """

    def __init__(self):
        self.t, self.load, self.speed = array.array('d'), array.array('d'), array.array('d')
        self.openings = array.array('d')   # rows of OPENING_COLUMNS, flat
        self.pipeline: Optional[TelemetryPipeline] = None
        self._opening = None

    def __call__(self, stamp, total_riser_load, fused_speed):
        self.t.append(stamp)
        self.load.append(total_riser_load)
        self.speed.append(math.nan if fused_speed is None else fused_speed)
        last = self.pipeline.opening.last
        if last is not self._opening:
            self._opening = last
            if last is not None:
                self.openings.append(last.stamp)
                self.openings.extend(last.values)


def _number(value) -> Optional[float]:
    if value is None or isinstance(value, bool):
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def rms_error(predicted_t, predicted, measured_t, measured, t0: float,
              window: float = SCORE_WINDOW) -> Optional[float]:
    """
    RMS (N) of a predicted series against the measurements in [t0, t0 + window].

    The prediction is interpolated linearly at the measurement stamps and held at its last
    value after its end (a forecast stops once settled at terminal speed).
    """
    measured_t = np.asarray(measured_t)
    inside = (measured_t >= t0) & (measured_t <= t0 + window) & np.isfinite(measured)
    if inside.sum() < 2 or len(predicted_t) == 0:
        return None
    residual = np.interp(measured_t[inside], predicted_t, predicted) - np.asarray(measured)[inside]
    return _number(math.sqrt(float(np.mean(residual ** 2))))


def baseline_forecasts(drop: DropParameters, first: ForecastOutput, c_init: Optional[float],
                       horizon: float, output_dt: float) -> Dict[str, Forecast]:
    """
    Return the constant-C_D^steady and constant-C_init (beta = 2) forecasts from ``first``'s start.

    Parameters
    ----------
    drop : DropParameters
        The drop's constants.
    first : events.ForecastOutput
        Its first point gives the initial state (t, V, theta).
    c_init : float or None
        Estimated C_init; without it only the 'steady' baseline is made.
    horizon, output_dt : float
        Forecast length and output step, s.

    """
    t0, v0, theta0 = (float(first.points[0, i]) for i in (0, 1, 4))
    laws = {'steady': drop.cd_steady, 'cinit': c_init}
    result = {}
    for name, c in laws.items():
        if c is None or not (math.isfinite(c) and c > 0) or not v0 > 0:
            continue
        result[name] = forecast(drop, c_init=c, v_i=v0, beta=2.0, t0=t0, v0=v0,
                                theta0=min(max(theta0, 0.0), math.pi),
                                horizon=max(horizon, SCORE_WINDOW), output_dt=output_dt)
    return result


def replay_recording(path, overrides: Optional[dict] = None, output=None) -> ReplayResult:
    """
    Run the node's pipeline offline over a recording.

    Parameters
    ----------
    path : str or Path
        The recording: an .mcap file or a rosbag2 bag directory (.mcap files or .db3).
    overrides : dict, optional
        Explicit parameters (node parameter names; e.g. from a params file); they win over the
        recording's ``drop`` metadata.
    output : str or Path, optional
        Write every output message to this MCAP file.

    Returns
    -------
    ReplayResult

    Raises
    ------
    bag.RecordingError
        A damaged recording or one breaking the contract (a truncated file is replayed up to
        the damage; ``warnings`` says how much was read).
    ValueError
        A missing or non-physical parameter, named with its allowed range.

    """
    recording = Recording(path)
    recording.check_contract()
    notes = []
    explicit, unknown = split_known(overrides or {})
    if unknown:
        notes.append(f'unknown parameter(s) ignored: {", ".join(unknown)}')
    values = merge(metadata_values(recording.metadata.get('drop', {})), explicit)
    try:
        settings = resolve(values)
    except ValueError as exc:
        hint = '' if 'drop' in recording.metadata else \
            (' (the recording has no "drop" metadata: give the drop parameters with '
             '--params-file)') \
            if recording.truncated is None else \
            (f' (the recording is {recording.truncated}; no "drop" metadata was read: it may have '
             f'been cut off; give the drop parameters with --params-file)')
        raise ValueError(f'{exc}{hint}') from None
    risers = list(settings.riser_load_topics) or recording.riser_topics()
    inputs = [settings.airspeed_topic] + risers
    for topic in inputs:
        msgtype = recording.channels.get(topic)
        expected = settings.input_type(topic)
        if msgtype is not None and msgtype != expected:
            raise RecordingError(f'{recording.path}: topic {topic} has type {msgtype}, '
                                 f'expected {expected}')
    missing = [topic for topic in inputs if topic not in recording.channels]
    if missing:
        notes.append(f'no messages on {", ".join(missing)}: the estimate is degraded')

    series = _Series()
    pipeline = TelemetryPipeline(settings, observer=series, build_messages=output is not None)
    series.pipeline = pipeline
    for topic in risers:
        pipeline.add_riser_topic(topic)
    writer = None
    if output is not None:
        if Path(output).resolve() == recording.path.resolve():
            raise ValueError(f'output {output} would overwrite the recording')
        writer = RecordingWriter(output)
        for topic, msgtype in OUTPUT_TYPES.items():
            writer.add_channel(topic, msgtype)
        writer.add_metadata('drop', settings.drop.to_metadata())
    airspeed_t, airspeed = array.array('d'), array.array('d')
    airspeed_topic = settings.airspeed_topic
    log_ns = 0
    per_arming: Dict[int, List[int]] = {}   # arming -> [messages in, messages out]
    try:
        for message in recording.messages(topics=inputs):
            log_ns = message.log_time_ns
            out_before = pipeline.messages_out
            outgoing = pipeline.handle(message.topic, message.data, log_ns * 1e-9)
            counts = per_arming.setdefault(pipeline.estimator.arming, [0, 0])
            counts[0] += 1
            counts[1] += pipeline.messages_out - out_before
            if message.topic == airspeed_topic:
                _record_airspeed(message.data, airspeed_t, airspeed)
            if writer is not None:
                for topic, msg in outgoing:
                    writer.write(topic, log_ns, serialize(msg))
        out_before = pipeline.messages_out
        final = pipeline.flush()
        last = pipeline.last_stamp
        final += pipeline.diagnostics(last if last is not None and math.isfinite(last)
                                      else log_ns * 1e-9)
        per_arming.setdefault(pipeline.estimator.arming, [0, 0])[1] += \
            pipeline.messages_out - out_before
        if writer is not None:
            for topic, msg in final:
                writer.write(topic, log_ns, serialize(msg))
    finally:
        if writer is not None:
            writer.close()

    notes += _undecodable_notes(recording, pipeline, settings.airspeed_topic, risers)

    estimator = pipeline.estimator
    measured_t, measured_load = np.frombuffer(series.t), np.frombuffer(series.load)
    records = estimator.drops
    drops = [_drop_summary(record, settings, measured_t, measured_load,
                           per_arming.get(record.arming, [0, 0]))
             for record in records]
    if records:
        first_drop = records[0]
        summary = dict(drops[0][0])
        baselines = drops[0][1]
    else:   # no line stretch: the estimator's state, as for a drop
        first_drop = DropRecord(estimate=estimator.estimate,
                                first_estimate=estimator.first_estimate,
                                first_forecast=estimator.first_forecast,
                                t_start=-math.inf, t_end=math.inf)
        summary, baselines = _drop_summary(first_drop, settings, measured_t, measured_load,
                                           [0, 0])
    summary['messages_in'] = sum(pipeline.counts.get(topic, 0) for topic in inputs)
    summary['messages_out'] = pipeline.messages_out
    summary['drops'] = [entry for entry, _ in drops]
    estimate, first = first_drop.estimate, first_drop.first_forecast
    return ReplayResult(
        path=recording.path, drop=settings.drop, summary=summary, estimate=estimate,
        measured_t=measured_t, measured_load=measured_load,
        fused_speed=np.frombuffer(series.speed),
        airspeed_t=np.frombuffer(airspeed_t), airspeed=np.frombuffer(airspeed),
        first_forecast=first, baselines=baselines, diagnostics=pipeline.last_diagnostics,
        warnings=list(recording.warnings) + notes, truth=recording.truth(),
        first_estimate=first_drop.first_estimate,
        openings=np.frombuffer(series.openings).reshape(-1, len(OPENING_COLUMNS)),
        riser_limit_load=settings.riser_limit_load)


def _drop_summary(record: DropRecord, settings, measured_t, measured_load, counts):
    """
    Return one drop's summary (:data:`DROP_KEYS`) and its baseline forecasts.

    Made from its :class:`estimator.DropRecord`, the measured total riser load and its
    [messages in, out].
    """
    estimate, first = record.estimate, record.first_forecast
    baselines, scores = {}, {'forecast': None, 'steady': None, 'cinit': None}
    if first is not None and len(first.points):
        config = settings.config
        baselines = baseline_forecasts(settings.drop, first, estimate.c_init,
                                       config.forecast_horizon, config.forecast_output_dt)
        t0 = float(first.points[0, 0])
        scores['forecast'] = rms_error(first.points[:, 0], first.points[:, 2], measured_t,
                                       measured_load, t0)
        for name, baseline in baselines.items():
            scores[name] = rms_error(baseline.t, baseline.riser_load,
                                     measured_t, measured_load, t0)
    inside = (measured_t >= record.t_start) & (measured_t <= record.t_end) & \
        np.isfinite(measured_load)
    loads = measured_load[inside]
    summary = {
        'c_init': _number(estimate.c_init),
        'cd_steady': _number(estimate.cd_steady if estimate.cd_steady is not None
                             else settings.drop.cd_steady),
        'beta': _number(estimate.beta),
        'v_i': _number(estimate.v_i),
        'v_terminal': _number(estimate.v_terminal),
        'delta_i': _number(estimate.delta_i),
        't_line_stretch': _number(estimate.t_line_stretch),
        't_inflation_end': _number(estimate.t_inflation_end),
        'estimate_stamp': _number(estimate.estimate_stamp),
        'peak_riser_load': _number(loads.max()) if len(loads) else None,
        'forecast_rms_error': scores['forecast'],
        'baseline_steady_rms_error': scores['steady'],
        'baseline_cinit_rms_error': scores['cinit'],
        'checks': {str(k): str(v) for k, v in sorted(estimate.checks.items())},
        'messages_in': counts[0],
        'messages_out': counts[1],
        'b0': _number(estimate.b0),
        'b1': _number(estimate.b1),
        'first_published': None if record.first_estimate is None else {
            key: _number(getattr(record.first_estimate, key)) for key in FIRST_PUBLISHED_KEYS},
    }
    summary.update({key: _number(getattr(estimate, key)) for key in STD_FIELDS})
    return summary, baselines


def _undecodable_notes(recording: Recording, pipeline: TelemetryPipeline, airspeed_topic: str,
                       risers: List[str]) -> List[str]:
    """
    One warning per input topic with undecodable messages (topic, count of total, the last reason).

    Raises
    ------
    bag.RecordingError
        When every airspeed message, or every riser-load message, was undecodable: nothing
        could be estimated.

    """
    bad = pipeline.undecodable
    counts = pipeline.counts
    lines = {topic: f'{topic}: {n} of {counts.get(topic, n)} messages undecodable ({reason})'
             for topic, (n, reason) in sorted(bad.items())}
    fatal = None
    if airspeed_topic in bad and bad[airspeed_topic][0] >= counts.get(airspeed_topic, 0):
        fatal = f'{lines[airspeed_topic]}: no airspeed, nothing to estimate from'
    elif risers and all(topic in bad and bad[topic][0] >= counts.get(topic, 0)
                        for topic in risers):
        total = sum(bad[topic][0] for topic in risers)
        fatal = (f'{", ".join(risers)}: {total} of {total} riser-load messages undecodable '
                 f'({bad[risers[-1]][1]}): nothing to estimate from')
    if fatal is not None:
        raise RecordingError(f'{recording.path}: {fatal}')
    return list(lines.values())


def _record_airspeed(raw, stamps: array.array, speeds: array.array) -> None:
    try:
        stamp, _, vx, vy, vz, _, _, _ = decode_stamped6(raw)
    except CdrError:
        return
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    if math.isfinite(stamp) and math.isfinite(speed):
        stamps.append(stamp)
        speeds.append(speed)


def _format(value, unit='') -> str:
    """``value`` with 4 significant digits and its unit; stamps (unit 'stamp') to the ms."""
    if value is None:
        return '-'
    if unit == 'stamp':
        return f'{value:.3f} s'
    return f'{value:.4g}{(" " + unit) if unit else ""}'


def format_summary(result: ReplayResult) -> str:
    """Return the human summary: the estimate, beside the recording's truth where it has one."""
    s, truth = result.summary, result.truth or {}
    rows = [('C_init', 'c_init', ''), ('C_D_steady', 'cd_steady', ''), ('beta', 'beta', ''),
            ('V_i', 'v_i', 'm/s'), ('V_T', 'v_terminal', 'm/s'), ('delta(t_i)', 'delta_i', ''),
            ('t_line_stretch', 't_line_stretch', 'stamp'),
            ('t_inflation_end', 't_inflation_end', 'stamp'),
            ('estimate published', 'estimate_stamp', 'stamp'),
            ('b0', 'b0', 'm^2'), ('b1', 'b1', 'm^2/s^6'),
            ('peak riser load', 'peak_riser_load', 'N')]
    lines = [f'{result.path.name}: {s["messages_in"]} messages in, {s["messages_out"]} out',
             f'  {"":20s} {"estimate":>16s} {"truth":>16s}' if truth else '']
    for label, key, unit in rows:
        line = f'  {label:20s} {_format(s[key], unit):>16s}'
        if key in truth:
            line += f' {_format(truth[key], unit):>16s}'
        lines.append(line)
    lines.append(f'  forecast RMS error over {SCORE_WINDOW:g} s: '
                 f'{_format(s["forecast_rms_error"], "N")} '
                 f'(constant C_D_steady {_format(s["baseline_steady_rms_error"], "N")}, '
                 f'constant C_init {_format(s["baseline_cinit_rms_error"], "N")})')
    checks = ', '.join(f'{k}: {v}' for k, v in s['checks'].items())
    lines.append(f'  validity checks: {checks or "-"}')
    return '\n'.join(line for line in lines if line)


def add_arguments(parser) -> None:
    """``decel-drag replay BAG [--params-file F] [-o OUT.mcap] [--json]``."""
    parser.add_argument('bag', help='drop recording: an .mcap file or a rosbag2 bag directory')
    parser.add_argument('--params-file',
                        help='ROS 2 parameters YAML (wins over the drop metadata)')
    parser.add_argument('-o', '--output', help='record every output message into this MCAP file')
    parser.add_argument('--json', action='store_true',
                        help='print the summary as one JSON object with exactly the keys '
                        + ', '.join(SUMMARY_KEYS) + ' (numbers or null; the first drop\'s '
                        'values, and drops: the same keys for each drop of the recording)')


def run(args) -> int:
    """Replay ``args.bag``; prints the summary (or JSON) and returns 0."""
    from ..errors import CliError
    try:
        overrides = load_params_file(args.params_file) if args.params_file else None
        result = replay_recording(args.bag, overrides=overrides, output=args.output)
    except (RecordingError, ValueError) as exc:
        raise CliError(str(exc)) from None
    for warning in result.warnings:
        print(f'decel-drag replay: warning: {warning}', file=sys.stderr)
    if args.json:
        print(json.dumps(result.summary, allow_nan=False))
    else:
        print(format_summary(result))
    return 0
