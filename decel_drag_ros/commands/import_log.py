"""
``decel-drag import CSV -o OUT.mcap --params-file DROP.yaml``: a field log into a recording.

The CSV (read with a map, :mod:`decel_drag_ros.recording.field_log`: ``--map preset:sensbox`` by
default or a YAML map file) becomes a recording in the contract, so it replays, reports and plays
like any other:

* ``/drop/riser_load/<cell>`` (``--cell``, default ``imu``; WrenchStamped, force.z = tension):
  payload mass x |specific force| at every acceleration sample, less the payload's own drag
  1/2 rho (C_D A) V^2 when the parameters file gives ``payload_drag_area`` (m^2);
* ``/drop/airspeed`` (TwistStamped, frame ``drop_level``: x along the heading, z up): the ground
  velocity at every speed sample less ``--wind``;
* stamps (= log times) = ``--start-time`` (UNIX s, default 0) + the log's times;
* metadata ``drop`` from the parameters file and ``field_log`` (source, map, counts, options).

Rows that cannot be used are left out and counted in one summary line on stderr; only a log
with no usable acceleration or no usable speed is refused.
"""
import math
import sys
from decimal import Decimal, InvalidOperation
from pathlib import Path
from typing import Dict, Tuple

import numpy as np

from ..recording.bag import RecordingError, RecordingWriter
from ..recording.cdr import encode_stamped6
from ..contract import AIRSPEED_TOPIC, AIRSPEED_TYPE, RISER_LOAD_PREFIX, RISER_LOAD_TYPE
from ..drop import DropParameters
from ..errors import CliError
from ..recording.field_log import (FieldLog, FieldLogError, airspeeds, load_map, read_log,
                                   riser_loads)
from ..ros.parameters import load_params_file, resolve, split_known

#: the airspeed's frame (the simulator's level frame: x along the track, z up)
FRAME_ID = 'drop_level'
#: largest payload drag area accepted, m^2
MAX_PAYLOAD_DRAG_AREA = 1.0e3
#: largest --start-time magnitude, s
MAX_START_TIME = 2 ** 32
#: stamps must fit ``builtin_interfaces/Time`` (int32 s)
MAX_STAMP_NS = (2 ** 31 - 1) * 1_000_000_000
_NS = 1_000_000_000


def add_arguments(parser) -> None:
    """``decel-drag import`` arguments."""
    parser.add_argument('csv', help='field log (CSV)')
    parser.add_argument('-o', '--output', required=True, help='output recording (.mcap)')
    parser.add_argument('--params-file', required=True,
                        help='ROS 2 parameters YAML with the drop parameters (payload_mass ... '
                             'air_density or altitude; optional payload_drag_area, m^2)')
    parser.add_argument('--map', default='preset:sensbox',
                        help='how to read the CSV: preset:sensbox (default) or a YAML map file '
                             '(columns, units, separator, decimal, header_line; see '
                             'docs/field-logs.md)')
    parser.add_argument('--wind', default='0', metavar='WX[,WY]',
                        help='horizontal wind (velocity of the air over the ground), m/s, in '
                             'the level frame: x along the heading (east with a heading column), '
                             'y across it (north); default 0')
    parser.add_argument('--start-time', default='0', metavar='UNIX_S',
                        help='UNIX time of the log\'s time origin, s (a time-of-day log: its '
                             'midnight UTC); default 0 (GPS times are converted to UNIX times '
                             'and need none)')
    parser.add_argument('--cell', default='imu',
                        help='riser-load cell name: topic /drop/riser_load/CELL (default imu)')


def _wind(text: str) -> Tuple[float, float]:
    try:
        values = [float(v) for v in text.split(',')]
    except ValueError:
        values = []
    if not 1 <= len(values) <= 2 or not all(math.isfinite(v) for v in values):
        raise CliError(f'--wind {text!r}: give WX or WX,WY in m/s')
    return values[0], values[1] if len(values) > 1 else 0.0


def _start_ns(text: str) -> int:
    try:
        value = Decimal(text)
    except InvalidOperation:
        value = Decimal('nan')
    if not value.is_finite() or (value and value.adjusted() >= 10) or \
            not -MAX_START_TIME <= value <= MAX_START_TIME:
        raise CliError(f'--start-time {text!r} is not a UNIX time in s (|time| <= '
                       f'{MAX_START_TIME} s)')
    return int(value * _NS)


def _cell(name: str) -> str:
    if not name.replace('_', 'a').isalnum() or not name[0].isalpha():
        raise CliError(f'--cell {name!r} is not a topic name token (letters, digits, _)')
    return name


def _parameters(path) -> Tuple[DropParameters, float]:
    """(drop parameters, payload drag area in m^2 or 0) from the parameters file."""
    try:
        values = load_params_file(path)
        known, _ = split_known(values)
        drop = resolve(known).drop
    except ValueError as exc:
        raise CliError(str(exc)) from None
    area = values.get('payload_drag_area')
    area = 0.0 if area is None else area
    if isinstance(area, bool) or not isinstance(area, (int, float)) or not (
            0.0 <= area <= MAX_PAYLOAD_DRAG_AREA):
        raise CliError(f'payload_drag_area={area!r} is outside the allowed range 0 <= '
                       f'payload_drag_area <= {MAX_PAYLOAD_DRAG_AREA:g} m^2')
    return drop, float(area)


