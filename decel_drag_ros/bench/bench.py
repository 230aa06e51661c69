"""
``decel-drag bench``: the node and the replay measured against rclpy and mcap in the same run.

Absolute times on a shared machine are noisy, so every figure is a ratio against the limit
measured on the same machine in the same run:

1. ``replay_msgs_per_s`` / ``mcap_raw_msgs_per_s`` = ``replay_vs_raw``: offline replay of a drop
   recording (read, decode, estimate, forecast; outputs discarded) versus a bare
   ``mcap.reader.make_reader(...).iter_messages()`` over the same file; both are the file's
   message count divided by the best-of-N time. Target >= 0.5.
2. ``node_max_lossless_hz`` / ``rclpy_raw_max_hz`` = ``node_vs_rclpy``: highest total input rate
   (4 riser cells + airspeed, the recording's own mix and timing, looped) taken for
   ``--trial-seconds`` without loss or growing backlog, by the node and by a bare rclpy
   ``raw=True`` counting subscriber, both fed by the same publisher process
   (:mod:`bench_live`). Targets: ratio >= 0.8 and >= 4000 msg/s.
3. ``latency_p50_ms`` / ``latency_p99_ms``: airspeed publication to the node's
   ``/decel_drag/drag`` of the same stamp, with the recording's 2 kHz riser stream running.
   Target p99 <= 5 ms.
4. ``forecast_us`` / ``solve_ivp_us``, ``forecast_max_rel_error``: one 3 s forecast (Eqs. 19-20)
   from the replay's first post-inflation state, project integrator versus scipy solve_ivp
   (rtol 1e-9). Target >= 20x faster at <= 1e-4.
5. ``replay_scaling`` ([{factor, seconds}]) and ``replay_scaling_exponent``: replay time of
   recordings 1x, 10x, 100x the drop's length (looped, stamps shifted forward), log-log slope,
   target <= 1.1; ``rss_growth_mb``: the node's VmRSS growth over a ``--steady-seconds`` run at
   the recording's rate (the latency run), after ``--rss-warmup`` s, target <= 5 MB (MiB).

``--json`` prints only the JSON object on stdout; progress goes to stderr. ``--quick`` shrinks
every size and duration for a smoke test (seconds, not minutes).
"""
import json
import math
import os
import sys
import tempfile
from pathlib import Path

from ..errors import CliError

#: the JSON keys, in order
KEYS = ('replay_msgs_per_s', 'mcap_raw_msgs_per_s', 'replay_vs_raw',
        'node_max_lossless_hz', 'rclpy_raw_max_hz', 'node_vs_rclpy',
        'latency_p50_ms', 'latency_p99_ms',
        'forecast_us', 'solve_ivp_us', 'forecast_max_rel_error',
        'replay_scaling', 'replay_scaling_exponent', 'rss_growth_mb')
#: the recording benchmarked unless --bag says otherwise
DEFAULT_BAG = 'bags/half_scale_cross.mcap'
#: length of the benchmarked forecast (measurement 4 above), s
FORECAST_HORIZON = 3.0
#: (option, type, full value, --quick value, help)
SIZES = (
    ('trial_seconds', float, 5.0, 1.0, 'length of each fixed-rate trial, s'),
    ('rate_start', float, 4000.0, 1000.0, 'first rate of the lossless search, msg/s'),
    ('rate_cap', float, 64000.0, 1000.0, 'highest rate tried, msg/s'),
    ('bisections', int, 3, 0, 'bisection steps after the doubling'),
    ('steady_seconds', float, 120.0, 4.0, 'latency / memory run at the recording rate, s'),
    ('rss_warmup', float, 10.0, 1.0, 'the RSS baseline is taken this long into that run, s'),
    ('scaling', str, '1,10,100', '1,2,4', 'comma-separated replay length factors'),
    ('repeat', int, 3, 1, 'best-of-N repeats of the offline timings'),
)


def add_arguments(parser) -> None:
    """Options of ``decel-drag bench``."""
    parser.add_argument('--json', action='store_true', help='print only the JSON object on stdout')
    parser.add_argument('--bag', default=DEFAULT_BAG,
                        help=f'drop recording to benchmark (default {DEFAULT_BAG})')
    parser.add_argument('--quick', action='store_true',
                        help='tiny sizes and durations (smoke test); explicit options still win')
    for name, kind, full, quick, text in SIZES:
        parser.add_argument('--' + name.replace('_', '-'), type=kind,
                            help=f'{text} (default {full}, --quick {quick})')


