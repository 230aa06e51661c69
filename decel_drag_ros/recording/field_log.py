"""
Field logs: CSV telemetry of a drop (accelerometer and GNSS speeds) read into SI samples.

A :class:`LogMap` says how to read one kind of CSV log: the separator, the decimal mark, the
header line, the column of each quantity and its unit. :func:`load_map` gives a preset
(:data:`MAP_PRESETS`, ``preset:sensbox``) or reads a YAML map (which may start from a preset
and override parts of it). :func:`parse_log` reads the rows into a :class:`FieldLog`: the
specific force's magnitude (m/s^2) and the ground velocity (m/s, level frame, z up) with their
times (integer ns on the log's own time origin); rows it cannot use are counted with the reason,
never fatal here. :func:`riser_loads` and :func:`airspeeds` convert those into the recording
contract's inputs: riser load = payload mass x |specific force| (less the payload's own drag
when its drag area is known), airspeed = ground velocity - wind.

Pure: no MCAP, no ROS.
"""
import csv
import math
from dataclasses import dataclass, field, replace
from decimal import Decimal, InvalidOperation
from pathlib import Path
from typing import Dict, Iterable, List, Mapping, Optional, Tuple

import numpy as np

from ..drop import STANDARD_GRAVITY, DropParameters

#: quantities a map names columns for; the first six are required
QUANTITIES = ('time', 'acc_x', 'acc_y', 'acc_z', 'ground_speed', 'vertical_speed',
              'time_fraction', 'heading')
REQUIRED = QUANTITIES[:6]
#: unit groups of the map's ``units`` -> {unit name: factor to SI (time: to ns)}; the fraction
#: unit ``1/N`` stands for ``1/20``, ``1/50``...: a count of 1/N s within the second
UNITS = {
    'time': {'s': 1_000_000_000, 'ms': 1_000_000, 'hh:mm:ss': 1_000_000_000,
             'gps': 1_000_000_000},
    'time_fraction': {'fraction': 1_000_000_000, 'ms': 1_000_000},
    'acceleration': {'m/s^2': 1.0, 'g': STANDARD_GRAVITY, 'mg': 1e-3 * STANDARD_GRAVITY},
    'ground_speed': {'m/s': 1.0, 'km/h': 1.0 / 3.6, 'kt': 1852.0 / 3600.0, 'dm/s': 0.1,
                     'cm/s': 0.01},
    'vertical_speed': {'m/s': 1.0, 'km/h': 1.0 / 3.6, 'kt': 1852.0 / 3600.0, 'dm/s': 0.1,
                       'cm/s': 0.01},
    'heading': {'deg': 1.0, 'deg/10': 0.1},
}
#: separators by name (``whitespace``: any run of blanks)
SEPARATORS = {',': ',', ';': ';', 'tab': '\t', '\t': '\t', '|': '|', 'whitespace': None}
DECIMAL_MARKS = ('.', ',')
#: GPS time 0 (1980-01-06 00:00 UTC) in UNIX s, and GPS - UTC (leap seconds since 2017)
GPS_EPOCH_UNIX = 315_964_800
GPS_LEAP_SECONDS = 18
#: keys of a YAML map
MAP_KEYS = ('preset', 'separator', 'decimal', 'header_line', 'columns', 'units',
            'vertical_positive', 'repeated_speeds')
#: largest magnitude of a measured value (the map's unit), digits before the decimal mark of a
#: time field, largest magnitude of a time (ns)
MAX_VALUE = 1.0e9
MAX_TIME_DIGITS = 16
MAX_TIME_NS = 1 << 62
_NS = 1_000_000_000


class FieldLogError(ValueError):
    """A map or log that cannot be used at all, with a one-line reason."""


