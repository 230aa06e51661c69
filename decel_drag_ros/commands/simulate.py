"""
``simulate_drop`` by preset name, YAML file or scenario, and ``decel-drag simulate``.

The simulator itself (the two-body drop, its sensors and faults, :class:`DropScenario`,
:class:`SensorModel`, :class:`FaultModel`, :class:`SimulatedDrop`, the constants) is
:mod:`decel_drag_ros.sim.simulator`; its names are re-exported here.
"""
import time
from dataclasses import replace
from pathlib import Path

from ..errors import CliError
from ..sim.presets import load_scenario
from ..sim.simulator import (  # noqa: F401  (re-exported: the simulator's names)
    DROP_ALTITUDE, DT, KNOT, LEVEL_FRAME, MAX_SUBSTEPS, RHO_SEA_LEVEL, SENSOR_SETTINGS_FIELDS,
    SETTINGS_FIELDS, T0_NS, TRUTH_AIRSPEED_TOPIC, TRUTH_DRAG_TOPIC, TRUTH_PERIOD_STEPS,
    TRUTH_RISER_TOPIC, DropParameters, DropScenario, FaultModel, SensorModel, SimulatedDrop,
    _line_stretch_time, inflation_end_state, line_stretch_speed, simulate_scenario)


def simulate_drop(scenario, seed: int = 0) -> SimulatedDrop:
    """
    Simulate one drop.

    Parameters
    ----------
    scenario : str, Path, DropScenario or DropParameters
        A preset name (:data:`decel_drag_ros.sim.presets.BAG_PRESETS`), a YAML file (see
        :func:`decel_drag_ros.sim.presets.load_scenario`), a scenario, or bare drop parameters
        (then the simulator's defaults fill in the rest).
    seed : int
        Seeds flutter, load shares and every sensor error; same seed, same recording.

    Returns
    -------
    SimulatedDrop
        With ``truth`` defined as (absolute stamps in s, SI units). ``c_init``, ``v_i``,
        ``beta`` and ``t_inflation_end`` are the drag law's own variables, the ones the
        simulated canopy's drag follows (with elastic risers the canopy's and the payload's
        speeds differ by the riser's stretch rate):

        * ``c_init`` = S C(t_f) / S, the canopy's drag area at the end of inflation over S
          (Eq. 18 at tau = fill time);
        * ``v_i`` = the true *canopy* airspeed at t_f: V_i of the law C = C_init (V/V_i)^(beta-2)
          (taken at the first integration step at or after t_f, where the law takes over; the
          same instant as t_f when the fill time is a whole number of 0.5 ms steps);
        * ``v_i_payload`` = the true payload airspeed at t_f (what an airspeed sensor on the
          payload sees, without its lag);
        * ``v_terminal`` = :func:`model.terminal_speed` (m, rho, S, C_D^steady), m total mass;
        * ``beta`` by Eq. 10 from these c_init, cd_steady, v_i (the canopy's), v_terminal;
        * ``delta_i`` = D |a(t_f)| / V_i^2 (Eq. 6, canopy V_i) with a the tangential
          deceleration just after inflation by Eq. 20: (m + rho v_chute) a = W cos(theta) -
          1/2 rho S C_init V_i^2, theta the flight-path angle from the vertical at t_f;
        * ``t_line_stretch`` (riser taut, inflation starts), ``t_inflation_end`` = t_line_stretch
          + fill time;
        * ``peak_riser_load``: maximum true total riser tension, N.

    """
    if isinstance(scenario, DropParameters):
        scenario = load_scenario(scenario)
    elif not isinstance(scenario, DropScenario):
        scenario = load_scenario(scenario)
    return simulate_scenario(scenario, seed)


# ----------------------------------------------------------------------------- CLI

def add_arguments(parser) -> None:
    """``decel-drag simulate`` arguments."""
    parser.add_argument('scenario', nargs='?', help='preset name or YAML file of drop parameters')
    parser.add_argument('-o', '--output',
                        help='output recording (.mcap); with --campaign a directory')
    parser.add_argument('--seed', type=int, default=0, help='random seed (default 0)')
    parser.add_argument('--campaign', type=int, metavar='N',
                        help='write N drops drawn at random across the variability of real test '
                             'drops (drop k depends only on --seed and k) as -o DIR/drop_NNN.mcap '
                             'with their truth and scenario in DIR/drop_NNN.json')
    parser.add_argument('--all-presets', action='store_true',
                        help='write every preset to --bags-dir and its parameters to --config-dir')
    parser.add_argument('--bags-dir', default='bags',
                        help='directory for --all-presets recordings')
    parser.add_argument('--config-dir', default='config',
                        help='directory for --all-presets params files')
    parser.add_argument('--list', action='store_true', help='list the presets and exit')
    field = parser.add_argument_group(
        'payload IMU and GNSS (one scenario; each option adds its stream to the recording)')
    field.add_argument('--imu-rate', type=float, metavar='HZ',
                       help='write /drop/imu (sensor_msgs/Imu, specific force in the payload\'s '
                            'body frame) at this rate (20-1000 Hz)')
    field.add_argument('--imu-range', type=float, metavar='M_S2',
                       help='IMU measuring range: components beyond it saturate (default 160)')
    field.add_argument('--gnss-rate', type=float, metavar='HZ',
                       help='write /drop/gnss/velocity (ENU ground velocity) at this rate '
                            '(1-20 Hz)')
    field.add_argument('--gnss-latency', type=float, metavar='S',
                       help='the GNSS velocity is stamped this late (default 0.1 s)')
    field.add_argument('--wind', metavar='E,N',
                       help='wind (east, north), m/s, in the GNSS ground velocity (default 0,0)')
    field.add_argument('--no-cells', action='store_true',
                       help='leave the riser load cells out (needs --imu-rate)')
    field.add_argument('--no-airspeed', action='store_true',
                       help='leave /drop/airspeed out (needs --gnss-rate)')


