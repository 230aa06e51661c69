"""
The paper's four test drops, a beta = 2 control, a fault-injection drop and field-input drops.

The field-input drops carry a payload IMU and a GNSS velocity. Scenarios also load from YAML.

Paper inputs (section "Experimental Conditions", SI from the paper's ft / lb):

=================  ========  ==========================  =======  ==========  ====================
preset             D         S (reference area)          payload  V_T         Table 3
=================  ========  ==========================  =======  ==========  ====================
half_scale_cross   10.7 ft   cross of two 4.2 x 10.7 ft  128 lb   32 ft/s     3.25 1.43 5.29 0.64
half_scale_c9      15.0 ft   pi D^2 / 4                  100 lb   22 ft/s     3.12 1.33 5.98 2.31
full_scale_cross   24.0 ft   cross of two 9.2 x 24.0 ft  100 lb   17.8 ft/s   1.06 1.63 2.12 1.24
full_scale_navy    28.0 ft   pi D^2 / 4                  120 lb   16.6 ft/s   ~1.00 1.41 2.13 3.17
=================  ========  ==========================  =======  ==========  ====================

The paper gives the cross chutes' terminal speeds and payloads as "17.8 and 32 ft/s ... 100 and
128 lb" without saying which is which: the full-scale cross (33.2 m^2) carrying 128 lb at 32 ft/s
would need C_D^steady = 0.37, the half-scale (6.7 m^2) carrying 100 lb at 17.8 ft/s would need
3.6; the physical assignment is full-scale 100 lb at 17.8 ft/s (C_D 0.77), half-scale 128 lb at
32 ft/s (C_D 1.46). C_D^steady = 2 m g / (rho S V_T^2) for each, so V_T is the paper's. The Navy
row gives two values of V_i/V_f and beta; the presets reproduce the second (1.41, 2.13).

Calibration: C_init is Table 3's ratio times C_D^steady; the fill time is set so the simulated
V_i / V_T matches Table 3 and v_chute so delta(t_i) does (:func:`calibrate`), where physical:
v_chute is bounded by the inflated canopy's enclosed volume, taken as a hemisphere of
0.67 D (:func:`enclosed_volume`). Two rows are out of reach (see the README, "Recordings").
"""
import math
from dataclasses import replace
from pathlib import Path
from typing import Dict

import yaml

from ..physics import model
from ..drop import STANDARD_GRAVITY, DropParameters
from .simulator import (DROP_ALTITUDE, KNOT, RHO_SEA_LEVEL, DropScenario, FaultModel,
                        SensorModel, inflation_end_state)

FOOT = 0.3048
POUND = 0.45359237
#: ISA density at the paper's drop altitude (1100 ft MSL)
AIR_DENSITY = float(model.isa_density(DROP_ALTITUDE))

#: scenario fields a YAML file may set besides the drop parameters
SCENARIO_FIELDS = ('c_init', 'fill_time', 'b0', 'canopy_mass', 'release_kias', 'deployment_time',
                   'riser_length', 'riser_frequency', 'riser_damping', 'flutter_amplitude',
                   'added_mass_ramp', 'settle_time', 'min_after_inflation')
#: sensor fields (``simulate.SensorModel``) a YAML file may set; ``cells`` is a count (cells
#: r0, r1, ... with equal shares) or a list of names
SENSOR_FIELDS = ('cell_rate', 'share_variation', 'cell_noise_fraction', 'cell_noise_floor',
                 'cell_gain_sigma', 'cell_offset_sigma', 'airspeed_rate', 'airspeed_lag',
                 'airspeed_noise', 'imu_rate', 'imu_range', 'imu_noise', 'imu_bias_sigma',
                 'imu_swing', 'imu_lever', 'gnss_rate', 'gnss_latency', 'gnss_noise',
                 'track_heading')


def cross_area(width: float, length: float) -> float:
    """Cloth area of a cruciform canopy of two ``width`` x ``length`` panels in a cross, m^2."""
    return 2.0 * width * length - width * width