@dataclass(frozen=True)
class LogMap:
    """
    How to read one kind of CSV field log.

    Attributes
    ----------
    separator : str
        Field separator name (a key of :data:`SEPARATORS`).
    decimal : str
        Decimal mark of the numbers, ``.`` or ``,``.
    header_line : int
        Line (1-based) holding the column names; the lines before it are skipped.
    columns : dict
        Quantity (:data:`QUANTITIES`) -> column name.
    units : dict
        Unit group (:data:`UNITS`) -> unit name.
    vertical_positive : str
        ``up`` (a variometer's climb rate) or ``down`` (a sink rate) for ``vertical_speed``.
    repeated_speeds : str
        ``keep``: every row's speeds are a sample; ``skip``: a row repeating the previous
        speed row's ground speed, vertical speed and heading exactly carries no new sample (a
        logger holding the last GNSS fix in every row).

    """

    separator: str = ','
    decimal: str = '.'
    header_line: int = 1
    columns: Dict[str, str] = field(default_factory=dict)
    units: Dict[str, str] = field(default_factory=lambda: {
        'time': 's', 'time_fraction': 'fraction', 'acceleration': 'm/s^2',
        'ground_speed': 'm/s', 'vertical_speed': 'm/s', 'heading': 'deg'})
    vertical_positive: str = 'up'
    repeated_speeds: str = 'keep'


#: preset name -> map. ``sensbox``: a Flytec SensBox-style log (the manufacturer's column names
#: and units): ``Time`` GPS time in whole s (since 1980-01-06 00:00 UTC), ``Fraction`` the
#: fraction of that second (0 <= f < 1), ``Acc_X/Y/Z`` m/s^2, ``Speed_gnd`` dm/s, ``Vario``
#: cm/s positive up; comma-separated, decimal point, header on line 1
MAP_PRESETS = {
    'sensbox': LogMap(
        columns={'time': 'Time', 'time_fraction': 'Fraction', 'acc_x': 'Acc_X',
                 'acc_y': 'Acc_Y', 'acc_z': 'Acc_Z', 'ground_speed': 'Speed_gnd',
                 'vertical_speed': 'Vario'},
        units={'time': 'gps', 'time_fraction': 'fraction', 'acceleration': 'm/s^2',
               'ground_speed': 'dm/s', 'vertical_speed': 'cm/s', 'heading': 'deg/10'}),
}


def _choice(what: str, value, allowed) -> str:
    if not isinstance(value, str) or value not in allowed:
        raise FieldLogError(f'unknown {what} {value!r} (known: {", ".join(allowed)})')
    return value


def _preset(name) -> LogMap:
    return MAP_PRESETS[_choice('map preset', name, tuple(MAP_PRESETS))]


def _string_mapping(what: str, value, allowed, optional=()) -> Dict[str, Optional[str]]:
    """
    Return a map's ``columns`` or ``units``.

    Keys from ``allowed`` to names (None: an ``optional`` key removed).
    """
    if not isinstance(value, dict):
        raise FieldLogError(f'map {what}: expected a mapping of {" / ".join(allowed)} to names')
    for key, text in value.items():
        _choice(f'map {what} key', key, allowed)
        if not (isinstance(text, str) and text) and not (text is None and key in optional):
            raise FieldLogError(f'map {what}.{key}: {text!r} is not a name')
    return dict(value)


