"""
The ``decel_drag`` parameters, shared by the node (ROS parameters) and ``replay --params-file``.

One table, :data:`PARAMETERS`, describes every parameter (type, default, unit, allowed range,
description); :func:`resolve` turns a mapping of values into validated settings, raising a
``ValueError`` that names the first bad parameter and its allowed range. The node builds its
``ParameterDescriptor`` s from the same table, so the live node and the offline replay accept and
refuse exactly the same configurations.

Topic parameters may be relative (the defaults are: ``drop/airspeed``, the riser loads under
``drop/riser_load/``): :func:`resolve` expands them against a namespace (the node's; the root
namespace for the replay), so at the root namespace they are ``/drop/airspeed`` and
``/drop/riser_load/*``. Parameters files are read with rcl's rules (:func:`load_params_file`:
``/**``, ``/*``, namespaced node names, nested namespace keys). This module imports neither
rclpy nor the MCAP stack.
"""
import math
import numbers
import re
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Callable, Dict, List, Mapping, NamedTuple, Optional, Tuple

from ..drop import PARAMETER_RANGES, DropParameters, check_parameter, describe_range
from ..estimation.estimator import EstimatorConfig
from ..physics.model import ISA_ALTITUDE_RANGE, isa_density

from ..contract import (AIRSPEED_NAME, AIRSPEED_TOPIC, AIRSPEED_TYPE,  # noqa: F401 (re-exported)
                        GNSS_VELOCITY_NAME, IMU_NAME, IMU_TYPE, LOAD_SOURCES,
                        RISER_LOAD_NAMESPACE, RISER_LOAD_PREFIX, RISER_LOAD_TYPE, SPEED_SOURCES)

RELIABILITIES = ('reliable', 'best_effort')
#: the node's name (parameters files are matched against ``<namespace>/decel_drag``)
NODE_NAME = 'decel_drag'


class Spec(NamedTuple):
    """
    One parameter.

    Kind ('double', 'int', 'string', 'string_array'), default (None = required or automatic), unit,
    inclusive range (low, high) or None, description.
    """

    kind: str
    default: object
    unit: str
    limits: Optional[Tuple[float, float]]
    description: str


def _drop_specs() -> Dict[str, Spec]:
    specs = {}
    for name, (unit, low, high, text) in PARAMETER_RANGES.items():
        specs[name] = Spec('double', None, unit, (max(low, 0.0), high),
                           f'{text}{", " + unit if unit else ""} ({describe_range(name)})')
    specs['air_density'] = specs['air_density']._replace(
        description=specs['air_density'].description + '; or give altitude instead')
    return specs