def _sizes(args) -> dict:
    """Return the effective sizes: explicit options, else the --quick or the full defaults."""
    sizes = {}
    for name, _, full, quick, _ in SIZES:
        value = getattr(args, name)
        sizes[name] = value if value is not None else (quick if args.quick else full)
    try:
        sizes['scaling'] = sorted({int(f) for f in str(sizes['scaling']).split(',') if f.strip()})
    except ValueError:
        raise CliError(f'--scaling {sizes["scaling"]!r}: expected comma-separated integers '
                       f'such as 1,10,100') from None
    if len(sizes['scaling']) < 2 or sizes['scaling'][0] < 1:
        raise CliError(
            f'--scaling needs at least two distinct factors >= 1, got {sizes["scaling"]}')
    for name in ('trial_seconds', 'rate_start', 'rate_cap', 'steady_seconds'):
        if not (sizes[name] > 0 and math.isfinite(sizes[name])):
            raise CliError(f'--{name.replace("_", "-")} must be positive, got {sizes[name]}')
    if sizes['rate_cap'] < sizes['rate_start']:
        raise CliError(
            f'--rate-cap {sizes["rate_cap"]:g} is below --rate-start {sizes["rate_start"]:g}')
    if not 0 <= sizes['rss_warmup'] < sizes['steady_seconds']:
        raise CliError(
            f'--rss-warmup must be in [0, --steady-seconds), got {sizes["rss_warmup"]:g}')
    if sizes['bisections'] < 0 or sizes['repeat'] < 1:
        raise CliError('--bisections must be >= 0 and --repeat >= 1')
    return sizes


def machine() -> str:
    """Return this machine as ``<n> cores, <CPU model>`` (os.cpu_count, /proc/cpuinfo)."""
    model = 'unknown CPU'
    try:
        with open('/proc/cpuinfo') as f:
            for line in f:
                if line.startswith('model name'):
                    model = line.split(':', 1)[1].strip()
                    break
    except OSError:
        pass
    return f'{os.cpu_count()} cores, {model}'


def _ratio(numerator, denominator):
    return numerator / denominator if numerator is not None and denominator else None


def _percentile(values, q):
    import numpy as np
    return float(np.percentile(values, q)) if values else None


def offline(bag: Path, sizes: dict, progress) -> dict:
    """Items 1, 4 and 5 (scaling): replay and mcap rates, forecast timing, replay scaling."""
    from ..recording.bag import Recording
    from .bench_offline import (best_seconds, forecast_seconds, looped_recording,
                                raw_mcap_messages, replay_messages, scaling_exponent)
    from .bench_publisher import load_input_stream
    from ..commands.replay import replay_recording
    repeat = sizes['repeat']
    result = {}
    messages = raw_mcap_messages(bag)      # both also warm up (imports, caches) before timing
    replayed = replay_recording(bag)
    progress(f'replay vs bare mcap over {bag} ({messages} messages), best of {repeat}')
    raw_s, replay_s = best_seconds([lambda: raw_mcap_messages(bag), lambda: replay_messages(bag)],
                                   repeat)
    result['replay_msgs_per_s'] = messages / replay_s
    result['mcap_raw_msgs_per_s'] = messages / raw_s

    first, estimate = replayed.first_forecast, replayed.estimate
    if first is None or estimate.c_init is None or estimate.beta is None or estimate.v_i is None:
        raise CliError(f'{bag}: the replay produced no post-inflation forecast to time '
                       f'(phase {estimate.phase}); benchmark a drop recording')
    t0, v0, theta0 = (float(first.points[0, i]) for i in (0, 1, 4))
    progress(f'forecast {FORECAST_HORIZON:g} s from t={t0:.3f} s (V={v0:.2f} m/s, '
             f'C_init={estimate.c_init:.3f}, beta={estimate.beta:.2f}) vs solve_ivp')
    fast_s, reference_s, error = forecast_seconds(
        replayed.drop, estimate.c_init, estimate.v_i, estimate.beta, t0, v0, theta0,
        FORECAST_HORIZON, repeat=100 * repeat)
    result['forecast_us'] = fast_s * 1e6
    result['solve_ivp_us'] = reference_s * 1e6
    result['forecast_max_rel_error'] = error

    stream = load_input_stream(bag)
    drop = Recording(bag).metadata.get('drop', {})
    scaling = []
    with tempfile.TemporaryDirectory(prefix='decel-drag-bench-') as tmp:
        for factor in sizes['scaling']:
            path = Path(tmp) / f'looped_{factor}x.mcap'
            count = looped_recording(stream, factor, path, drop)
            seconds, = best_seconds([lambda: replay_messages(path)],
                                    max(1, round(repeat / factor)))
            progress(f'replay of {factor}x the drop ({count} messages): {seconds:.3f} s')
            scaling.append({'factor': factor, 'seconds': seconds})
            path.unlink()
    result['replay_scaling'] = scaling
    result['replay_scaling_exponent'] = scaling_exponent([s['factor'] for s in scaling],
                                                         [s['seconds'] for s in scaling])
    return result