def _stamps(times_ns: np.ndarray, start_ns: int) -> np.ndarray:
    stamps = times_ns + start_ns
    if len(stamps) and (stamps[0] < 0 or stamps[-1] > MAX_STAMP_NS):
        raise CliError(f'stamps from {stamps[0] / _NS:.3f} to {stamps[-1] / _NS:.3f} s are '
                       f'outside 0 .. 2^31 s (UNIX time): give --start-time')
    return stamps


def write_recording(path, log: FieldLog, drop: DropParameters, loads, airspeed,
                    start_ns: int, cell: str, metadata: Dict[str, str]) -> Path:
    """
    Write an imported field log as a recording in the contract.

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` file (overwritten).
    log : field_log.FieldLog
        Its sample times (ns on the log's origin).
    drop : DropParameters
        Written as the ``drop`` metadata.
    loads : numpy.ndarray
        Riser tension at each acceleration sample, N (``force.z`` on
        ``/drop/riser_load/<cell>``).
    airspeed : numpy.ndarray, shape (M, 3)
        Airspeed at each speed sample, m/s (``twist.linear`` on ``/drop/airspeed``).
    start_ns : int
        UNIX time of the log's origin, ns: stamp = log time = ``start_ns`` + the sample's time.
    cell : str
        The load cell's name.
    metadata : dict
        The ``field_log`` metadata record.

    Returns
    -------
    Path
        ``path``; messages in log-time order, a load before an airspeed of the same time.

    Raises
    ------
    CliError
        Stamps outside 0 .. 2^31 s (nothing is written).

    """
    riser_topic = RISER_LOAD_PREFIX + cell
    events = [(int(t), 0, float(v)) for t, v in zip(_stamps(log.load_time_ns, start_ns), loads)]
    events += [(int(t), 1, tuple(v)) for t, v in
               zip(_stamps(log.speed_time_ns, start_ns), airspeed.tolist())]
    events.sort(key=lambda e: (e[0], e[1]))
    with RecordingWriter(path) as writer:
        writer.add_channel(AIRSPEED_TOPIC, AIRSPEED_TYPE)
        writer.add_channel(riser_topic, RISER_LOAD_TYPE)
        writer.add_metadata('drop', drop.to_metadata())
        writer.add_metadata('field_log', metadata)
        for stamp, kind, value in events:
            if kind:
                writer.write(AIRSPEED_TOPIC, stamp,
                             encode_stamped6(stamp, FRAME_ID, (*value, 0.0, 0.0, 0.0)))
            else:
                writer.write(riser_topic, stamp,
                             encode_stamped6(stamp, f'riser_{cell}', (0.0, 0.0, value, 0.0, 0.0,
                                                                      0.0)))
    return Path(path)


def _rate(times_ns: np.ndarray) -> float:
    """Median sample rate, Hz (0 for fewer than two samples)."""
    if len(times_ns) < 2:
        return 0.0
    return _NS / float(np.median(np.diff(times_ns)))


def run(args) -> int:
    """Run ``decel-drag import``."""
    wind, start_ns, cell = _wind(args.wind), _start_ns(args.start_time), _cell(args.cell)
    drop, drag_area = _parameters(args.params_file)
    try:
        log = read_log(args.csv, load_map(args.map))
    except FieldLogError as exc:
        raise CliError(str(exc)) from None
    if log.unparsable:
        print(f'decel-drag import: warning: {log.summary(args.csv)}', file=sys.stderr)
    for what, times in (('acceleration', log.load_time_ns), ('speed', log.speed_time_ns)):
        if not len(times):
            raise CliError(f'{args.csv}: no usable {what} row (of {log.rows} data rows, '
                           f'{len(log.unparsable)} unparsable); check --map')
    airspeed = airspeeds(log, wind)
    loads = riser_loads(log, drop, airspeed, drag_area)
    metadata = {'source': Path(args.csv).name, 'map': args.map, 'rows': str(log.rows),
                'unparsable_rows': str(len(log.unparsable)), 'wind': f'{wind[0]!r},{wind[1]!r}',
                'start_time': args.start_time, 'payload_drag_area': repr(drag_area)}
    try:
        path = write_recording(args.output, log, drop, loads, airspeed, start_ns, cell, metadata)
    except (OSError, RecordingError) as exc:
        raise CliError(f'cannot write {args.output}: {getattr(exc, "strerror", None) or exc}') \
            from None
    print(f'{path}: {len(loads)} riser loads ({_rate(log.load_time_ns):.3g} Hz) on '
          f'{RISER_LOAD_PREFIX}{cell}, {len(airspeed)} airspeeds '
          f'({_rate(log.speed_time_ns):.3g} Hz), {log.rows - len(log.unparsable)} of '
          f'{log.rows} rows used')
    return 0