def map_from_mapping(values: Mapping, where: str = 'map') -> LogMap:
    """
    Return a :class:`LogMap` from a YAML map's mapping.

    ``preset`` (the base, else plain SI units and no columns) overridden by the other keys
    (:data:`MAP_KEYS`; ``columns`` and ``units`` key by key).

    Raises
    ------
    FieldLogError
        An unknown key, preset, quantity, unit, separator or decimal mark, or a required
        column missing (named).

    """
    if not isinstance(values, Mapping):
        raise FieldLogError(f'{where}: expected a mapping of {", ".join(MAP_KEYS)}')
    for key in values:
        if key not in MAP_KEYS:
            raise FieldLogError(f'{where}: unknown key {key!r} (known: {", ".join(MAP_KEYS)})')
    base = _preset(values['preset']) if 'preset' in values else LogMap()
    columns = {**base.columns, **_string_mapping('columns', values.get('columns', {}),
                                                 QUANTITIES, optional=QUANTITIES[6:])}
    columns = {quantity: name for quantity, name in columns.items() if name is not None}
    units = {**base.units, **_string_mapping('units', values.get('units', {}), tuple(UNITS))}
    header_line = values.get('header_line', base.header_line)
    if isinstance(header_line, bool) or not isinstance(header_line, int) or header_line < 1:
        raise FieldLogError(f'{where} header_line: {header_line!r} is not a line number (>= 1)')
    log_map = replace(
        base, columns=columns, units=units, header_line=header_line,
        separator=_choice('separator', values.get('separator', base.separator),
                          tuple(SEPARATORS)),
        decimal=_choice('decimal mark', values.get('decimal', base.decimal), DECIMAL_MARKS),
        vertical_positive=_choice('vertical_positive', values.get(
            'vertical_positive', base.vertical_positive), ('up', 'down')),
        repeated_speeds=_choice('repeated_speeds', values.get(
            'repeated_speeds', base.repeated_speeds), ('keep', 'skip')))
    return check_map(log_map, where)


def check_map(log_map: LogMap, where: str = 'map') -> LogMap:
    """
    Return ``log_map`` if it is usable, else raise FieldLogError naming the first problem.

    Usable: its units known, its required columns named, its separator and decimal mark
    distinct.
    """
    for group, unit in log_map.units.items():
        if unit not in UNITS[group] and not (group == 'time_fraction' and _count_unit(unit)):
            known = (*UNITS[group], *(('1/N (N a count, e.g. 1/20)',)
                                      if group == 'time_fraction' else ()))
            raise FieldLogError(f'unknown {group} unit {unit!r} (known: {", ".join(known)})')
    missing = [q for q in REQUIRED if q not in log_map.columns]
    if missing:
        raise FieldLogError(f'{where}: no column named for {", ".join(missing)} (map columns)')
    if log_map.decimal == ',' and log_map.separator == ',':
        raise FieldLogError(f'{where}: decimal mark "," needs another separator (;, tab, |, '
                            f'whitespace)')
    return log_map


def _count_unit(unit: str) -> Optional[int]:
    """N of a fraction unit ``1/N`` (N a whole number >= 2), else None."""
    head, _, count = unit.partition('/')
    return int(count) if head == '1' and count.isdigit() and int(count) >= 2 else None


def _fraction_ns(unit: str) -> Decimal:
    """Return the nanoseconds per unit of the time fraction column."""
    count = _count_unit(unit)
    return Decimal(_NS) / count if count else Decimal(UNITS['time_fraction'][unit])


def load_map(spec: str) -> LogMap:
    """
    Return the map ``preset:NAME`` or the YAML map file ``spec``.

    Raises
    ------
    FieldLogError
        An unknown preset, an unreadable file or a bad map (named).

    """
    if spec.startswith('preset:'):
        return _preset(spec[len('preset:'):])
    import yaml
    try:
        values = yaml.safe_load(Path(spec).read_text(encoding='utf-8'))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        reason = getattr(exc, 'strerror', None) or ' '.join(str(exc).split())
        raise FieldLogError(f'cannot read map {spec}: {reason}') from None
    return map_from_mapping(values, where=f'map {spec}')


# ----------------------------------------------------------------------------- parsing

@dataclass
class FieldLog:
    """
    A field log's usable samples (SI) and what was left out.

    Attributes
    ----------
    load_time_ns : numpy.ndarray of int64
        Times of the acceleration samples, ns on the log's time origin.
    specific_force : numpy.ndarray
        |specific force| of each, m/s^2.
    speed_time_ns : numpy.ndarray of int64
        Times of the speed samples, ns on the log's time origin.
    ground_velocity : numpy.ndarray, shape (N, 3)
        Ground velocity of each, m/s: x along the heading (east with a heading column), y
        (north with a heading column), z up.
    rows : int
        Data rows read (blank lines not counted).
    unparsable : list of (int, str)
        (line number, reason) of every data row left out.

    """

    load_time_ns: np.ndarray
    specific_force: np.ndarray
    speed_time_ns: np.ndarray
    ground_velocity: np.ndarray
    rows: int
    unparsable: List[Tuple[int, str]]

    def summary(self, source: str, examples: int = 3) -> str:
        """One line: how many data rows were unparsable and why (the first ``examples``)."""
        shown = '; '.join(f'line {line}: {why}' for line, why in self.unparsable[:examples])
        more = '; ...' if len(self.unparsable) > examples else ''
        return (f'{source}: {len(self.unparsable)} of {self.rows} data rows unparsable, left '
                f'out ({shown}{more})')