def disk_area(diameter: float) -> float:
    """Nominal area pi D^2 / 4 of a flat circular canopy, m^2."""
    return math.pi * diameter * diameter / 4.0


def enclosed_volume(diameter: float) -> float:
    """Rough upper bound of v_chute: a hemisphere of the inflated diameter 0.67 D, m^3."""
    radius = 0.335 * diameter
    return 2.0 / 3.0 * math.pi * radius ** 3


def cd_for_terminal_speed(mass: float, area: float, v_terminal: float,
                          air_density: float = AIR_DENSITY) -> float:
    """C_D^steady giving terminal speed ``v_terminal`` (Eq. 4, a = 0): 2 m g / (rho S V_T^2)."""
    return 2.0 * mass * STANDARD_GRAVITY / (air_density * area * v_terminal ** 2)


def _paper_drop(diameter_ft, area, payload_lb, v_terminal_fts, chute_air_volume) -> DropParameters:
    mass = payload_lb * POUND
    return DropParameters(payload_mass=mass, canopy_area=area, canopy_diameter=diameter_ft * FOOT,
                          chute_air_volume=chute_air_volume,
                          cd_steady=cd_for_terminal_speed(mass, area, v_terminal_fts * FOOT),
                          air_density=AIR_DENSITY)


def _table3(c_ratio, speed_ratio, beta, delta):
    return {'c_init_ratio': c_ratio, 'speed_ratio': speed_ratio, 'beta': beta, 'delta_i': delta}


#: the faults of ``fault_injection``: the full-scale cross drop, same seed, with a cell
#: stuck from t_f + 1 s, a 100 ms loss of every cell during inflation, a 1 s airspeed gap after
#: t_f, six cell and three airspeed single-sample spikes, and the airspeed clock jumping back
#: 0.8 s at t_f + 2.5 s
FAULTS = FaultModel(dead_cell='r2', dead_cell_at=1.0, cell_gap=(-0.6, 0.1),
                    airspeed_gap=(0.5, 1.0), cell_spikes=6, airspeed_spikes=3,
                    airspeed_clock_jump=(2.5, -0.8))


def _presets():
    specs = [
        # name, D ft, S m^2, payload lb, V_T ft/s, v_chute m^3, C_init/C_D, fill s, b0, canopy kg,
        # KIAS, deployment s, riser m, Table 3 row
        ('half_scale_cross', 10.7, cross_area(4.2 * FOOT, 10.7 * FOOT), 128, 32.0, 2.73, 3.25,
         1.08102, 0.25, 0.8, 105.0, 0.35, 4.7, _table3(3.25, 1.43, 5.29, 0.64)),
        ('half_scale_c9', 15.0, disk_area(15.0 * FOOT), 100, 22.0, 7.52, 3.12,
         0.915205, 0.4, 0.6, 100.0, 0.40, 4.9, _table3(3.12, 1.33, 5.98, 2.31)),
        ('full_scale_cross', 24.0, cross_area(9.2 * FOOT, 24.0 * FOOT), 100, 17.8, 21.8, 1.06,
         1.80504, 0.8, 0.8, 95.0, 0.50, 7.0, _table3(1.06, 1.63, 2.12, 1.24)),
        ('full_scale_navy', 28.0, disk_area(28.0 * FOOT), 120, 16.6, 0.0, 1.046,
         2.39777, 1.2, 1.0, 100.0, 0.55, 8.2, _table3(1.00, 1.41, 2.13, 3.17)),
        ('control_beta2', 15.0, disk_area(15.0 * FOOT), 100, 22.0, 4.8, 1.0,
         2.99473, 0.4, 0.6, 110.0, 0.45, 4.9, {}),
    ]
    out = {}
    for (name, d_ft, area, lb, vt, v_chute, ratio, fill, b0, m_c, kias, deploy, riser,
         row) in specs:
        drop = _paper_drop(d_ft, area, lb, vt, v_chute)
        out[name] = DropScenario(name=name, drop=drop, c_init=ratio * drop.cd_steady,
                                 fill_time=fill, b0=b0, canopy_mass=m_c, release_kias=kias,
                                 deployment_time=deploy, riser_length=riser, paper=row)
    return out