#: every parameter of the node, by name
PARAMETERS: Dict[str, Spec] = {
    **_drop_specs(),
    'altitude': Spec('double', None, 'm', ISA_ALTITUDE_RANGE,
                     'drop altitude above MSL, m; sets air_density from the ISA when air_density '
                     'is not given'),
    'airspeed_topic': Spec('string', AIRSPEED_NAME, '', None,
                           'geometry_msgs/TwistStamped airspeed input (velocity relative to the '
                           'air); a relative name is in the node\'s namespace'),
    'riser_load_topics': Spec('string_array', None, '', None,
                              'geometry_msgs/WrenchStamped load-cell inputs (relative names in '
                              'the node\'s namespace); empty = every '
                              f'{RISER_LOAD_NAMESPACE}/* topic of the node\'s namespace found on '
                              'the graph'),
    'input_reliability': Spec('string', 'reliable', '', None,
                              'QoS reliability of the input subscriptions: reliable or '
                              'best_effort'),
    'input_queue_depth': Spec('int', 1000, '', (1, 100000),
                              'KEEP_LAST depth of each input subscription'),
    'input_order_window': Spec('double', 1.0, 's', (0.0, 5.0),
                               'inputs are re-sequenced into stamp order across topics; a '
                               'topic the others pass by this much arrival time is silent, '
                               'and the node releases what it holds after this much idle input '
                               '(0 = arrival order, lowest latency)'),
    'airspeed_merge_delay': Spec('double', 0.03, 's', (0.0, 0.1),
                                 'the airspeed joins that order this much behind its stamp, so '
                                 'the riser loads never wait for it (at least one airspeed '
                                 'period; its drag output is made on arrival, waiting for '
                                 'nothing)'),
    'load_source': Spec('string', 'cells', '', None,
                        'where the riser load comes from: cells (the riser_load_topics) or imu '
                        '(payload_body_mass x |specific force| of imu_topic, less the '
                        'payload\'s drag when payload_drag_area is given)'),
    'imu_topic': Spec('string', IMU_NAME, '', None,
                      'sensor_msgs/Imu payload IMU input with load_source imu '
                      '(linear_acceleration: the specific force in the payload\'s frame)'),
    'imu_range': Spec('double', None, 'm/s^2', (1.0, 10000.0),
                      'the IMU\'s measuring range: a sample with a component at it is '
                      'saturated, rejected and counted (not set: not checked)'),
    'payload_drag_area': Spec('double', None, 'm^2', (0.0, 1000.0),
                              'drag area of the payload alone, subtracted from the IMU-derived '
                              'riser load (not set: 0)'),
    'payload_body_mass': Spec('double', None, 'kg', (0.0, 1.0e5),
                              'mass of the payload body the IMU rides on (payload_mass less the '
                              'canopy and its lines): the IMU-derived riser load is this mass x '
                              '|specific force| (not set: payload_mass, which overstates the '
                              'load by the canopy\'s share)'),
    'speed_source': Spec('string', 'airspeed', '', None,
                         'where the speed comes from: airspeed (airspeed_topic) or gnss '
                         '(gnss_velocity_topic less the wind)'),
    'gnss_velocity_topic': Spec('string', GNSS_VELOCITY_NAME, '', None,
                                'geometry_msgs/TwistStamped GNSS ground velocity input with '
                                'speed_source gnss (twist.linear in a local ENU frame, m/s)'),
    'wind_velocity': Spec('double_array', None, 'm/s', (-100.0, 100.0),
                          'wind [east, north, up] subtracted from the GNSS velocity (not set: '
                          'zero until estimated from the horizontal drift in steady descent)'),
    'gnss_latency': Spec('double', None, 's', (0.0, 2.0),
                         'how late the GNSS velocity is stamped after the motion it measures '
                         '(not set: 0, the sensor lag fit absorbs it)'),
    'riser_limit_load': Spec('double', None, 'N', (0.0, 1.0e9),
                             'rated total riser load: the decel_drag: opening status is ERROR '
                             'while the 95 % bound of the predicted opening peak exceeds it '
                             '(not set: no alarm)'),
    'forecast_rate': Spec('double', 20.0, 'Hz', (20.0, 1000.0),
                          'forecasts per second of input time (forecast_period = 1 / rate)'),
    'topic_poll_period': Spec('double', 0.5, 's', (0.05, 60.0),
                              'wall-clock period of the graph poll for new riser-load topics'),
}


def _knob_specs() -> Dict[str, Spec]:
    """
    Return one parameter per EstimatorConfig knob, from the field's data.

    Its unit, range and description come from the field's data (riser_cells comes from the topics,
    and forecast_period from forecast_rate).
    """
    specs = {}
    for f in fields(EstimatorConfig):
        if f.name in ('riser_cells', 'forecast_period'):
            continue
        kind = 'int' if f.type in (int, 'int') else 'double'
        specs[f.name] = Spec(kind, f.default, f.metadata['unit'], f.metadata['limits'],
                             f.metadata['description'])
    return specs


PARAMETERS.update(_knob_specs())
#: parameters that change only what is reported and when, neither the physics nor the inputs:
#: changed at run time, they are applied to the running estimator and its estimate is kept
#: (every other change rebuilds the estimator)
REPORTING_ONLY = frozenset({'diagnostics_period', 'stale_timeout', 'forecast_rate',
                            'forecast_output_dt', 'forecast_horizon', 'topic_poll_period',
                            'fault_hold', 'riser_limit_load'})