def live(bag: Path, sizes: dict, domain_id: int, progress) -> dict:
    """Items 2, 3 and 5 (memory): lossless rates, latency, RSS growth, over loopback DDS."""
    from .bench_live import LiveBench
    from ..ros.parameters import PARAMETERS
    bench = LiveBench(bag, domain_id, PARAMETERS['input_queue_depth'].default, progress)
    result = {}
    try:
        search = dict(duration=sizes['trial_seconds'], start=sizes['rate_start'],
                      cap=sizes['rate_cap'], bisections=sizes['bisections'])
        progress(f'lossless input rate, {sizes["trial_seconds"]:g} s trials '
                 f'(ROS_DOMAIN_ID {domain_id})')
        result['rclpy_raw_max_hz'] = bench.max_lossless_rate(bench.raw_trial, label='rclpy raw',
                                                             **search)
        result['node_max_lossless_hz'] = bench.max_lossless_rate(bench.node_trial, label='node',
                                                                 **search)
        progress(f'latency and memory: node at the recording rate '
                 f'({bench.stream.natural_rate:.0f} msg/s) for {sizes["steady_seconds"]:g} s')
        steady = bench.steady_run(sizes['steady_seconds'], sizes['rss_warmup'])
    finally:
        bench.close()
    latencies = steady['latencies_ms']
    progress(f'  {len(latencies)} of {steady["airspeed_published"]} airspeed messages got a drag '
             f'output; RSS {steady["rss_start_mb"]:.1f} -> {steady["rss_end_mb"]:.1f} MiB')
    result['latency_p50_ms'] = _percentile(latencies, 50)
    result['latency_p99_ms'] = _percentile(latencies, 99)
    result['rss_growth_mb'] = steady['rss_end_mb'] - steady['rss_start_mb']
    result['_steady'] = steady   # for the table; not a key of the JSON
    return result


def measure(bag: Path, sizes: dict, domain_id: int, progress):
    """
    Every measurement.

    Returns
    -------
    (dict, dict)
        The ``--json`` object (exactly :data:`KEYS`, in order; numbers, the scaling list, or None
        where nothing could be measured) and the steady run's details the table prints.

    """
    values = offline(bag, sizes, progress)
    values.update(live(bag, sizes, domain_id, progress))
    values['replay_vs_raw'] = _ratio(values['replay_msgs_per_s'], values['mcap_raw_msgs_per_s'])
    values['node_vs_rclpy'] = _ratio(values['node_max_lossless_hz'], values['rclpy_raw_max_hz'])
    steady = values.pop('_steady')
    return {key: values[key] for key in KEYS}, steady


def _verdict(ok) -> str:
    return 'n/a' if ok is None else ('met' if ok else 'MISSED')


def _fmt(value, spec='.3g') -> str:
    return 'null' if value is None else format(value, spec)


