"""
``decel-drag fit``: the whole-record fit of a drop recording, for post-test analysis.

The recording is first replayed (:func:`replay.replay_recording`: the estimator's riser-load
sum, its line stretch and its online estimate); the riser loads and every airspeed sample are
then fitted at once by :func:`record_fit.fit_record` (speed, sensor lag, load scale, inflation,
drag law, riser compliance, with bootstrap standard errors). The summary has the keys of
``replay --json``, the fitted values in place of the online ones (the others, e.g.
``first_published`` and ``drops``, are the replay's), plus ``b0``, ``b1``,
``riser_compliance``, ``airspeed_lag``, ``load_scale``, ``<key>_std`` (1 sigma) for each
fitted value, ``rms`` (airspeed residual, m/s), ``area_rms`` (drag-area residual, m^2),
``replicates`` and ``online`` (the online final estimate's values of the fitted keys).
"""
import json
import math
import sys
from typing import Dict, Optional

import numpy as np

from ..recording.bag import Recording, RecordingError
from ..recording.cdr import CdrError, decode_stamped6
from ..ros.parameters import load_params_file, merge, metadata_values, resolve, split_known
from ..estimation.record_fit import REPLICATES, RecordFit, RecordFitError, fit_record
from .replay import SUMMARY_KEYS, ReplayResult, _number, replay_recording

#: fitted values that replace the online estimate's in the summary
FITTED_KEYS = ('c_init', 'beta', 'v_i', 'v_terminal', 'delta_i', 't_inflation_end', 'b0', 'b1')
#: fitted values added after the replay keys
EXTRA_KEYS = ('riser_compliance', 'airspeed_lag', 'load_scale')
#: keys with a standard error: ``<key>_std`` (v_terminal's is 0: C_D^steady is a parameter)
STD_SUMMARY_KEYS = ('c_init', 'beta', 'v_i', 'v_terminal', 't_inflation_end', 'b0', 'b1',
                    'delta_i', 'riser_compliance', 'airspeed_lag', 'load_scale')
#: keys of ``fit --json``, in order: the fit's standard errors replace the online estimate's
FIT_KEYS = SUMMARY_KEYS + EXTRA_KEYS + tuple(f'{k}_std' for k in STD_SUMMARY_KEYS
                                             if f'{k}_std' not in SUMMARY_KEYS) + \
    ('rms', 'area_rms', 'replicates', 'online')


def airspeed_angles(recording: Recording, topic: str):
    """
    Return the recording's airspeed as (stamps s, |velocity| m/s, angle from the vertical rad).

    The decodable airspeed messages with finite values, in log-time order.
    """
    rows = []
    for message in recording.messages(topics=[topic]):
        try:
            stamp, _, vx, vy, vz, _, _, _ = decode_stamped6(message.data)
        except CdrError:
            continue
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        if math.isfinite(stamp) and math.isfinite(speed) and speed > 0.0:
            rows.append((stamp, speed, math.atan2(math.hypot(vx, vy), -vz)))
    rows.sort()
    data = np.asarray(rows, float).reshape(-1, 3)
    stamps, index = np.unique(data[:, 0], return_index=True)
    return stamps, data[index, 1], data[index, 2]


def fit_recording(path, overrides: Optional[dict] = None, replicates: int = REPLICATES,
                  seed: int = 0):
    """
    Replay and fit a recording.

    (the summary with :data:`FIT_KEYS`, the RecordFit, the ReplayResult).

    Raises
    ------
    bag.RecordingError
        A damaged recording or one breaking the contract.
    ValueError
        A non-physical parameter, or nothing to fit (no line stretch, no inflation end).

    """
    result = replay_recording(path, overrides=overrides)
    summary, fit = fit_replayed(result, overrides=overrides, replicates=replicates, seed=seed)
    return summary, fit, result