#: preset name -> DropScenario: the paper's four drops and the beta = 2 control
PRESETS = _presets()
#: fault-injection drops: kept apart so that code iterating the clean drops skips them
FAULT_PRESETS = {'fault_injection': replace(PRESETS['full_scale_cross'], name='fault_injection',
                                            faults=FAULTS)}
#: the drops with load cells and an airspeed sensor that ``make bags`` writes
ALL_PRESETS = {**PRESETS, **FAULT_PRESETS}


def _field_drop(name: str, sensors: SensorModel) -> DropScenario:
    """
    Return the field-log-class drop with ``sensors``.

    A 100 kg dummy released at 40 m/s under a 6.5 m round canopy (V_T 5.5 m/s), a 25 Hz riser.
    """
    mass, diameter, v_t = 100.0, 6.5, 5.5
    area = disk_area(diameter)
    drop = DropParameters(payload_mass=mass, canopy_area=area, canopy_diameter=diameter,
                          chute_air_volume=0.5 * enclosed_volume(diameter),
                          cd_steady=cd_for_terminal_speed(mass, area, v_t),
                          air_density=AIR_DENSITY)
    release_kias = 40.0 / KNOT / math.sqrt(RHO_SEA_LEVEL / AIR_DENSITY)
    return DropScenario(name=name, drop=drop, c_init=1.6 * drop.cd_steady,
                        fill_time=8.0 * diameter / 38.0, b0=0.03 * area, canopy_mass=3.0,
                        release_kias=release_kias, deployment_time=0.6, riser_length=5.0,
                        riser_frequency=25.0, riser_damping=0.3, added_mass_ramp=0.02,
                        sensors=sensors)


def _field_log_presets():
    """
    Field-log-class drops.

    * ``field_log_20hz`` (:func:`_field_drop`): a reserve-parachute drop test of the EN 12491
      kind logged as one riser load channel at 20 Hz (a payload accelerometer converted to
      load) and a GNSS speed at 5 Hz lagging 0.2 s;
    * ``imu_gnss_20hz`` (:func:`_field_drop`): no cells and no airspeed sensor; a low-rate field
      logger's payload IMU at 20 Hz (16 g range) and GNSS velocity at 2 Hz stamped 0.2 s late,
      in a 4 m/s wind (2.4 m/s east, 3.2 m/s south) across a track heading 060.

    ``imu_gnss_200hz`` is the ``full_scale_cross`` drop with the instrumentation of a cargo
    drop: a payload IMU at 200 Hz and a GNSS velocity at 5 Hz stamped 0.1 s late, same wind.
    """
    log_sensors = SensorModel(cells=('r0',), cell_shares=(1.0,), cell_rate=20.0,
                              share_variation=0.0, cell_noise_fraction=0.01,
                              cell_noise_floor=5.0, cell_offset_sigma=5.0, cell_quantum=1.0,
                              airspeed_rate=5.0, airspeed_lag=0.2, airspeed_noise=0.2,
                              airspeed_quantum=0.01, airspeed_jitter=5e-3)
    field = {'topics': ('imu', 'gnss'), 'imu_range': 16.0 * STANDARD_GRAVITY,
             'imu_noise': 0.08, 'gnss_noise': 0.05, 'wind': (2.4, -3.2), 'track_heading': 60.0}
    scenarios = [
        _field_drop('field_log_20hz', log_sensors),
        replace(PRESETS['full_scale_cross'], name='imu_gnss_200hz', paper={},
                sensors=SensorModel(imu_rate=200.0, gnss_rate=5.0, gnss_latency=0.1, **field)),
        _field_drop('imu_gnss_20hz', SensorModel(imu_rate=20.0, gnss_rate=2.0,
                                                 gnss_latency=0.2, **field)),
    ]
    return {scenario.name: scenario for scenario in scenarios}


