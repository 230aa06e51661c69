"""
``decel-drag import``.

A SensBox-style CSV made from a simulated drop replays, reports and fails cleanly; the field-log
reader's units, separators and row accounting.
"""
import contextlib
import csv
import io
import json
import math
from dataclasses import replace

import numpy as np
import pytest

from decel_drag_ros.commands import cli
from decel_drag_ros.recording.bag import Recording
from decel_drag_ros.contract import AIRSPEED_TOPIC, RISER_LOAD_PREFIX
from decel_drag_ros.drop import STANDARD_GRAVITY
from decel_drag_ros.recording.field_log import (GPS_EPOCH_UNIX, GPS_LEAP_SECONDS, FieldLogError,
                                                airspeeds, load_map, map_from_mapping, parse_log,
                                                read_log, riser_loads)
from decel_drag_ros.sim.presets import EXTRA_PRESETS, write_params_file
from decel_drag_ros.commands.simulate import simulate_drop

pytestmark = pytest.mark.integration

HEADER = ('Time', 'Fraction', 'Acc_X', 'Acc_Y', 'Acc_Z', 'Speed_gnd', 'Vario')
#: the CSV's units, overriding the SensBox preset's m/s^2, dm/s and cm/s
MAP_TEXT = 'preset: sensbox\nunits: {acceleration: g, ground_speed: km/h, vertical_speed: m/s}\n'
#: GPS time - UNIX time, s
GPS_OFFSET = GPS_EPOCH_UNIX - GPS_LEAP_SECONDS
#: keys of the estimate compared between the imported log and the simulated recording
ESTIMATE_KEYS = ('c_init', 'beta', 'v_i', 'delta_i')


def _gps_time(stamp_ns):
    """(Time, Fraction) columns: whole GPS seconds and the fraction of the second."""
    sec, ns = divmod(stamp_ns - GPS_OFFSET * 1_000_000_000, 1_000_000_000)
    return str(sec), f'{ns * 1e-9:.6f}'


def sensbox_rows(sim, wind=(0.0, 0.0), heading=None):
    """
    Return the simulated drop's contract samples as SensBox-style rows.

    (g, km/h, m/s), one row per sample, time order: a riser load T as a specific force T / m (in g)
    tilted by a swinging angle (its magnitude is what the load is); an airspeed (vx, vz) as Vario =
    vz and the ground speed of vx + the wind along the track or, with ``heading`` (the air track,
    degrees from north), the ground velocity of vx along it + the wind (east, north) as its speed
    and its course over ground (an eighth column, deci-degrees).
    """
    m = sim.drop.payload_mass
    rows = []
    for _, stamp_ns, topic, values, _ in sim.messages:
        time = _gps_time(stamp_ns)
        if topic == AIRSPEED_TOPIC:
            if heading is None:
                ground, course = values[0] + wind[0], ()
            else:
                h = math.radians(heading)
                east, north = values[0] * math.sin(h) + wind[0], values[0] * math.cos(h) + wind[1]
                ground = math.hypot(east, north)
                course = (f'{math.degrees(math.atan2(east, north)) * 10.0:.4f}',)
            rows.append((stamp_ns, (*time, '', '', '', f'{ground * 3.6:.4f}',
                                    f'{values[2]:.4f}', *course)))
        elif topic.startswith(RISER_LOAD_PREFIX):
            a = values[2] / m / STANDARD_GRAVITY
            swing = 0.3 * math.sin(2.0 * stamp_ns * 1e-9)
            acc = (0.6 * a * math.sin(swing), 0.8 * a * math.sin(swing), a * math.cos(swing))
            rows.append((stamp_ns, (*time, *(f'{x:.7g}' for x in acc), '', '',
                                    *(() if heading is None else ('',)))))
    rows.sort(key=lambda r: r[0])
    return [list(r) for _, r in rows]


def write_csv(path, rows, header=HEADER, delimiter=','):
    with open(path, 'w', newline='') as f:
        writer = csv.writer(f, delimiter=delimiter)
        writer.writerow(header)
        writer.writerows(rows)
    return path