class _RowError(ValueError):
    """Why one data row cannot be used."""


def _number(text: str, decimal: str, name: str) -> float:
    """Return a measured value: finite, at most :data:`MAX_VALUE` in magnitude."""
    try:
        value = float(text.replace(decimal, '.') if decimal != '.' else text)
    except ValueError:
        raise _RowError(f'{name} {text!r} is not a number') from None
    if not math.isfinite(value):
        raise _RowError(f'{name} {text!r} is not finite')
    if abs(value) > MAX_VALUE:
        raise _RowError(f'{name} {text!r} is out of range (|value| <= {MAX_VALUE:g})')
    return value


def _decimal(text: str, decimal: str, name: str) -> Decimal:
    """Return a time field, exact: finite, below 10^:data:`MAX_TIME_DIGITS` in magnitude."""
    try:
        value = Decimal(text.replace(decimal, '.') if decimal != '.' else text)
    except InvalidOperation:
        raise _RowError(f'{name} {text!r} is not a number') from None
    if not value.is_finite():
        raise _RowError(f'{name} {text!r} is not finite')
    if value and value.adjusted() >= MAX_TIME_DIGITS:
        raise _RowError(f'{name} {text!r} is out of range (|value| < 1e{MAX_TIME_DIGITS})')
    return value


def _clock_seconds(text: str, decimal: str, name: str) -> Decimal:
    """``hh:mm:ss[.fff]`` as seconds of the day."""
    parts = text.split(':')
    if len(parts) != 3 or not all(parts):
        raise _RowError(f'{name} {text!r} is not hh:mm:ss')
    hours, minutes = (_decimal(p, decimal, name) for p in parts[:2])
    seconds = _decimal(parts[2], decimal, name)
    if not (0 <= hours < 24 and 0 <= minutes < 60 and 0 <= seconds < 60) or \
            hours != int(hours) or minutes != int(minutes):
        raise _RowError(f'{name} {text!r} is not a time of day hh:mm:ss')
    return hours * 3600 + minutes * 60 + seconds


def _time_ns(fields: Dict[str, str], log_map: LogMap) -> int:
    """Return the row's time, integer ns on the log's origin (GPS times: UNIX)."""
    unit, name = log_map.units['time'], log_map.columns['time']
    text = fields['time']
    if not text:
        raise _RowError(f'{name} is empty')
    seconds = _clock_seconds(text, log_map.decimal, name) if unit == 'hh:mm:ss' else \
        _decimal(text, log_map.decimal, name)
    ns = seconds * UNITS['time'][unit]
    if abs(ns) > MAX_TIME_NS:
        raise _RowError(f'{name} {text!r} is out of range (|time| <= {MAX_TIME_NS // _NS} s)')
    ns = int(ns)
    if unit == 'gps':
        ns += (GPS_EPOCH_UNIX - GPS_LEAP_SECONDS) * _NS
    if 'time_fraction' in fields:
        unit = log_map.units['time_fraction']
        name = log_map.columns['time_fraction']
        fraction = _decimal(fields['time_fraction'], log_map.decimal, name) \
            if fields['time_fraction'] else Decimal(0)
        ns_part = int(fraction * _fraction_ns(unit))
        if not 0 <= ns_part < _NS:
            raise _RowError(f'{name} {fields["time_fraction"]!r} is not within one second '
                            f'(unit {unit})')
        ns += ns_part
    return ns