#: ``decel-drag simulate`` options that set a field of the scenario's SensorModel
_SENSOR_OPTIONS = {'imu_rate': 'imu_rate', 'imu_range': 'imu_range', 'gnss_rate': 'gnss_rate',
                   'gnss_latency': 'gnss_latency'}


def _wind(text: str):
    """``--wind E,N`` as (east, north) m/s."""
    try:
        east, north = (float(part) for part in text.split(','))
    except ValueError:
        raise CliError(f'--wind {text!r}: give E,N in m/s, e.g. --wind 4,0') from None
    return east, north


def with_sensor_options(scenario: DropScenario, args) -> DropScenario:
    """
    ``scenario`` with the sensor options of ``decel-drag simulate`` applied.

    (IMU and GNSS streams added, the cells or the airspeed left out).

    Raises
    ------
    CliError
        An unreadable ``--wind`` or a sensor model the options make invalid (named).

    """
    changes = {field: getattr(args, option) for option, field in _SENSOR_OPTIONS.items()
               if getattr(args, option) is not None}
    if args.wind is not None:
        changes['wind'] = _wind(args.wind)
    topics = list(scenario.sensors.topics)
    for stream, rate in (('imu', args.imu_rate), ('gnss', args.gnss_rate)):
        if rate is not None and stream not in topics:
            topics.append(stream)
    for stream, left_out, other, option in (('cells', args.no_cells, 'imu', '--imu-rate'),
                                            ('airspeed', args.no_airspeed, 'gnss', '--gnss-rate')):
        if left_out and other not in topics:
            raise CliError(f'--no-{stream} leaves the recording without a '
                           f'{"riser load" if stream == "cells" else "speed"}: add {option} HZ')
        if left_out and stream in topics:
            topics.remove(stream)
    changes['topics'] = tuple(topics)
    try:
        return replace(scenario, sensors=replace(scenario.sensors, **changes))
    except ValueError as exc:
        raise CliError(str(exc)) from None


def _sensor_options_given(args) -> bool:
    return any(getattr(args, option) is not None for option in (*_SENSOR_OPTIONS, 'wind')) \
        or args.no_cells or args.no_airspeed


def _summary(sim: SimulatedDrop, path) -> str:
    t = sim.truth
    return (f'{path}: c_init={t["c_init"]:.4g} beta={t["beta"]:.4g} v_i={t["v_i"]:.4g} m/s '
            f'v_terminal={t["v_terminal"]:.4g} m/s delta_i={t["delta_i"]:.3g} '
            f'peak_riser_load={t["peak_riser_load"]:.4g} N, {len(sim.messages)} messages')


def run(args) -> int:
    """Run ``decel-drag simulate``."""
    from ..sim.presets import BAG_PRESETS, EXTRA_PRESETS, write_params_file
    if args.list:
        for name, preset in BAG_PRESETS.items():
            print(f'{name}: {preset.drop}')
        for name, preset in EXTRA_PRESETS.items():
            print(f'{name} (not in bags/): {preset.drop}')
        return 0
    if (args.all_presets or args.campaign is not None) and _sensor_options_given(args):
        raise CliError('the IMU and GNSS options apply to one scenario, not to --all-presets or '
                       '--campaign')
    if args.campaign is not None:
        from .campaign import write_campaign
        if args.campaign < 1 or not args.output or args.scenario or args.all_presets:
            raise CliError('--campaign N takes N >= 1, -o DIR and --seed S, no scenario')
        start = time.monotonic()
        try:
            write_campaign(args.campaign, args.seed, args.output)
        except (RuntimeError, OSError) as exc:
            raise CliError(str(exc)) from None
        elapsed = time.monotonic() - start
        print(f'{args.campaign} drops of campaign seed {args.seed} in {args.output} '
              f'({args.campaign / elapsed:.3g} drops/s)')
        return 0
    try:
        if args.all_presets:
            bags, config = Path(args.bags_dir), Path(args.config_dir)
            bags.mkdir(parents=True, exist_ok=True)
            config.mkdir(parents=True, exist_ok=True)
            for name in BAG_PRESETS:
                sim = simulate_drop(name, seed=args.seed)
                path = sim.write(bags / f'{name}.mcap')
                write_params_file(sim.drop, config / f'{name}.yaml', sim.field_parameters())
                print(_summary(sim, path))
            return 0
        if not args.scenario or not args.output:
            raise CliError('give a preset or YAML file and -o FILE.mcap (or --all-presets)')
        scenario = with_sensor_options(load_scenario(args.scenario), args)
        sim = simulate_drop(scenario, seed=args.seed)
        print(_summary(sim, sim.write(args.output)))
    except (ValueError, OSError) as exc:
        raise CliError(str(exc)) from None
    return 0