def format_table(result: dict, steady: dict, bag, sizes: dict) -> str:
    """
    Return the printed table.

    Each figure, its limit, the ratio, the target and whether it is met.
    """
    r = result
    scaling = ' / '.join(f'{s["seconds"]:.3g}' for s in r['replay_scaling'])
    factors = '/'.join(f'{s["factor"]}x' for s in r['replay_scaling'])
    speedup = _ratio(r['solve_ivp_us'], r['forecast_us'])
    node_ok = None if r['node_vs_rclpy'] is None else (
        r['node_vs_rclpy'] >= 0.8 and r['node_max_lossless_hz'] >= 4000.0)
    rows = [
        ('replay vs bare mcap, msg/s', f'{r["replay_msgs_per_s"]:,.0f}',
         f'{r["mcap_raw_msgs_per_s"]:,.0f}', f'{r["replay_vs_raw"]:.2f}', '>= 0.5',
         _verdict(r['replay_vs_raw'] >= 0.5)),
        ('node vs rclpy raw, lossless msg/s', f'{r["node_max_lossless_hz"]:,.0f}',
         f'{r["rclpy_raw_max_hz"]:,.0f}', _fmt(r['node_vs_rclpy'], '.2f'), '>= 0.8, >= 4,000',
         _verdict(node_ok)),
        ('drag latency p50 / p99, ms',
         f'{_fmt(r["latency_p50_ms"])} / {_fmt(r["latency_p99_ms"])}',
         '', '', 'p99 <= 5',
         _verdict(None if r['latency_p99_ms'] is None else r['latency_p99_ms'] <= 5.0)),
        (f'forecast {FORECAST_HORIZON:g} s vs solve_ivp, us', f'{r["forecast_us"]:,.0f}',
         f'{r["solve_ivp_us"]:,.0f}', f'{speedup:.0f}x (err {r["forecast_max_rel_error"]:.1e})',
         '>= 20x, <= 1e-4', _verdict(speedup >= 20.0 and r['forecast_max_rel_error'] <= 1e-4)),
        (f'replay time {factors}, s', scaling, '', f'p = {r["replay_scaling_exponent"]:.2f}',
         'p <= 1.1', _verdict(r['replay_scaling_exponent'] <= 1.1)),
        (f'node RSS growth over {sizes["steady_seconds"]:g} s, MiB', f'{r["rss_growth_mb"]:.2f}',
         '', '', '<= 5', _verdict(r['rss_growth_mb'] <= 5.0)),
    ]
    header = ('measurement', 'project', 'limit', 'ratio', 'target', '')
    widths = [max(len(str(row[i])) for row in rows + [header]) for i in range(len(header))]
    lines = [f'decel-drag bench: {machine()}; {bag}', '']
    for row in [header] + rows:
        lines.append('  '.join(str(cell).ljust(w) for cell, w in zip(row, widths)).rstrip())
    lines.append('')
    lines.append(f'latency from {len(steady["latencies_ms"])} of {steady["airspeed_published"]} '
                 f'airspeed messages (those the node answered with a drag output) at '
                 f'{steady["rate"]:,.0f} msg/s')
    return '\n'.join(lines)


def _domain_id() -> int:
    """ROS_DOMAIN_ID from the environment, else one derived from the pid (as test/conftest.py)."""
    value = os.environ.get('ROS_DOMAIN_ID', '').strip()
    if not value:
        return 1 + os.getpid() % 100
    try:
        domain = int(value)
    except ValueError:
        raise CliError(f'ROS_DOMAIN_ID={value!r} is not an integer') from None
    if not 0 <= domain <= 101:
        raise CliError(f'ROS_DOMAIN_ID={domain} is outside 0..101')
    return domain


def run(args) -> int:
    """``decel-drag bench``: measure, print the table (or, with --json, only the JSON)."""
    sizes = _sizes(args)
    bag = Path(args.bag)
    if not bag.is_file():
        raise CliError(f'no recording {bag} (run from the repository root, or give --bag; '
                       f'make bags regenerates bags/)')
    domain_id = _domain_id()
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'   # before rclpy is imported
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)

    def progress(text):
        print(text, file=sys.stderr, flush=True)

    from ..recording.bag import RecordingError
    try:
        result, steady = measure(bag, sizes, domain_id, progress)
    except (RecordingError, ValueError, RuntimeError) as exc:
        raise CliError(str(exc)) from None
    print(json.dumps(result) if args.json else format_table(result, steady, bag, sizes))
    return 0