def _group(fields: Dict[str, str], names: Tuple[str, ...], log_map: LogMap):
    """
    Return the group's values.

    (the map's units, not yet SI), or None when all its fields are empty.
    """
    present = [q for q in names if fields.get(q)]
    if not present:
        return None
    if len(present) < len(names):
        empty = [log_map.columns[q] for q in names if q not in present]
        raise _RowError(f'{", ".join(empty)} empty beside {log_map.columns[present[0]]}')
    return tuple(_number(fields[q], log_map.decimal, log_map.columns[q]) for q in names)


def _column_indices(header: List[str], line: int, log_map: LogMap,
                    source: str) -> Dict[str, int]:
    """
    Quantity -> index of its column in ``header``.

    (the file's ``line``; FieldLogError for a missing column).
    """
    indices = {}
    for quantity, name in log_map.columns.items():
        if name not in header:
            listed = ', '.join(header[:20]) + (', ...' if len(header) > 20 else '')
            raise FieldLogError(f'{source}: unknown column {name!r} ({quantity}): not in the '
                                f'header line {line} ({listed})')
        indices[quantity] = header.index(name)
    return indices


def _split_rows(lines: Iterable[str], log_map: LogMap):
    """
    (line number, fields or the reason the line cannot be split) of every non-blank line.

    Whitespace around fields stripped.
    """
    separator = SEPARATORS[log_map.separator]
    if separator is None:
        for number, line in enumerate(lines, 1):
            if line.strip():
                yield number, line.split()
        return
    reader = csv.reader(lines, delimiter=separator)
    while True:
        try:
            row = next(reader)
        except StopIteration:
            return
        except csv.Error as exc:
            yield reader.line_num, str(exc)
            continue
        if any(cell.strip() for cell in row):
            yield reader.line_num, [cell.strip() for cell in row]


class _Parser:
    """The row-by-row state of :func:`parse_log`."""

    ACC = ('acc_x', 'acc_y', 'acc_z')

    def __init__(self, log_map: LogMap):
        self.map = log_map
        self.speed_names = ('ground_speed', 'vertical_speed') + (
            ('heading',) if 'heading' in log_map.columns else ())
        self.last_ns: Optional[int] = None
        self.last_speed_fields: Optional[tuple] = None
        self.load_t, self.force, self.speed_t, self.velocity = [], [], [], []

    def row(self, fields: Dict[str, str]) -> None:
        """Take one data row's samples (_RowError when it is unusable)."""
        ns = _time_ns(fields, self.map)
        if self.last_ns is not None and ns <= self.last_ns:
            raise _RowError(f'time {(ns - self.last_ns) * 1e-9:+.6g} s from the previous '
                            f'row\'s (times must increase)')
        acc = _group(fields, self.ACC, self.map)
        speed_fields = tuple(fields[q] for q in self.speed_names)
        speed = _group(fields, self.speed_names, self.map)
        if speed is not None and self.map.repeated_speeds == 'skip' \
                and speed_fields == self.last_speed_fields:
            speed = None
        if acc is None and speed is None:
            raise _RowError('neither an acceleration nor a speed')
        self.last_ns = ns
        if acc is not None:
            self.load_t.append(ns)
            self.force.append(math.sqrt(sum(a * a for a in acc))
                              * UNITS['acceleration'][self.map.units['acceleration']])
        if speed is not None:
            self.last_speed_fields = speed_fields
            self.speed_t.append(ns)
            self.velocity.append(self._velocity(speed))

    def _velocity(self, speed: tuple) -> Tuple[float, float, float]:
        units = self.map.units
        ground = speed[0] * UNITS['ground_speed'][units['ground_speed']]
        vertical = speed[1] * UNITS['vertical_speed'][units['vertical_speed']]
        if self.map.vertical_positive == 'down':
            vertical = -vertical
        if len(speed) < 3:
            return ground, 0.0, vertical
        heading = math.radians(speed[2] * UNITS['heading'][units['heading']])
        return ground * math.sin(heading), ground * math.cos(heading), vertical