_FIELD_PRESETS = _field_log_presets()
#: the IMU + GNSS drops (no cells, no airspeed sensor) that ``make bags`` writes
FIELD_BAG_PRESETS = {name: _FIELD_PRESETS[name] for name in ('imu_gnss_200hz',)}
#: every preset ``make bags`` writes to ``bags/`` and ``config/``
BAG_PRESETS = {**ALL_PRESETS, **FIELD_BAG_PRESETS}
#: presets kept out of ``bags/`` (``decel-drag simulate NAME -o FILE.mcap`` writes them)
EXTRA_PRESETS = {name: s for name, s in _FIELD_PRESETS.items() if name not in FIELD_BAG_PRESETS}


def load_scenario(spec):
    """
    Return a :class:`~decel_drag_ros.commands.simulate.DropScenario`.

    It comes from a preset, a YAML file or drop parameters.

    The YAML file is either a ROS 2 params file (``/**: {ros__parameters: {...}}``, as in
    ``config/``) or a flat mapping, holding the six drop parameters and optionally any of
    :data:`SCENARIO_FIELDS`, :data:`SENSOR_FIELDS`, ``cells``, ``topics`` (a list of
    ``simulator.SENSOR_STREAMS``), ``wind`` ([east, north], m/s) and ``name``. Missing scenario
    fields get defaults: C_init = 2 C_D^steady, fill time t_fill = 8 D / V_release (a solid
    canopy's fill constant), b0 = 3 % of S, canopy mass 3 % of m; missing sensor fields those of
    :class:`~decel_drag_ros.commands.simulate.SensorModel`. Presets are :data:`BAG_PRESETS` and
    :data:`EXTRA_PRESETS`.

    Raises
    ------
    ValueError
        Unknown preset, unreadable file, a missing or non-physical value (named).

    """
    if isinstance(spec, DropParameters):
        return _with_defaults('custom', spec, {})
    named = {**BAG_PRESETS, **EXTRA_PRESETS}
    if isinstance(spec, str) and spec in named:
        return named[spec]
    path = Path(spec)
    if not path.is_file():
        names = ', '.join(named)
        raise ValueError(f'{spec!r} is neither a preset ({names}) nor a YAML file')
    try:
        data = yaml.safe_load(path.read_text(encoding='utf-8'))
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f'cannot read {path}: {exc}') from None
    if isinstance(data, dict) and len(data) == 1:
        (inner,) = data.values()
        if isinstance(inner, dict) and isinstance(inner.get('ros__parameters'), dict):
            data = inner['ros__parameters']
    if not isinstance(data, dict):
        raise ValueError(f'{path}: expected a mapping of drop parameters')
    drop = DropParameters.from_mapping(data)

    def numbers(fields):
        out = {}
        for key in fields:
            if key in data:
                try:
                    out[key] = float(data[key])
                except (TypeError, ValueError):
                    raise ValueError(f'{path}: {key}={data[key]!r} is not a number') from None
        return out

    extra, sensors = numbers(SCENARIO_FIELDS), numbers(SENSOR_FIELDS)
    if 'cells' in data:
        cells = data['cells']
        if isinstance(cells, int) and not isinstance(cells, bool):
            cells = [f'r{j}' for j in range(cells)]
        if not isinstance(cells, (list, tuple)) or not all(isinstance(c, str) for c in cells):
            raise ValueError(f'{path}: cells={data["cells"]!r} must be a count or a list of names')
        sensors['cells'] = tuple(cells)
        sensors['cell_shares'] = (1.0,) * len(cells)
    for key in ('topics', 'wind'):
        if key in data:
            if not isinstance(data[key], (list, tuple)):
                raise ValueError(f'{path}: {key}={data[key]!r} must be a list')
            sensors[key] = tuple(data[key])
    try:
        return _with_defaults(str(data.get('name', path.stem)), drop, extra,
                              SensorModel(**sensors) if sensors else None)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'{path}: {exc}') from None