#: garbage rows mixed into the log (inserted before data row ``index``, at a time between its
#: neighbours' unless the garbage is in the time): each is unparsable, for the reason shown
GARBAGE = (
    (10, lambda t, prev: [*t, 'abc', '0.1', '1.0', '', ''], "Acc_X 'abc' is not a number"),
    (20, lambda t, prev: [*t, '0.1'], '3 fields, the header has 7'),
    (30, lambda t, prev: list(prev), "time +0 s from the previous row's"),
    (40, lambda t, prev: [*t, '0.1', '0.2', '', '', ''], 'Acc_Z empty beside Acc_X'),
    (50, lambda t, prev: ['', '', '0.1', '0.2', '1.0', '', ''], 'Time is empty'),
    (60, lambda t, prev: [*t, '', '', '', 'nan', '-5.0'], "Speed_gnd 'nan' is not finite"),
    (70, lambda t, prev: [*t, '', '', '', '', ''], 'neither an acceleration nor a speed'),
    (80, lambda t, prev: [str(int(prev[0]) - 1), *prev[1:]], "time -1 s from the previous"),
)


def _between(before, after):
    """(Time, Fraction) halfway between two rows' times."""
    ns = [int(r[0]) * 1_000_000_000 + round(float(r[1]) * 1e9) for r in (before, after)]
    sec, rest = divmod((ns[0] + ns[1]) // 2, 1_000_000_000)
    return str(sec), f'{rest * 1e-9:.6f}'


def with_garbage(rows):
    """``rows`` with :data:`GARBAGE` inserted; returns (rows, {file line: reason})."""
    out = list(rows)
    for index, make, _ in sorted(GARBAGE, key=lambda g: -g[0]):
        out.insert(index, make(_between(rows[index - 1], rows[index]), rows[index - 1]))
    lines = {2 + index + k: why for k, (index, _, why) in enumerate(sorted(GARBAGE))}
    return out, lines


def run_cli(capsys, *args):
    """(status, stdout, stderr) of ``decel-drag ARGS`` in this process."""
    status = cli.main([str(a) for a in args])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def replay_json(capsys, path, params):
    status, out, err = run_cli(capsys, 'replay', path, '--params-file', params, '--json')
    assert status == 0, err
    return json.loads(out)


@pytest.fixture(scope='module')
def drop(tmp_path_factory):
    """Return the simulated 20 Hz field-log drop, its own recording, params file and map file."""
    folder = tmp_path_factory.mktemp('import')
    sim = simulate_drop('field_log_20hz', seed=0)
    params = write_params_file(sim.drop, folder / 'drop.yaml')
    log_map = folder / 'map.yaml'
    log_map.write_text(MAP_TEXT)
    return {'sim': sim, 'folder': folder, 'recording': sim.write(folder / 'sim.mcap'),
            'params': params, 'map': log_map}


@pytest.fixture(scope='module')
def reference(drop):
    """``decel-drag replay --json`` of the simulated drop's own recording."""
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        status = cli.main(['replay', str(drop['recording']), '--params-file',
                           str(drop['params']), '--json'])
    assert status == 0, stderr.getvalue()
    return json.loads(stdout.getvalue())


def import_cli(capsys, drop, csv_path, out_name, *extra):
    out = drop['folder'] / out_name
    status, stdout, stderr = run_cli(capsys, 'import', csv_path, '-o', out, '--params-file',
                                     drop['params'], '--map', drop['map'], *extra)
    return status, stdout, stderr, out


def assert_same_estimate(imported, reference):
    """
    Assert that the imported log's estimate is the simulated recording's.

    The CSV holds 7 significant digits of each specific force (5e-7 relative load), 0.1 mm/s of
    each speed and the stamps to 1 us. Measured on this drop, with the garbage rows or the wind and
    heading: C_init, beta, V_i within 5e-6, delta(t_i) within 1.1e-5 relative, t_f within 0.5 us.
    1e-3 and 1 ms leave room for the estimator's numerics, 100 times tighter than the estimate's
    own error here (C_init 13 % below the truth) and than what a forgotten wind makes (40 %).
    """
    assert imported['c_init'] is not None
    for key in ESTIMATE_KEYS:
        assert imported[key] == pytest.approx(reference[key], rel=1e-3), key
    assert imported['t_inflation_end'] == pytest.approx(reference['t_inflation_end'], abs=1e-3)
    assert imported['peak_riser_load'] == pytest.approx(reference['peak_riser_load'], rel=1e-3)


def test_a_sensbox_log_with_garbage_rows_replays_like_the_simulated_recording(
        drop, reference, capsys):
    rows = sensbox_rows(drop['sim'])
    garbage, reasons = with_garbage(rows)
    path = write_csv(drop['folder'] / 'log.csv', garbage)
    status, out, err, mcap = import_cli(capsys, drop, path, 'log.mcap')
    assert status == 0, err
    total = len(rows) + len(GARBAGE)
    lines = err.strip().splitlines()
    assert len(lines) == 1
    assert f'{len(GARBAGE)} of {total} data rows unparsable' in lines[0]
    first = sorted(reasons.items())[:3]
    assert '(' + '; '.join(f'line {n}: {why}' for n, why in first) in lines[0]
    log = read_log(path, load_map(str(drop['map'])))
    assert [(n, why[:len(reasons[n])]) for n, why in log.unparsable] == sorted(reasons.items())
    assert f'{len(rows)} of {total} rows used' in out
    recording = Recording(mcap)
    counts = recording.message_counts()
    sim_counts = Recording(drop['recording']).message_counts()
    assert counts == {AIRSPEED_TOPIC: sim_counts[AIRSPEED_TOPIC],
                      RISER_LOAD_PREFIX + 'imu': sim_counts[RISER_LOAD_PREFIX + 'r0']}
    assert recording.metadata['field_log']['unparsable_rows'] == str(len(GARBAGE))
    assert recording.drop_parameters() == drop['sim'].drop
    imported = replay_json(capsys, mcap, drop['params'])
    assert_same_estimate(imported, reference)
    assert imported['messages_in'] == reference['messages_in']


def test_the_loads_and_airspeeds_are_the_simulated_ones(drop, capsys):
    """
    Sample by sample.

    |force| = m |f| and the airspeed = (ground speed, 0, Vario) at the simulated stamps (to 1 us).
    """
    path = write_csv(drop['folder'] / 'plain.csv', sensbox_rows(drop['sim']))
    status, _, err, mcap = import_cli(capsys, drop, path, 'plain.mcap')
    assert status == 0 and err == ''
    events = list(Recording(mcap).events())
    truth = drop['sim'].events()
    assert len(events) == len(truth)
    for got, want in zip(events, truth):
        assert got.stamp == pytest.approx(want.stamp, abs=1.5e-6)
        if hasattr(want, 'tension'):
            assert got.tension == pytest.approx(abs(want.tension), rel=1e-6, abs=1e-6)
        else:
            assert (got.vx, got.vy, got.vz) == pytest.approx((want.vx, 0.0, want.vz), abs=1e-4)


def test_wind_and_heading_are_taken_out_of_the_ground_speed(drop, reference, capsys):
    """
    A heading column and a 4 m/s wind: --wind takes the wind out of the ground velocity.

    The heading is the course over ground in deci-degrees (the preset's unit), the wind from
    the south-west across a 30 deg air track: the ground velocity is the simulated airspeed
    plus that wind, --wind takes it out again and the estimate is the simulated recording's;
    without --wind it is not.
    """
    wind = (4.0 * math.sin(math.radians(45.0)), 4.0 * math.cos(math.radians(45.0)))
    rows = sensbox_rows(drop['sim'], wind=wind, heading=30.0)
    path = write_csv(drop['folder'] / 'wind.csv', rows, header=HEADER + ('Heading',))
    log_map = drop['folder'] / 'heading.yaml'
    log_map.write_text(MAP_TEXT + 'columns: {heading: Heading}\n')
    status, _, err = run_cli(capsys, 'import', path, '-o', drop['folder'] / 'wind.mcap',
                             '--params-file', drop['params'], '--map', log_map, '--wind',
                             f'{wind[0]!r},{wind[1]!r}')
    assert status == 0, err
    air = [e for e in Recording(drop['folder'] / 'wind.mcap').events() if hasattr(e, 'vx')]
    sim_air = [e for e in drop['sim'].events() if hasattr(e, 'vx')]
    h = math.radians(30.0)
    np.testing.assert_allclose([(a.vx, a.vy) for a in air],
                               [(s.vx * math.sin(h), s.vx * math.cos(h)) for s in sim_air],
                               atol=2e-4)
    assert_same_estimate(replay_json(capsys, drop['folder'] / 'wind.mcap', drop['params']),
                         reference)
    status, _, err = run_cli(capsys, 'import', path, '-o', drop['folder'] / 'nowind.mcap',
                             '--params-file', drop['params'], '--map', log_map)
    assert status == 0, err
    windy = replay_json(capsys, drop['folder'] / 'nowind.mcap', drop['params'])
    assert windy['v_i'] != pytest.approx(reference['v_i'], rel=1e-2)


def test_report_renders_an_imported_log(drop, reference, capsys):
    path = write_csv(drop['folder'] / 'report.csv', sensbox_rows(drop['sim']))
    status, _, err, mcap = import_cli(capsys, drop, path, 'field_log.mcap')
    assert status == 0, err
    out = drop['folder'] / 'report'
    status, stdout, err = run_cli(capsys, 'report', mcap, '-o', out, '-q')
    assert status == 0, err
    with open(out / 'table3.csv', newline='') as f:
        (row,) = list(csv.DictReader(f))
    assert row['status'] == 'ok' and row['recording'] == 'field_log'
    assert float(row['c_init']) == pytest.approx(reference['c_init'], rel=1e-3)
    assert len(list((out / 'figures').glob('*.png'))) >= 4
    assert 'field_log' in (out / 'report.md').read_text()


@pytest.mark.parametrize('map_text, message', [
    ('preset: sensbox\ncolumns: {acc_x: Acc_Q}\n',
     "unknown column 'Acc_Q' (acc_x): not in the header line 1 (Time, Fraction, Acc_X"),
    ('preset: sensbox\nunits: {ground_speed: furlong/h}\n',
     "unknown ground_speed unit 'furlong/h' (known: m/s, km/h, kt, dm/s, cm/s)"),
    ('preset: nope\n', "unknown map preset 'nope' (known: sensbox)"),
    ('preset: sensbox\nseperator: ";"\n', "unknown key 'seperator' (known: preset, separator"),
    ('columns: {time: Time}\n', 'no column named for acc_x, acc_y, acc_z, ground_speed, '
                                'vertical_speed'),
])
def test_a_bad_map_is_one_line_and_exit_2(drop, capsys, map_text, message):
    path = write_csv(drop['folder'] / 'small.csv', sensbox_rows(drop['sim'])[:20])
    log_map = drop['folder'] / 'bad.yaml'
    log_map.write_text(map_text)
    status, out, err = run_cli(capsys, 'import', path, '-o', drop['folder'] / 'bad.mcap',
                               '--params-file', drop['params'], '--map', log_map)
    assert status == 2 and out == ''
    assert len(err.strip().splitlines()) == 1
    assert err.startswith('decel-drag import: error: ') and message in err


@pytest.mark.parametrize('args, message', [
    (('--map', 'preset:garmin'), "unknown map preset 'garmin' (known: sensbox)"),
    (('--wind', 'north'), "--wind 'north': give WX or WX,WY in m/s"),
    (('--start-time', 'noon'), "--start-time 'noon' is not a UNIX time in s"),
    (('--start-time', '3e9'), 'outside 0 .. 2^31 s (UNIX time): give --start-time'),
    (('--start-time', '1e999999999'), "--start-time '1e999999999' is not a UNIX time in s"),
    (('--start-time=-5e9',), "--start-time '-5e9' is not a UNIX time in s"),
    (('--cell', 'a/b'), "--cell 'a/b' is not a topic name token"),
])
def test_bad_options_are_one_line_and_exit_2(drop, capsys, args, message):
    path = write_csv(drop['folder'] / 'small.csv', sensbox_rows(drop['sim'])[:20])
    status, out, err = run_cli(capsys, 'import', path, '-o', drop['folder'] / 'bad.mcap',
                               '--params-file', drop['params'], *args)
    assert status == 2 and out == ''
    assert len(err.strip().splitlines()) == 1 and message in err


def test_a_log_with_nothing_usable_is_refused(drop, capsys):
    rows = [[*r[:2], 'x', 'y', 'z', '', ''] for r in sensbox_rows(drop['sim'])[:5]]
    path = write_csv(drop['folder'] / 'garbage.csv', rows)
    status, _, err, _ = import_cli(capsys, drop, path, 'garbage.mcap')
    assert status == 2
    lines = err.strip().splitlines()
    assert len(lines) == 2   # the unparsable rows' summary, then the error
    assert '5 of 5 data rows unparsable' in lines[0]
    assert lines[1].endswith('no usable acceleration row (of 5 data rows, 5 unparsable); '
                             'check --map')


def test_a_params_file_without_the_drop_is_one_line(drop, capsys):
    params = drop['folder'] / 'partial.yaml'
    params.write_text('/**:\n  ros__parameters:\n    payload_mass: 100.0\n')
    path = write_csv(drop['folder'] / 'small.csv', sensbox_rows(drop['sim'])[:20])
    status, _, err = run_cli(capsys, 'import', path, '-o', drop['folder'] / 'p.mcap',
                             '--params-file', params)
    assert status == 2 and len(err.strip().splitlines()) == 1
    assert 'missing parameter canopy_area' in err


# ---------------------------------------------------------------------------- the reader

def _map(**values):
    return map_from_mapping({'columns': {'time': 't', 'acc_x': 'ax', 'acc_y': 'ay',
                                         'acc_z': 'az', 'ground_speed': 'vg',
                                         'vertical_speed': 'vv'}, **values})


def test_units_decimal_comma_and_semicolons_convert_to_si():
    lines = ['log of 2026-05-01', 't;ax;ay;az;vg;vv',
             '12:00:01,5;0;0;1000;36;-180', '12:00:01,75;600;0;800;;', '',
             '12:00:02;;;;19,4384;360']
    log = parse_log(lines, _map(separator=';', decimal=',', header_line=2, units={
        'time': 'hh:mm:ss', 'acceleration': 'mg', 'ground_speed': 'kt',
        'vertical_speed': 'km/h'}, vertical_positive='down'))
    assert log.rows == 3 and log.unparsable == []
    assert log.load_time_ns.tolist() == [43_201_500_000_000, 43_201_750_000_000]
    assert log.specific_force == pytest.approx([STANDARD_GRAVITY, STANDARD_GRAVITY])
    assert log.speed_time_ns.tolist() == [43_201_500_000_000, 43_202_000_000_000]
    np.testing.assert_allclose(log.ground_velocity, [[36 * 1852 / 3600, 0.0, 50.0],
                                                     [10.0, 0.0, -100.0]], rtol=1e-5)


def test_milliseconds_whitespace_and_held_gnss_fixes():
    lines = ['t ax ay az vg vv', '100 0 0 9.8 10 -2', '150 0 0 9.8 10 -2', '200 0 0 9.8 11 -2',
             '250 0 0 9.8 11 -2']
    skip = parse_log(lines, _map(separator='whitespace', units={'time': 'ms'},
                                 repeated_speeds='skip'))
    assert skip.speed_time_ns.tolist() == [100_000_000, 200_000_000]
    keep = parse_log(lines, _map(separator='whitespace', units={'time': 'ms'}))
    assert len(keep.speed_time_ns) == 4 and len(keep.load_time_ns) == 4


def test_a_map_leaves_an_optional_column_out_and_names_the_header_line():
    lines = ['', 'Time,Acc_X,Acc_Y,Acc_Z,Speed_gnd,Vario', '1.5,0,0,9.8,100,-250']
    log_map = map_from_mapping({'preset': 'sensbox', 'columns': {'time_fraction': None},
                                'units': {'time': 's'}})
    assert 'time_fraction' not in log_map.columns
    assert parse_log(lines, log_map).load_time_ns.tolist() == [1_500_000_000]
    with pytest.raises(FieldLogError, match=r"^f.csv: unknown column 'Fraction' \(time_fraction"
                                            r"\): not in the header line 2 \(Time, Acc_X"):
        parse_log(lines, load_map('preset:sensbox'), source='f.csv')
    with pytest.raises(FieldLogError, match="map columns.time: None is not a name"):
        map_from_mapping({'preset': 'sensbox', 'columns': {'time': None}})


def test_a_fraction_may_count_the_samples_of_the_second():
    lines = ['t,f,ax,ay,az,vg,vv', '7,0,0,0,1,5,-5', '7,19,0,0,1,5,-5', '8,20,0,0,1,5,-5']
    counted = _map(units={'time_fraction': '1/20'})
    log = parse_log(lines, replace(counted, columns={**counted.columns, 'time_fraction': 'f'}))
    assert log.load_time_ns.tolist() == [7_000_000_000, 7_950_000_000]
    assert log.unparsable == [(4, "f '20' is not within one second (unit 1/20)")]
    with pytest.raises(FieldLogError, match=r"unknown time_fraction unit '1/1' \(known: "
                                            r"fraction, ms, 1/N \(N a count, e.g. 1/20\)\)"):
        _map(units={'time_fraction': '1/1'})


def test_every_unusable_row_is_counted_with_its_line():
    lines = ['t,ax,ay,az,vg,vv', '1.0,0,0,1,5,-5', '1.0,0,0,1,5,-5', '0.5,0,0,1,5,-5',
             '1.1,inf,0,1,,', '1.2,0,0', '1.3,0,0,1,5,', '1.4,,,,,', 'x,0,0,1,5,-5',
             '1.5,0,0,1,5,-5']
    log = parse_log(lines, _map())
    assert log.rows == 9
    assert [line for line, _ in log.unparsable] == [3, 4, 5, 6, 7, 8, 9]
    assert log.unparsable[0][1] == "time +0 s from the previous row's (times must increase)"
    assert log.unparsable[2][1] == "ax 'inf' is not finite"
    assert log.unparsable[3][1] == '3 fields, the header has 6'
    assert log.unparsable[4][1] == 'vv empty beside vg'
    assert log.unparsable[5][1] == 'neither an acceleration nor a speed'
    assert log.load_time_ns.tolist() == [1_000_000_000, 1_500_000_000]
    assert log.summary('f.csv').startswith('f.csv: 7 of 9 data rows unparsable, left out '
                                           '(line 3: ')


def test_huge_values_and_lines_the_csv_reader_refuses_are_counted_not_raised():
    lines = ['t,ax,ay,az,vg,vv', '1e999999999,0,0,1,5,-5', '1.0,1e300,0,1,5,-5',
             '1.1,0,0,1,' + '9' * 200_000 + ',-5', '9e12,0,0,1,5,-5', '1.2,0,0,1,5,-5']
    log = parse_log(lines, _map())
    assert [why for _, why in log.unparsable] == [
        "t '1e999999999' is out of range (|value| < 1e16)",
        "ax '1e300' is out of range (|value| <= 1e+09)",
        'field larger than field limit (131072)',
        "t '9e12' is out of range (|time| <= 4611686018 s)"]
    assert log.load_time_ns.tolist() == [1_200_000_000]


def test_the_payload_drag_is_taken_off_the_load():
    lines = ['t,ax,ay,az,vg,vv', '0.0,0,0,2,0,-10', '1.0,0,0,2,0,-20']
    log = parse_log(lines, _map(units={'acceleration': 'g'}))
    sim_drop = EXTRA_PRESETS['field_log_20hz'].drop
    air = airspeeds(log)
    bare = riser_loads(log, sim_drop, air)
    assert bare == pytest.approx([2 * STANDARD_GRAVITY * sim_drop.payload_mass] * 2)
    dragged = riser_loads(log, sim_drop, air, payload_drag_area=0.5)
    q = 0.5 * sim_drop.air_density * 0.5
    assert bare - dragged == pytest.approx([q * 100.0, q * 400.0])
    assert np.all(np.isfinite(dragged))


def test_the_sensbox_preset_and_its_override():
    preset = load_map('preset:sensbox')
    assert preset.units['acceleration'] == 'm/s^2' and preset.units['ground_speed'] == 'dm/s'
    assert preset.units['time'] == 'gps' and preset.columns['time_fraction'] == 'Fraction'
    lines = [','.join(HEADER), f'{1_434_035_218},0.25,0,0,9.80665,100,-250']
    log = parse_log(lines, preset)
    assert log.load_time_ns.tolist() == [(1_434_035_218 + GPS_OFFSET) * 1_000_000_000
                                         + 250_000_000]
    np.testing.assert_allclose(log.ground_velocity, [[10.0, 0.0, -2.5]])
    with pytest.raises(FieldLogError, match="unknown decimal mark ';'"):
        map_from_mapping({'preset': 'sensbox', 'decimal': ';'})
    with pytest.raises(FieldLogError, match='decimal mark "," needs another separator'):
        map_from_mapping({'preset': 'sensbox', 'decimal': ','})