def parse_log(lines: Iterable[str], log_map: LogMap, source: str = 'log') -> FieldLog:
    """
    Read a CSV field log.

    Parameters
    ----------
    lines : iterable of str
        The log's lines.
    log_map : LogMap
        The map of the log's columns onto the contract's quantities.
    source : str
        The log's name in messages.

    Returns
    -------
    FieldLog
        A data row is left out (counted, with the reason) when the CSV reader cannot split
        it, it has another number of fields than the header, an unparsable, non-finite or
        out-of-range number, a time that does not increase on the previous usable row's,
        part of a group (acceleration x/y/z; ground and vertical speed) empty, or neither
        group. A group left entirely empty is no sample.

    Raises
    ------
    FieldLogError
        No header line, an unreadable one, or a column the map names missing from it.

    """
    rows = _split_rows(lines, log_map)
    header = None
    for header_number, cells in rows:
        if header_number >= log_map.header_line:
            header = cells
            break
    if header is None:
        raise FieldLogError(f'{source}: no header line (line {log_map.header_line} or later)')
    if isinstance(header, str):
        raise FieldLogError(f'{source}: header line {header_number}: {header}')
    indices = _column_indices(header, header_number, log_map, source)
    parser = _Parser(log_map)
    count, unparsable = 0, []
    for number, cells in rows:
        count += 1
        try:
            if isinstance(cells, str):
                raise _RowError(cells)
            if len(cells) != len(header):
                raise _RowError(f'{len(cells)} fields, the header has {len(header)}')
            parser.row({q: cells[i] for q, i in indices.items()})
        except _RowError as exc:
            unparsable.append((number, str(exc)))
    return FieldLog(np.array(parser.load_t, dtype=np.int64), np.array(parser.force, float),
                    np.array(parser.speed_t, dtype=np.int64),
                    np.array(parser.velocity, float).reshape(-1, 3), count, unparsable)


def read_log(path, log_map: LogMap) -> FieldLog:
    """:func:`parse_log` of the file ``path`` (FieldLogError when it cannot be read)."""
    try:
        with open(path, encoding='utf-8-sig', newline='') as f:
            return parse_log(f, log_map, source=str(path))
    except (OSError, UnicodeDecodeError) as exc:
        reason = getattr(exc, 'strerror', None) or ' '.join(str(exc).split())
        raise FieldLogError(f'cannot read {path}: {reason}') from None


# ----------------------------------------------------------------------------- conversion

def airspeeds(log: FieldLog, wind=(0.0, 0.0)) -> np.ndarray:
    """
    Airspeed vectors (N, 3), m/s.

    The ground velocity less the horizontal ``wind`` (the air's velocity over the ground, m/s, in
    the same level frame).
    """
    return log.ground_velocity - np.array([wind[0], wind[1], 0.0])


def riser_loads(log: FieldLog, drop: DropParameters, airspeed: np.ndarray,
                payload_drag_area: float = 0.0) -> np.ndarray:
    """
    Riser tension at each acceleration sample, N: m |f| - 1/2 rho (C_D A)_payload V^2.

    Parameters
    ----------
    log : FieldLog
        The read log.
    drop : DropParameters
        m = ``payload_mass`` (the total suspended mass), rho = ``air_density``.
    airspeed : numpy.ndarray, shape (M, 3)
        Airspeed at the log's speed samples, m/s (:func:`airspeeds`); V is its magnitude
        interpolated linearly at the acceleration times (held before the first and after the
        last).
    payload_drag_area : float
        The payload's own drag area (C_D A), m^2; 0: no drag subtracted.

    """
    loads = drop.payload_mass * log.specific_force
    if payload_drag_area > 0.0 and len(airspeed):
        speed = np.interp(log.load_time_ns.astype(float), log.speed_time_ns.astype(float),
                          np.linalg.norm(airspeed, axis=1))
        loads = loads - 0.5 * drop.air_density * payload_drag_area * speed ** 2
    return loads