def fit_replayed(result: ReplayResult, *, overrides: Optional[dict] = None,
                 replicates: int = REPLICATES, seed: int = 0):
    """
    Fit the recording a replay ran over, around its online estimate.

    Parameters
    ----------
    result : ReplayResult
        The replay of the recording (``overrides`` the parameters it ran with); a warning is
        added to its ``warnings`` where the speed source is no airspeed sensor.
    overrides : dict, optional
        Node parameters that won over the recording's drop metadata.
    replicates, seed : int
        Bootstrap replicates of the standard errors (0: none) and their seed.

    Returns
    -------
    tuple
        (the summary with :data:`FIT_KEYS`, the RecordFit).

    Raises
    ------
    ValueError
        Nothing to fit (no line stretch, no inflation end) or a fit that cannot be made.

    """
    recording = Recording(result.path)
    settings = _settings(recording, overrides)
    air_t, air_speed, air_theta = airspeed_angles(recording, settings.airspeed_topic)
    t_ls = result.summary['t_line_stretch']
    t_f = result.summary['t_inflation_end']
    if t_ls is None or t_f is None:
        raise RecordFitError(f'{result.path}: no line stretch and end of inflation found in '
                             'the recording: nothing to fit')
    if settings.speed_source != 'airspeed':
        result.warnings.append(f'speed_source {settings.speed_source}: the velocities of '
                               f'{settings.airspeed_topic} are fitted as the airspeed (no wind '
                               'subtracted, a latency fitted as a lag)')
    ok = np.isfinite(result.measured_load)
    lag = settings.config.airspeed_lag
    try:
        fit = fit_record(load_t=result.measured_t[ok], load=result.measured_load[ok],
                         air_t=air_t, air_speed=air_speed, air_theta=air_theta,
                         t_line_stretch=t_ls, t_inflation_end=t_f, drop=result.drop,
                         lags=None if lag is None else (lag,), replicates=replicates, seed=seed)
    except RecordFitError as exc:
        raise RecordFitError(f'{result.path}: {exc}') from None
    return summary_of(fit, result), fit


def _settings(recording: Recording, overrides: Optional[dict]):
    """Return the node settings the replay used: the drop metadata, overridden by ``overrides``."""
    explicit, _ = split_known(overrides or {})
    return resolve(merge(metadata_values(recording.metadata.get('drop', {})), explicit))


def summary_of(fit: RecordFit, result: ReplayResult) -> Dict[str, object]:
    """
    Return the ``fit --json`` object from a fit and the replay it started from.

    Its keys are :data:`FIT_KEYS`.
    """
    online = result.summary
    summary = {key: online[key] for key in SUMMARY_KEYS}
    for key in FITTED_KEYS + EXTRA_KEYS:
        summary[key] = _number(getattr(fit, key))
    std = dict(fit.std, v_terminal=0.0)
    for key in STD_SUMMARY_KEYS:
        summary[f'{key}_std'] = _number(std.get(key))
    summary['rms'] = _number(fit.rms)
    summary['area_rms'] = _number(fit.area_rms)
    summary['replicates'] = fit.replicates
    summary['online'] = {key: online[key] for key in FITTED_KEYS}
    return summary


def _format(value, std=None, unit='') -> str:
    if value is None:
        return '-'
    text = f'{value:.4g}'
    if std is not None:
        text += f' +/- {std:.2g}'
    return text + (f' {unit}' if unit else '')


#: rows of the text summary: (label, key, unit; stamps relative to line stretch in ms)
ROWS = (('C_init', 'c_init', ''), ('beta', 'beta', ''), ('V_i', 'v_i', 'm/s'),
        ('V_T', 'v_terminal', 'm/s'), ('delta(t_i)', 'delta_i', ''),
        ('t_f - t_ls', 't_inflation_end', 'ms'), ('b0', 'b0', 'm^2'), ('b1', 'b1', 'm^2/s^6'),
        ('riser compliance', 'riser_compliance', 'm/N'), ('airspeed lag', 'airspeed_lag', 's'),
        ('load scale', 'load_scale', ''))