def _with_defaults(name: str, drop: DropParameters, extra: Dict[str, float], sensors=None):
    kias = extra.get('release_kias', 100.0)
    v_release = kias * KNOT * math.sqrt(RHO_SEA_LEVEL / drop.air_density)
    values = {'c_init': 2.0 * drop.cd_steady, 'fill_time': 8.0 * drop.canopy_diameter / v_release,
              'b0': 0.03 * drop.canopy_area, 'canopy_mass': 0.03 * drop.payload_mass}
    values.update(extra)
    if sensors is not None:
        values['sensors'] = sensors
    return DropScenario(name=name, drop=drop, **values)


def _yaml_value(value) -> str:
    """
    Return a parameter value as YAML text.

    A list of numbers in brackets, anything else as is.
    """
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(repr(float(v)) for v in value) + ']'
    return repr(float(value)) if isinstance(value, float) else str(value)


def write_params_file(drop: DropParameters, path, inputs=None) -> Path:
    """
    Write ``drop`` as a ROS 2 params file for the ``decel_drag`` node (deterministic text).

    Keyed ``/**``, so the parameters apply to the node in any namespace (``-r __ns:=/t1``).
    ``inputs`` (a mapping, e.g. ``SimulatedDrop.field_parameters()``) adds the input
    parameters after the drop's: ``load_source: imu``, ``wind_velocity: [2.4, -3.2, 0.0]``.
    """
    lines = ['# decel_drag node parameters (generated by `decel-drag simulate --all-presets`)',
             '/**:', '  ros__parameters:']
    lines += [f'    {key}: {value}' for key, value in drop.to_metadata().items()]
    lines += [f'    {key}: {_yaml_value(value)}' for key, value in (inputs or {}).items()]
    path = Path(path)
    path.write_text('\n'.join(lines) + '\n', encoding='utf-8')
    return path


def calibrate(scenario, speed_ratio: float, delta_i=None, seed: int = 0):
    """
    Fill time (and v_chute) reproducing a Table 3 row's V_i/V_T (and delta(t_i)).

    The fill time is found by bisection on the simulated inflation (V_i decreases with it);
    v_chute then follows in closed form from delta_i = D (1/2 rho S C_init V_i^2 - W cos theta)
    / ((m + rho v_chute) V_i^2) and is clipped to [0, :func:`enclosed_volume`].

    Returns
    -------
    DropScenario
        ``scenario`` with the calibrated ``fill_time`` (and ``chute_air_volume``).

    """
    d = scenario.drop
    v_t = model.terminal_speed(d.payload_mass, d.air_density, d.canopy_area, d.cd_steady)

    def ratio(fill):
        try:
            return inflation_end_state(replace(scenario, fill_time=fill), seed)[0] / v_t
        except ValueError:  # terminal speed reached during inflation: fill time too long
            return 0.0

    lo, hi = 0.05, 5.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if ratio(mid) > speed_ratio:
            lo = mid
        else:
            hi = mid
    s = replace(scenario, fill_time=0.5 * (lo + hi))
    if delta_i is not None:
        v_i, cos_theta = inflation_end_state(s, seed)
        drag = 0.5 * d.air_density * d.canopy_area * s.c_init * v_i ** 2
        mass = d.canopy_diameter * (drag - d.weight * cos_theta) / (delta_i * v_i ** 2)
        volume = (mass - d.payload_mass) / d.air_density
        volume = min(max(volume, 0.0), enclosed_volume(d.canopy_diameter))
        s = replace(s, drop=replace(d, chute_air_volume=volume))
    return s