_CHOICES = {'input_reliability': RELIABILITIES, 'load_source': LOAD_SOURCES,
            'speed_source': SPEED_SOURCES}
_DROP_NAMES = tuple(f.name for f in fields(DropParameters))
#: estimator knobs that map 1:1 onto EstimatorConfig fields
_CONFIG_NAMES = tuple(f.name for f in fields(EstimatorConfig) if f.name in PARAMETERS)


@dataclass(frozen=True)
class Settings:
    """
    Validated node / replay settings.

    Attributes
    ----------
    drop : DropParameters
        The drop's constants.
    config : EstimatorConfig
        The estimator's knobs.
    airspeed_topic : str
        Airspeed input topic, fully qualified.
    riser_load_topics : tuple of str
        Load-cell topics, fully qualified; empty = discover every topic under
        ``riser_load_prefix``.
    input_reliability : str
        'reliable' or 'best_effort'.
    input_queue_depth : int
        Subscription queue depth.
    topic_poll_period : float
        Graph poll period, s (wall clock).
    input_order_window : float
        Hold of the cross-topic stamp ordering, s (``ros_messages.StampOrder``; 0 = none).
    airspeed_merge_delay : float
        How far behind its stamp an airspeed sample is placed in that order, s.
    riser_load_prefix : str
        Fully qualified namespace of the discovered riser-load topics, with its trailing ``/``
        (``/drop/riser_load/`` at the root namespace).
    load_source, speed_source : str
        'cells' or 'imu'; 'airspeed' or 'gnss'. With 'imu', ``riser_load_topics`` is the IMU
        topic alone; with 'gnss', ``airspeed_topic`` is the GNSS velocity topic.
    imu_range : float or None
        Saturation level of an IMU component, m/s^2 (None: not checked).
    payload_drag_area : float
        Drag area of the payload alone, m^2.
    payload_body_mass : float or None
        Mass of the payload body carrying the IMU, kg (None: ``drop.payload_mass``).
    wind_velocity : tuple of 3 float or None
        Wind, east, north, up, m/s (None: estimated in steady descent, zero before).
    gnss_latency : float
        Stamp delay of the GNSS velocity, s.
    riser_limit_load : float or None
        Rated total riser load of the opening alarm, N (None: no alarm).

    """

    drop: DropParameters
    config: EstimatorConfig
    airspeed_topic: str = AIRSPEED_TOPIC
    riser_load_topics: Tuple[str, ...] = ()
    input_reliability: str = 'reliable'
    input_queue_depth: int = 1000
    topic_poll_period: float = 0.5
    input_order_window: float = 1.0
    airspeed_merge_delay: float = 0.03
    riser_load_prefix: str = RISER_LOAD_PREFIX
    load_source: str = 'cells'
    speed_source: str = 'airspeed'
    imu_range: Optional[float] = None
    payload_drag_area: float = 0.0
    payload_body_mass: Optional[float] = None
    wind_velocity: Optional[Tuple[float, float, float]] = None
    gnss_latency: float = 0.0
    riser_limit_load: Optional[float] = None

    def input_type(self, topic: str) -> str:
        """
        Return the contract's message type of input ``topic``.

        The speed input, an IMU or a riser load cell.
        """
        if topic == self.airspeed_topic:
            return AIRSPEED_TYPE
        return IMU_TYPE if self.load_source == 'imu' else RISER_LOAD_TYPE


def describe(name: str) -> str:
    """Describe the allowed values of parameter ``name``: ``0 < payload_mass <= 100000 kg``."""
    if name in PARAMETER_RANGES:
        return describe_range(name)
    spec = PARAMETERS[name]
    if name in _CHOICES:
        return f'{name} in {{{", ".join(_CHOICES[name])}}}'
    if spec.limits is None:
        return f'{name}: a {spec.kind.replace("_", " ")}'
    low, high = spec.limits
    if name in _CONFIG_NAMES:
        return f'{low:g} < {name} <= {high:g}'
    return f'{low:g} <= {name} <= {high:g} {spec.unit}'.rstrip()