def format_fit(summary: dict, truth: Optional[dict], name: str) -> str:
    """
    Return the human summary.

    Each fitted value +/- 1 sigma, beside the online estimate and the truth where known.
    """
    t_ls = summary['t_line_stretch']
    online = summary['online']
    truth = truth or {}
    lines = [f'{name}: whole-record fit ({summary["replicates"]} bootstrap replicates), '
             f'airspeed residual RMS {_format(summary["rms"], unit="m/s")}',
             f'  {"":18s} {"fit +/- 1 sigma":>26s} {"online":>12s} {"truth":>12s}']
    for label, key, unit in ROWS:
        value, std = summary[key], summary[f'{key}_std']
        on, tr = online.get(key), truth.get(key)
        if unit == 'ms':
            value, on, tr = (None if x is None else 1e3 * (x - t_ls) for x in (value, on, tr))
            std = None if std is None else 1e3 * std
        lines.append(f'  {label:18s} {_format(value, std, unit):>26s} '
                     f'{_format(on):>12s} {_format(tr):>12s}')
    return '\n'.join(lines)


def add_fit_option(parser, what: str) -> None:
    """
    Add ``--fit`` and ``--replicates N`` to another command (``report``, ``campaign``).

    ``what``: what ``--fit`` fits, for its help (e.g. 'each recording').
    """
    parser.add_argument('--fit', action='store_true',
                        help=f'also fit {what} whole (decel-drag fit) and show the fit beside '
                             'the online estimate')
    parser.add_argument('--replicates', type=int, default=None, metavar='N',
                        help=f'bootstrap replicates of the fit\'s standard errors (with --fit; '
                             f'default {REPLICATES})')


def asked_replicates(args) -> Optional[int]:
    """
    Return the bootstrap replicates :func:`add_fit_option`'s options ask for; None without --fit.

    Raises
    ------
    errors.CliError
        A negative ``--replicates``.

    """
    replicates = _checked(REPLICATES if args.replicates is None else args.replicates)
    return replicates if args.fit else None


def _checked(replicates: int) -> int:
    """Return ``--replicates``' value; a negative one is a :class:`errors.CliError`."""
    from ..errors import CliError
    if replicates < 0:
        raise CliError(f'--replicates must be 0 or more, not {replicates}')
    return replicates


def add_arguments(parser) -> None:
    """``decel-drag fit BAG [--params-file F] [--replicates N] [--seed S] [--json]``."""
    parser.add_argument('bag', help='MCAP drop recording')
    parser.add_argument('--params-file',
                        help='ROS 2 parameters YAML (wins over the drop metadata)')
    parser.add_argument('--replicates', type=int, default=REPLICATES,
                        help=f'bootstrap replicates of the standard errors (default '
                        f'{REPLICATES}; 0: none)')
    parser.add_argument('--seed', type=int, default=0, help='seed of the bootstrap')
    parser.add_argument('--json', action='store_true',
                        help='print one JSON object with the keys of replay --json (the '
                        'fitted values in place of the online ones), then '
                        + ', '.join(FIT_KEYS[len(SUMMARY_KEYS):]))


def run(args) -> int:
    """Fit ``args.bag``; prints the summary (or JSON) and returns 0."""
    from ..errors import CliError
    _checked(args.replicates)
    try:
        overrides = load_params_file(args.params_file) if args.params_file else None
        summary, _, result = fit_recording(args.bag, overrides=overrides,
                                           replicates=args.replicates, seed=args.seed)
    except (RecordingError, ValueError, OSError) as exc:
        raise CliError(str(exc)) from None
    for warning in result.warnings:
        print(f'decel-drag fit: warning: {warning}', file=sys.stderr)
    if args.json:
        print(json.dumps(summary, allow_nan=False))
    else:
        print(format_fit(summary, result.truth, result.path.name))
    return 0