def _number(name: str, value) -> float:
    """
    Return a numeric parameter's value.

    An int or a float, never a bool or a string (``true`` or ``"45.3"`` in a parameters file is
    refused, not read as 1 or 45.3).
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f'{name}={value!r} is not a number (allowed {describe(name)})')
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f'{name}={value!r} is outside the allowed range {describe(name)}')
    return float(value)


def check_value(name: str, value) -> object:
    """
    Validate one parameter value.

    Returns it normalised (ints to float for doubles, lists to tuples).

    Raises
    ------
    ValueError
        ``"<name>=<value> is outside the allowed range <range>"`` or an unknown parameter.

    """
    if name not in PARAMETERS:
        raise ValueError(f'unknown parameter {name!r} (known: {", ".join(sorted(PARAMETERS))})')
    spec = PARAMETERS[name]
    if spec.kind in ('double', 'int'):
        number = _number(name, value)
        if name in PARAMETER_RANGES:
            return check_parameter(name, number)
        if spec.kind == 'int':
            if not number.is_integer():
                raise ValueError(f'{name}={value!r} is not an integer ({describe(name)})')
            number = int(number)
        if name in _CONFIG_NAMES:
            EstimatorConfig(**{name: number})   # its own range check and message
        elif not spec.limits[0] <= number <= spec.limits[1]:
            raise ValueError(f'{name}={value!r} is outside the allowed range {describe(name)}')
        return number
    if spec.kind == 'string':
        if not isinstance(value, str) or not value:
            raise ValueError(f'{name}={value!r} must be a non-empty string ({describe(name)})')
        if name in _CHOICES and value not in _CHOICES[name]:
            raise ValueError(f'{name}={value!r} is not allowed ({describe(name)})')
        if name.endswith('_topic'):
            _check_topic(name, value)
        return value
    if spec.kind == 'double_array':
        if isinstance(value, str) or not hasattr(value, '__len__') or len(value) != 3:
            raise ValueError(f'{name}={value!r} must be three numbers [east, north, up] '
                             f'{spec.unit}')
        vector = tuple(_number(name, v) for v in value)
        low, high = spec.limits
        if not all(low <= v <= high for v in vector):
            raise ValueError(f'{name}={value!r} is outside the allowed range {low:g} ... '
                             f'{high:g} {spec.unit} per component')
        return vector
    if isinstance(value, str) or not all(isinstance(v, str) for v in value):
        raise ValueError(f'{name}={value!r} must be a list of topic names')
    topics = tuple(v for v in value if v)
    for topic in topics:
        _check_topic(name, topic)
    return topics


_TOKEN = re.compile(r'[A-Za-z_][A-Za-z0-9_]*\Z')


def _check_topic(name: str, topic: str) -> None:
    """Check a ROS topic name: absolute (``/a/b``), relative (``a/b``) or private (``~/a``)."""
    body = topic[2:] if topic.startswith('~/') else topic[1:] if topic.startswith('/') else topic
    if not body or not all(_TOKEN.match(token) for token in body.split('/')):
        raise ValueError(f'{name}: {topic!r} is not a ROS topic name (absolute /a/b, relative '
                         f'a/b in the node\'s namespace, or private ~/a)')


def expand_topic_name(topic: str, namespace: str = '/', node_name: str = NODE_NAME) -> str:
    """
    Return the fully qualified name of ``topic`` for node ``node_name`` in ``namespace``.

    An absolute name as it is, a relative one in the namespace, ``~/x`` under the node's name
    (rcl's expansion, without remapping).
    """
    base = namespace.rstrip('/')
    if topic.startswith('/'):
        return topic
    if topic == '~' or topic.startswith('~/'):
        return f'{base}/{node_name}{topic[1:]}'
    return f'{base}/{topic}'


def _check_inputs_apart(checked: Mapping[str, object], riser_prefix: str) -> None:
    """Check that the airspeed topic is neither a riser-load topic nor in ``riser_load_topics``."""
    airspeed = checked['airspeed_topic']
    if airspeed.startswith(riser_prefix):
        raise ValueError(f'airspeed_topic: {airspeed} is a riser-load topic '
                         f'({RISER_LOAD_TYPE} under {riser_prefix}); the airspeed is a '
                         f'{AIRSPEED_TYPE} topic')
    if airspeed in checked.get('riser_load_topics', ()):
        raise ValueError(f'airspeed_topic: {airspeed} is also listed in riser_load_topics')


def resolve(values: Mapping[str, object],
            resolve_topic: Optional[Callable[[str], str]] = None) -> Settings:
    """
    Validate a mapping of parameter values (missing = default) into :class:`Settings`.

    Topic names are made fully qualified by ``resolve_topic`` (the node's
    ``resolve_topic_name``: its namespace and remappings); by default they are expanded
    against the root namespace (:func:`expand_topic_name`).

    Numeric parameters take ints or floats only (a recording's ``drop`` metadata, decimal
    strings, goes through :func:`metadata_values` first). ``air_density`` may be replaced by
    ``altitude`` (ISA density, :func:`model.isa_density`).

    Raises
    ------
    ValueError
        Naming the first missing, unknown or non-physical parameter and its allowed range.

    """
    given = {k: v for k, v in values.items() if v is not None}
    checked = {name: check_value(name, value) for name, value in given.items()}
    resolve_topic = resolve_topic or expand_topic_name
    checked['airspeed_topic'] = resolve_topic(checked.get('airspeed_topic', AIRSPEED_NAME))
    if 'riser_load_topics' in checked:
        checked['riser_load_topics'] = tuple(dict.fromkeys(
            resolve_topic(topic) for topic in checked['riser_load_topics']))
    checked['riser_load_prefix'] = resolve_topic(RISER_LOAD_NAMESPACE).rstrip('/') + '/'
    if checked.get('speed_source') == 'gnss':
        checked['airspeed_topic'] = resolve_topic(
            checked.get('gnss_velocity_topic', GNSS_VELOCITY_NAME))
    if checked.get('load_source') == 'imu':
        checked['riser_load_topics'] = (resolve_topic(checked.get('imu_topic', IMU_NAME)),)
    _check_inputs_apart(checked, checked['riser_load_prefix'])
    if 'air_density' not in checked and 'altitude' in checked:
        checked['air_density'] = float(isa_density(checked['altitude']))
    missing = [name for name in _DROP_NAMES if name not in checked]
    if missing:
        raise ValueError('missing parameter ' + '; '.join(
            f'{name} ({describe_range(name)}' + (' or altitude)' if name == 'air_density' else ')')
            for name in missing))
    drop = DropParameters(**{name: checked[name] for name in _DROP_NAMES})
    knobs = {name: checked[name] for name in _CONFIG_NAMES if name in checked}
    if 'forecast_rate' in checked:
        knobs['forecast_period'] = 1.0 / checked['forecast_rate']
    try:
        config = EstimatorConfig(**knobs)
    except ValueError as exc:
        raise ValueError(f'estimator configuration: {exc}') from None
    extra = {name: checked[name] for name in ('airspeed_topic', 'riser_load_topics',
                                              'input_reliability', 'input_queue_depth',
                                              'topic_poll_period', 'input_order_window',
                                              'airspeed_merge_delay', 'riser_load_prefix',
                                              'load_source', 'speed_source', 'imu_range',
                                              'payload_drag_area', 'wind_velocity',
                                              'gnss_latency', 'payload_body_mass',
                                              'riser_limit_load')
             if name in checked}
    if extra.get('payload_body_mass', 0.0) > drop.payload_mass:
        raise ValueError(f'payload_body_mass={extra["payload_body_mass"]!r} kg must not exceed '
                         f'payload_mass={drop.payload_mass!r} kg (it is part of it)')
    return Settings(drop=drop, config=config, **extra)


def parameter_table() -> List[str]:
    """
    Return the parameter table of ``docs/parameters.md``.

    (Markdown rows, header included), made from :data:`PARAMETERS`.
    """
    rows = ['| parameter | type | default | range | meaning |', '|---|---|---|---|---|']
    for name, spec in PARAMETERS.items():
        if spec.default is not None:
            default = f'`{spec.default}`'
        else:
            default = '(required)' if name in _DROP_NAMES and name != 'air_density' else ''
        limits = '' if spec.limits is None or name in _CHOICES else \
            f'{spec.limits[0]:g} … {spec.limits[1]:g} {spec.unit}'.rstrip()
        meaning = spec.description.replace('``', '`').replace('|', '\\|')
        rows.append(f'| `{name}` | {spec.kind} | {default} | {limits} | {meaning} |')
    return rows


def metadata_values(record: Mapping[str, str]) -> Dict[str, object]:
    """
    Return a recording's ``drop`` metadata record (names to decimal strings) as parameter values.

    Each decimal string as a float (anything else is left as it is, for :func:`resolve` to name).
    """
    values: Dict[str, object] = {}
    for name, text in record.items():
        try:
            values[name] = float(text)
        except (TypeError, ValueError):
            values[name] = text
    return values


def split_known(values: Mapping[str, object]) -> Tuple[Dict[str, object], List[str]]:
    """Return (the values of known parameters, the sorted names of unknown ones)."""
    known = {k: v for k, v in values.items() if k in PARAMETERS}
    return known, sorted(k for k in values if k not in PARAMETERS)


def merge(base: Mapping[str, object], explicit: Mapping[str, object]) -> Dict[str, object]:
    """
    Return ``base`` (e.g. a recording's ``drop`` metadata) overridden by ``explicit`` parameters.

    An explicit ``altitude`` without an explicit ``air_density`` replaces the base's density.
    """
    merged = {**base, **{k: v for k, v in explicit.items() if v is not None}}
    if 'altitude' in explicit and 'air_density' not in explicit:
        merged.pop('air_density', None)
    return merged


def read_params_document(path):
    """
    Return the YAML document of parameters file ``path``.

    (ValueError naming why it is unreadable).
    """
    import yaml
    try:
        return yaml.safe_load(Path(path).read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ValueError(f'cannot read parameters file {path}: {_read_error(exc)}') from None


def node_sections(document) -> List[Tuple[str, dict]]:
    """
    Return the node sections of a parameters file, in file order: (node name, ``ros__parameters``).

    A key holding ``ros__parameters`` is a node; any other mapping is a namespace whose keys
    are joined to the names inside it with ``/`` (``t1: {decel_drag: ...}`` is
    ``t1/decel_drag``), as rcl's YAML parser does.
    """
    found: List[Tuple[str, dict]] = []

    def walk(prefix, mapping):
        for key, section in mapping.items():
            name = f'{prefix}/{key}' if prefix else str(key)
            if isinstance(section, dict) and 'ros__parameters' in section:
                if isinstance(section['ros__parameters'], dict):
                    found.append((name, section['ros__parameters']))
            elif isinstance(section, dict):
                walk(name, section)
    if isinstance(document, dict):
        walk('', document)
    return found


def node_pattern(name: str) -> 're.Pattern':
    """
    Return the regular expression rclpy matches a node's fully qualified name against.

    For the node name ``name`` of a parameters file: a leading ``/`` added when missing, each
    ``/*`` one name token (``/**``: any number of them).
    """
    if not name.startswith('/'):
        name = '/' + name
    return re.compile(name.replace('/*', r'(/\w+)'))


def applies_to(name: str, fqn: str) -> bool:
    """Whether the parameters of file node name ``name`` apply to the node ``fqn``."""
    return node_pattern(name).fullmatch(fqn) is not None


def _flatten(values: Mapping, prefix: str = '') -> Dict[str, object]:
    """Nested parameter mappings as dotted names (``a: {b: 1}`` is ``a.b``)."""
    flat: Dict[str, object] = {}
    for key, value in values.items():
        if isinstance(value, dict):
            flat.update(_flatten(value, f'{prefix}{key}.'))
        else:
            flat[f'{prefix}{key}'] = value
    return flat


def load_params_file(path, node_name: str = NODE_NAME,
                     namespace: Optional[str] = None) -> Dict[str, object]:
    """
    Return the parameters a ROS 2 parameters YAML file gives node ``node_name`` in ``namespace``.

    Every node section that applies to the node's fully qualified name (:func:`applies_to`:
    ``/**``, ``/*``, ``decel_drag``, ``/t1/decel_drag``, nested namespace keys) contributes, in
    file order, a later one overriding an earlier one, as rclpy gives them to the node.
    ``namespace`` None: the root namespace when a section applies there, else the one
    namespace the file's non-wildcard ``.../<node_name>`` sections name.

    Raises
    ------
    ValueError
        When the file cannot be read, holds no parameters for the node, or (``namespace``
        None) names the node in several namespaces and none applies at the root.

    """
    document = read_params_document(path)
    if not isinstance(document, dict):
        raise ValueError(f'parameters file {path} is not a ROS 2 parameters mapping')
    sections = node_sections(document)
    if namespace is None:
        namespace = '/'
        if not any(applies_to(name, '/' + node_name) for name, _ in sections):
            spaces = sorted({'/' + name.lstrip('/').rpartition('/')[0] for name, _ in sections
                             if '*' not in name and name.rpartition('/')[2] == node_name})
            if len(spaces) > 1:
                raise ValueError(f'parameters file {path} has sections for {node_name} in '
                                 f'several namespaces ({", ".join(spaces)}): none applies at '
                                 f'the root namespace')
            if spaces:
                namespace = spaces[0]
    fqn = f'{namespace.rstrip("/")}/{node_name}'
    values: Dict[str, object] = {}
    for name, parameters in sections:
        if applies_to(name, fqn):
            values.update(_flatten(parameters))
    if not values:
        names = ', '.join(name for name, _ in sections) or 'none'
        raise ValueError(f'parameters file {path} has no "ros__parameters:" section for node '
                         f'{fqn} (its node sections: {names})')
    values.pop('use_sim_time', None)
    return values


def _read_error(exc: Exception) -> str:
    """One line saying why a parameters file could not be read (I/O, encoding or YAML)."""
    mark = getattr(exc, 'problem_mark', None)
    if getattr(exc, 'problem', None) and mark is not None:
        return f'invalid YAML at line {mark.line + 1}, column {mark.column + 1}: {exc.problem}'
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror
    return ' '.join(str(exc).split())


def check_params_file(path) -> None:
    """
    Check a ROS 2 parameters file before ROS reads it.

    Readable, valid YAML, a mapping of node names (or namespaces holding them) to
    ``ros__parameters`` mappings, any node's.

    Raises
    ------
    ValueError
        ``"cannot read parameters file <path>: <reason>"`` or ``"parameters file <path> ..."``.

    """
    document = read_params_document(path)
    if not isinstance(document, dict) or not document:
        raise ValueError(f'parameters file {path} is not a mapping of node names to '
                         f'"ros__parameters:" sections')

    def check(name, section):
        if isinstance(section, dict) and 'ros__parameters' in section:
            if not isinstance(section['ros__parameters'], dict):
                raise ValueError(f'parameters file {path}: "ros__parameters" of {name} is not a '
                                 f'mapping of parameter names to values')
        elif isinstance(section, dict) and section:   # a namespace: node sections inside
            for node, inner in section.items():
                check(f'{name}/{node}'.replace('//', '/'), inner)
        else:
            raise ValueError(f'parameters file {path}: {name} has no "ros__parameters:" section')
    for node, section in document.items():
        check(str(node), section)
