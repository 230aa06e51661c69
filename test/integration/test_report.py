"""decel-drag report: figures, Table 3 campaign table, parallel runs, failed recordings."""
import csv
import dataclasses
import json
import math
import os
import re
import subprocess
import sys

import numpy as np
import pytest
import test_truth_paths
from conftest import BAGS, CONFIG, REPO
from matplotlib import image

from decel_drag_ros.commands import cli, figures, report
from decel_drag_ros.recording.bag import Recording
from decel_drag_ros.events import Estimate
from decel_drag_ros.commands.figures import FIGURES, render_figures
from decel_drag_ros.sim.presets import PRESETS
from decel_drag_ros.commands.replay import replay_recording

pytestmark = pytest.mark.integration

NAMES = ('half_scale_c9', 'full_scale_navy')


def _command(*args):
    return [sys.executable, '-m', 'decel_drag_ros.commands.cli', *map(str, args)]


def _env():
    return dict(os.environ, PYTHONPATH=str(REPO))


def _cli(*args):
    return subprocess.run(_command(*args), capture_output=True, text=True, env=_env(), timeout=120)


@pytest.fixture(scope='module')
def rendered(tmp_path_factory):
    """``decel-drag report`` over two bundled drops and a non-MCAP file, two workers."""
    tmp = tmp_path_factory.mktemp('report')
    bad = tmp / 'not_a_recording.mcap'
    bad.write_bytes(b'this is not MCAP\n' * 8)
    out = tmp / 'out'
    proc = _cli('report', *(BAGS / f'{n}.mcap' for n in NAMES), bad, '-o', out, '--jobs', '2')
    with open(out / 'table3.csv', newline='', encoding='utf-8') as f:
        rows = {row['recording']: row for row in csv.DictReader(f)}
    return proc, out, rows


@pytest.fixture(scope='module')
def replay_json():
    """``decel-drag replay --json`` of each bag, in its own process (run concurrently)."""
    procs = {name: subprocess.Popen(_command('replay', BAGS / f'{name}.mcap', '--json'),
                                    env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    text=True)
             for name in NAMES}
    result = {}
    for name, proc in procs.items():
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
        result[name] = json.loads(out)
    return result


def test_files_and_exit_status(rendered):
    proc, out, rows = rendered
    assert proc.returncode == 0, proc.stderr  # some recordings succeeded
    assert proc.stdout.strip() == str(out / 'report.md')
    for name in ('report.md', 'table3.md', 'table3.csv'):
        assert (out / name).stat().st_size > 200
    assert list(rows) == list(NAMES) + ['not_a_recording']  # input order, not completion order
    index = (out / 'report.md').read_text(encoding='utf-8')
    table = (out / 'table3.md').read_text(encoding='utf-8')
    assert table in index
    for block in table.split('\n\n'):  # a Markdown table: every line has the header's cells
        if block.startswith('|'):
            cells = {line.replace('\\|', '').count('|') for line in block.splitlines()}
            assert len(cells) == 1, block
    for name in NAMES:
        for fig in FIGURES:
            link = f'figures/{name}_{fig}.png'
            assert f']({link})' in index
            assert (out / link).is_file()
        # the opening prediction's figure, after the paper's
        assert f'![opening load predicted during the inflation](figures/{name}_opening.png)' \
            in index


def test_progress_and_failure_on_stderr(rendered):
    proc, _, _ = rendered
    lines = proc.stderr.splitlines()
    progress = [line for line in lines if line.startswith('report [')]
    assert len(progress) == 3
    assert progress[-1].startswith('report [' + '#' * report.Progress.WIDTH + '] 3/3')
    assert any('not_a_recording: failed' in line and 'not an MCAP file' in line for line in lines)
    assert 'Traceback' not in proc.stderr


def test_images_are_not_blank(rendered):
    _, out, _ = rendered
    for name in NAMES:
        for fig in FIGURES:
            path = out / 'figures' / f'{name}_{fig}.png'
            assert path.stat().st_size > 15_000
            pixels = image.imread(path)[..., :3]
            assert pixels.shape[0] > 300 and pixels.shape[1] > 600
            assert pixels.std() > 0.05
            # curves in colour (not only axes and text): some saturated pixels
            saturation = pixels.max(axis=2) - pixels.min(axis=2)
            assert (saturation > 0.3).mean() > 0.002, f'{path.name} has no coloured curve'


def _float(cell):
    return None if cell == '' else float(cell)


def test_table_equals_replay_json(rendered, replay_json):
    _, out, rows = rendered
    markdown = (out / 'table3.md').read_text(encoding='utf-8')
    for name, summary in replay_json.items():
        row = rows[name]
        assert row['status'] == 'ok' and row['reason'] == ''
        for key in report.SUMMARY_COLUMNS + ('beta', 'delta_i'):
            # full precision: exactly the same numbers
            assert _float(row[key]) == summary[key], key
        assert _float(row['c_init_ratio']) == pytest.approx(
            summary['c_init'] / summary['cd_steady'], rel=1e-15)
        assert _float(row['speed_ratio']) == pytest.approx(
            summary['v_i'] / summary['v_terminal'], rel=1e-15)
        assert _float(row['t_f']) == pytest.approx(
            summary['t_inflation_end'] - summary['t_line_stretch'], rel=1e-12)
        # the paper's Table 3 row and the recording's truth beside the estimate
        paper = PRESETS[name].paper
        for key in ('c_init_ratio', 'speed_ratio', 'beta', 'delta_i'):
            assert _float(row[f'paper_{key}']) == paper[key]
        truth = Recording(BAGS / f'{name}.mcap').truth()
        assert _float(row['truth_beta']) == truth['beta']
        assert _float(row['truth_c_init_ratio']) == pytest.approx(
            truth['c_init'] / truth['cd_steady'], rel=1e-15)
        assert _float(row['beta_error']) == pytest.approx(
            (summary['beta'] - truth['beta']) / truth['beta'])
        # the Markdown row shows the same numbers, rounded: estimate / truth / paper
        line = next(line for line in markdown.splitlines()
                    if line.startswith(f'| {name} | {row["parachute"]}'))
        expected = ' / '.join(report.number(v)
                              for v in (summary['beta'], truth['beta'], paper['beta']))
        assert f'| {expected} |' in line
        assert f'| {report.number(summary["forecast_rms_error"])} |' in markdown


def test_bad_recording_is_a_failed_row(rendered):
    _, _, rows = rendered
    row = rows['not_a_recording']
    assert row['status'] == 'failed'
    assert 'not an MCAP file' in row['reason'] and '\n' not in row['reason']
    assert all(row[key] == '' for key in report.SUMMARY_COLUMNS)
    for good in NAMES:  # numbers are finite where present: never NaN in the table
        assert all(math.isfinite(float(v)) for k, v in rows[good].items()
                   if v and k not in ('recording', 'parachute', 'status', 'reason', 'path'))


def test_all_failed_exits_1_and_usage_errors_2(tmp_path, capsys):
    bad = tmp_path / 'bad.mcap'
    bad.write_text('garbage')
    index = report.write_report([bad, tmp_path / 'missing.mcap'], tmp_path / 'out', progress=False)
    assert index == tmp_path / 'out' / 'report.md'
    assert '0 estimated, 0 without a post-inflation estimate, 2 failed' in index.read_text(
        encoding='utf-8')
    capsys.readouterr()
    assert cli.main(['report', str(bad), '-o', str(tmp_path / 'out2'), '-q']) == 1
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'bad: failed: ' in err
    assert cli.main(['report', str(bad), '-o', str(tmp_path / 'out3'), '--jobs', '-1']) == 2
    assert capsys.readouterr().err.strip() == \
        'decel-drag report: error: jobs=-1 must be an integer >= 0 (0: one per CPU)'


def test_figures_without_an_estimate(tmp_path):
    """A replay that never left inflation still gets its figures, with a note."""
    result = replay_recording(BAGS / 'half_scale_c9.mcap')
    unknown = ('c_init', 'beta', 'v_i', 'delta_i', 't_line_stretch', 't_inflation_end',
               'estimate_stamp', 'forecast_rms_error', 'baseline_steady_rms_error',
               'baseline_cinit_rms_error')
    stuck = dataclasses.replace(result,
                                estimate=Estimate(phase='inflation',
                                                  cd_steady=result.drop.cd_steady),
                                summary=dict(result.summary, **dict.fromkeys(unknown)),
                                first_forecast=None, baselines={})
    paths, notes = render_figures(stuck, tmp_path, 'stuck')
    assert sorted(paths) == sorted(FIGURES)
    assert all(p.stat().st_size > 10_000 for p in paths.values())
    assert any('no line stretch' in n for n in notes)
    assert any('no post-inflation forecast (estimator phase: inflation)' in n for n in notes)
    assert 'no opening prediction (no line stretch detected)' in notes
    row = report.table_row('half_scale_c9', stuck)
    assert row['status'] == report.NO_ESTIMATE and row['c_init_ratio'] is None
    assert row['paper_beta'] == 5.98


def test_opening_figure_draws_the_published_predictions_and_the_measured_peak(tmp_path):
    """
    The opening figure's data are the replay's ``/decel_drag/opening`` messages, read back.

    With their 5-95 % band (1.645 sigma), the first alarm above ``riser_limit_load`` and the
    measured peak over the inflation (within its noise of the simulator's peak).
    """
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray
    bag, limit = BAGS / 'half_scale_cross.mcap', 5000.0
    result = replay_recording(bag, overrides={'riser_limit_load': limit},
                              output=tmp_path / 'out.mcap')
    log_times, published = [], []
    for message in Recording(tmp_path / 'out.mcap').messages(topics=['/decel_drag/opening']):
        msg = deserialize_message(bytes(message.data), Float64MultiArray)
        assert msg.layout.dim[0].label == \
            'peak_riser_load,peak_time,peak_riser_load_std,t_inflation_end'
        log_times.append(message.log_time_ns * 1e-9)
        published.append(list(msg.data))
    peak, peak_time, std, t_end = np.array(published).T
    s = result.summary
    t_ls = s['t_line_stretch']
    opening = figures.curves(result).opening
    assert len(peak) > 20 and len(opening.t) == len(peak)
    # the replay that writes no output (the report's) keeps the same predictions
    assert np.array_equal(replay_recording(bag, overrides={'riser_limit_load': limit}).openings,
                          result.openings)
    assert list(opening.peak) == list(peak)   # exactly the published numbers
    assert opening.high - opening.peak == pytest.approx(1.645 * std, rel=1e-12)
    assert opening.peak - opening.low == pytest.approx(1.645 * std, rel=1e-12)
    assert opening.peak_time + t_ls == pytest.approx(peak_time, abs=1e-6)
    assert opening.t_fill + t_ls == pytest.approx(t_end, abs=1e-6)
    # each at its stamp: the last load sample it used, just before the input that published it
    lag = np.array(log_times) - (opening.t + t_ls)
    assert lag.min() >= 0.0 and lag.max() < 0.01
    raised = np.flatnonzero(peak + 1.645 * std > limit)
    assert opening.limit == limit and opening.alarm == raised[0]
    # the measured peak: the largest measured total riser load from line stretch to t_f
    inside = (result.measured_t >= t_ls) & (result.measured_t <= s['t_inflation_end'])
    assert opening.measured_peak == result.measured_load[inside].max()
    assert opening.measured_peak == pytest.approx(
        Recording(bag).truth()['peak_riser_load'], rel=0.015)
    # the prediction judged: the latest at 70 % of the fill
    t_judge = 0.7 * (s['t_inflation_end'] - t_ls)
    assert opening.t_judge == pytest.approx(t_judge, abs=1e-6)
    assert opening.t[opening.judged] <= t_judge < opening.t[opening.judged + 1]
    # a drop without predictions says so
    silent = dataclasses.replace(result, openings=result.openings[:0])
    (note,) = figures.curves(silent).opening.notes
    assert note.startswith('no opening prediction (the opening status: ')


def test_formatting_and_helpers(tmp_path):
    assert [report.number(v) for v in (None, 5.2523, 1.0, 0.06399, 102.7, 5518.95)] == \
        ['–', '5.25', '1.00', '0.0640', '103', '5519']
    paths = [tmp_path / 'a.mcap', tmp_path / 'x' / 'a.mcap', tmp_path / 'b.mcap']
    assert report._unique_stems(paths) == ['a', 'a-2', 'b']
    (tmp_path / 'd').mkdir()
    for n in ('z.mcap', 'y.mcap', 'notes.txt'):
        (tmp_path / 'd' / n).write_text('')
    assert report.recording_paths([tmp_path / 'd']) == [tmp_path / 'd' / 'y.mcap',
                                                        tmp_path / 'd' / 'z.mcap']

    class Stream(list):
        def write(self, text):
            self.append(text)

        def flush(self):
            pass

    stream = Stream()
    bar = report.Progress(4, stream)
    bar.step('one')
    assert stream == ['report [########----------------------] 1/4 one\n']
    with pytest.raises(ValueError, match='no recordings'):
        report.write_report([], tmp_path / 'out')


#: the IMU + GNSS drop's targets: C_init, V_i, beta relative; t_f absolute (s)
FIELD_TARGETS = {'c_init_error': 0.10, 'v_i_error': 0.05, 'beta_error': 0.10, 't_f_error': 0.030}


def test_the_whole_record_fit_is_shown_beside_the_online_estimate(tmp_path):
    """``decel-drag report --fit``: the fit's columns are ``decel-drag fit --json``'s values."""
    out, bag = tmp_path / 'out', BAGS / 'full_scale_navy.mcap'
    proc = _cli('report', bag, '-o', out, '-q', '--fit', '--replicates', '0')
    assert proc.returncode == 0 and 'Traceback' not in proc.stderr, proc.stderr
    fit = json.loads(_cli('fit', bag, '--json', '--replicates', '0').stdout)
    truth = Recording(bag).truth()
    with open(out / 'table3.csv', newline='', encoding='utf-8') as f:
        (row,) = csv.DictReader(f)
    for key in ('c_init', 'beta', 'v_i'):
        assert float(row[f'fit_{key}']) == fit[key]
        assert float(row[f'fit_{key}_error']) == pytest.approx(fit[key] / truth[key] - 1.0)
    fill = fit['t_inflation_end'] - fit['t_line_stretch']
    assert float(row['fit_t_f']) == pytest.approx(fill)
    assert float(row['fit_t_f_error']) == pytest.approx(
        fill - (truth['t_inflation_end'] - truth['t_line_stretch']))
    assert row['fit_c_init_std'] == '' and row['fit_failure'] == ''   # no replicates: no sigma
    table = (out / 'table3.md').read_text(encoding='utf-8')
    line = next(x for x in table.splitlines() if x.startswith('| full_scale_navy')
                and ' / ' in x and '±' not in x and x.count('|') == 14)
    assert f'{100 * float(row["fit_c_init_error"]):+.1f} % / ' \
        f'{100 * float(row["c_init_error"]):+.1f} %' in line
    assert '### The whole-record fit beside the online estimate' in table
    assert _cli('report', bag, '-o', out, '--fit', '--replicates', '-1').returncode == 2


def test_imu_gnss_bag_is_reported_with_its_config(tmp_path):
    """
    ``decel-drag report ... --config-dir config``.

    The bundled IMU + GNSS drop is replayed with its wind and drawn; the inflation fit, which needs
    /drop/airspeed, is a note.
    """
    out = tmp_path / 'out'
    proc = _cli('report', BAGS / 'imu_gnss_200hz.mcap', '-o', out, '--config-dir', CONFIG, '-q')
    assert proc.returncode == 0 and 'Traceback' not in proc.stderr, proc.stderr
    with open(out / 'table3.csv', newline='', encoding='utf-8') as f:
        (row,) = csv.DictReader(f)
    assert (row['status'], row['parachute']) == (
        'ok', 'full-scale cross with a payload IMU and a GNSS')
    errors = {key: float(row[key]) for key in FIELD_TARGETS}
    assert all(abs(errors[key]) <= limit for key, limit in FIELD_TARGETS.items()), errors
    index = (out / 'report.md').read_text(encoding='utf-8')
    assert f'imu_gnss_200hz.mcap` with `{CONFIG / "imu_gnss_200hz.yaml"}`: **ok**' in index
    assert ('- figures: inflation phase not drawn: no flight-path angle at line stretch '
            '(no /drop/airspeed)') in index
    for fig in FIGURES:
        assert (out / 'figures' / f'imu_gnss_200hz_{fig}.png').stat().st_size > 15_000


def test_imu_gnss_bag_without_its_config_misses_the_wind(tmp_path):
    """
    Without the params file the replay knows no wind.

    The first estimate is off by more than the targets (so the report's --config-dir is what makes
    the row right).
    """
    result = report.report_recording(BAGS / 'imu_gnss_200hz.mcap', tmp_path, 'imu_gnss_200hz')
    assert result['params_file'] is None and result['row']['status'] == 'ok'
    assert result['row']['c_init_error'] < -FIELD_TARGETS['c_init_error']


def test_demo_prints_the_imu_gnss_estimate_beside_the_truth(tmp_path, capsys):
    bags = tmp_path / 'bags'
    bags.mkdir()
    (bags / 'imu_gnss_200hz.mcap').symlink_to(BAGS / 'imu_gnss_200hz.mcap')
    assert cli.main(['demo', '--bags', str(bags), '--config-dir', str(CONFIG),
                     '--report', '']) == 0
    out = capsys.readouterr().out
    assert 'imu_gnss_200hz.mcap: 1055 messages in' in out
    (line,) = [line for line in out.splitlines() if line.startswith('  C_init/C_D_steady')]
    paper, truth, estimate = line.split()[1:]
    assert paper == '-' and float(truth) == pytest.approx(1.060, abs=1e-3)
    assert float(estimate) == pytest.approx(float(truth), rel=FIELD_TARGETS['c_init_error'])


# ------------------------------------------------------------ every bundled drop against truth

def markdown_tables(text):
    """
    Return the Markdown tables of ``text`` by the title of their ``###`` heading.

    Each table is [{header: cell}, ...] (cells split on unescaped ``|``, stripped).
    """
    tables, title = {}, None
    for block in text.split('\n\n'):
        if block.startswith('### '):
            title = block[4:].strip()
        lines = [line for line in block.splitlines() if line.startswith('|')]
        if len(lines) < 2:
            continue
        header, _, *body = [[cell.strip() for cell in re.split(r'(?<!\\)\|', line)[1:-1]]
                            for line in lines]
        tables[title] = [dict(zip(header, cells)) for cells in body]
    return tables


def printed(cell):
    """Return a number as the report prints it: (value, half a unit of its last digit)."""
    text = cell.replace('%', '').strip()
    decimals = len(text.split('.')[1]) if '.' in text else 0
    return float(text), 0.5 * 10.0 ** -decimals


def report_tables(bags, config_dir, out):
    """
    ``decel-drag report BAGS --config-dir CONFIG_DIR -o OUT``, read back.

    Returns (table3.csv rows, table3.md tables), both by recording.
    """
    proc = _cli('report', bags, '--config-dir', config_dir, '-o', out, '--jobs', '2', '--quiet')
    assert proc.returncode == 0, proc.stderr
    with open(out / 'table3.csv', newline='', encoding='utf-8') as f:
        rows = {row['recording']: row for row in csv.DictReader(f)}
    tables = markdown_tables((out / 'table3.md').read_text(encoding='utf-8'))
    return rows, {key: {row['recording']: row for row in table}
                  for key, table in tables.items()}


@pytest.fixture(scope='module')
def every_drop_report(tmp_path_factory):
    """:func:`report_tables` of every bundled drop, each replayed with its config."""
    return report_tables(BAGS, CONFIG, tmp_path_factory.mktemp('every_drop') / 'out')


@pytest.fixture(scope='module')
def campaign_report(tmp_path_factory):
    """:func:`report_tables` of the small campaign's judged drops; (recordings, report)."""
    directory = tmp_path_factory.mktemp('judged')
    drops = test_truth_paths.write_judged_drops(directory)
    return ({drop: path for drop, (path, _) in drops.items()},
            report_tables(directory, directory, directory / 'out'))


#: titles of the report's tables (their ``###`` headings)
TABLE3_TITLE = 'Table 3: deceleration properties (estimate / truth / paper)'
ERRORS_TITLE = "Forecast, loads and the estimate's error"
FIRST_TITLE = 'The first published estimate'
INFLATION_TITLE = 'The inflation law S·C = b0 + b1 τ⁶ (Eq. 18), final estimate'
#: Table 3's ratios and the relative tolerance of each: C_D^steady is the drop's parameter, so
#: C_init/C_D^steady carries C_init's error; V_i/V_f the errors of V_i and V_T at worst
TABLE3_TOLERANCES = {
    'C_init/C_D^steady': ('c_init_ratio', test_truth_paths.RELATIVE['c_init']),
    'V_i/V_f': ('speed_ratio', (1.0 + test_truth_paths.RELATIVE['v_i'])
                / (1.0 - test_truth_paths.V_TERMINAL) - 1.0),
    'β': ('beta', test_truth_paths.RELATIVE['beta']),
    'δ(t_i)': ('delta_i', test_truth_paths.RELATIVE['delta_i']),
}


def csv_estimate(row, prefix=''):
    """
    Return the estimate of a ``table3.csv`` row in the keys of ``requirement_misses``.

    ``prefix`` 'first_' reads the first published estimate (its t_f: since line stretch).
    """
    t_ls = float(row['t_line_stretch'])
    estimate = {key: float(row[prefix + key]) for key in ('c_init', 'v_i', 'beta', 'delta_i',
                                                          'b0', 'b1')}
    t_f = float(row['t_inflation_end']) if not prefix else t_ls + float(row['first_t_f'])
    return {**estimate, 't_line_stretch': t_ls, 't_inflation_end': t_f,
            'v_terminal': float(row['v_terminal'])}


def assert_printed_errors(report_row, estimate, truth, keys):
    """Assert the printed error cells of a report table row equal the errors from the CSV."""
    for key in keys:
        label = {'c_init': 'C_init', 'beta': 'β', 'v_i': 'V_i', 'delta_i': 'δ(t_i)'}.get(key, key)
        if key == 't_f':
            value, half = printed(report_row['error t_f (ms)'])
            error = fill_time_error(estimate, truth)
        else:
            value, half = printed(report_row[f'error {label}'])
            error = 100.0 * (estimate[key] / truth[key] - 1.0)
        assert abs(value - error) <= half * (1 + 1e-9), key


def fill_time_error(estimate, truth):
    """Return the error of the fill time t_f - t_ls, ms."""
    return 1e3 * ((estimate['t_inflation_end'] - estimate['t_line_stretch'])
                  - (truth['t_inflation_end'] - truth['t_line_stretch']))


@pytest.mark.parametrize('name, which', [test_truth_paths.truth_case(name, 'final')
                                         for name in test_truth_paths.NAMES])
def test_every_drops_report_tables_meet_the_stored_truth(every_drop_report, name, which):
    """
    The report's rows, read back as a reader would, against the truth read from the recording.

    Read are the CSV's numbers and the Markdown's printed cells: the estimate within the
    requirements, the printed truth and errors equal to the truth and the errors computed
    here, to the printed digits.
    """
    rows, tables = every_drop_report
    truth = Recording(BAGS / f'{name}.mcap').truth()
    inflation = test_truth_paths.inflation_truth(BAGS / f'{name}.mcap')
    row = rows[name]
    assert row['status'] == 'ok', row['reason']
    estimate = csv_estimate(row)
    assert not test_truth_paths.requirement_misses(estimate, truth, estimate['v_terminal'],
                                                   inflation)
    assert float(row['cd_steady']) == truth['cd_steady']
    truth_ratios = {'c_init_ratio': truth['c_init'] / truth['cd_steady'],
                    'speed_ratio': truth['v_i'] / truth['v_terminal'],
                    'beta': truth['beta'], 'delta_i': truth['delta_i']}
    table3 = tables[TABLE3_TITLE][name]
    for label, (key, tolerance) in TABLE3_TOLERANCES.items():
        shown, shown_truth, _ = table3[label].split(' / ')
        value, half = printed(shown)
        true, half_true = printed(shown_truth)
        assert abs(true - truth_ratios[key]) <= half_true * (1 + 1e-9), label
        assert abs(value - truth_ratios[key]) <= tolerance * truth_ratios[key] + half, label
    # t_f: the end of inflation since line stretch (the table's footnote)
    assert_printed_errors(tables[ERRORS_TITLE][name], estimate, truth,
                          ('c_init', 'beta', 'v_i', 'delta_i', 't_f'))
    # the inflation law's coefficients beside the truth's (the simulation metadata's too)
    law = tables[INFLATION_TITLE][name]
    for key, unit in (('b0', 'm²'), ('b1', 'm²/s⁶')):
        value, half = printed(law[f'truth {key} ({unit})'])
        assert abs(value - truth[key]) <= half * (1 + 1e-9), key
    assert truth['b0'] == inflation['b0']
    assert_printed_errors(law, estimate, truth, ('b0', 'b1'))


@pytest.mark.parametrize('name, which', [test_truth_paths.truth_case(name, 'first')
                                         for name in test_truth_paths.NAMES])
def test_every_drops_first_published_row_meets_the_stored_truth(every_drop_report, name, which):
    """
    The report's first published estimate, read back from the CSV and the Markdown table.

    The estimate within the requirements; the printed errors equal to the errors computed here
    from the full-precision CSV values and the recording's truth.
    """
    rows, tables = every_drop_report
    recording = BAGS / f'{name}.mcap'
    truth = Recording(recording).truth()
    estimate = csv_estimate(rows[name], 'first_')
    assert_printed_errors(tables[FIRST_TITLE][name], estimate, truth,
                          ('c_init', 'beta', 'v_i', 'delta_i', 't_f', 'b0', 'b1'))
    assert not test_truth_paths.requirement_misses(estimate, truth, estimate['v_terminal'],
                                                   test_truth_paths.inflation_truth(recording))


@pytest.mark.parametrize('drop, which', test_truth_paths.CAMPAIGN_CASES)
def test_campaign_drops_report_rows_meet_the_stored_truth(campaign_report, drop, which):
    """The report of the small campaign's judged drops: the same, first published and final."""
    paths, (rows, tables) = campaign_report
    truth = Recording(paths[drop]).truth()
    row = rows[drop]
    assert row['status'] == 'ok', row['reason']
    estimate = csv_estimate(row, 'first_' if which == 'first' else '')
    if which == 'first':
        assert_printed_errors(tables[FIRST_TITLE][drop], estimate, truth,
                              ('c_init', 'beta', 'v_i', 'delta_i', 't_f', 'b0', 'b1'))
    else:
        assert_printed_errors(tables[ERRORS_TITLE][drop], estimate, truth,
                              ('c_init', 'beta', 'v_i', 'delta_i', 't_f'))
    assert not test_truth_paths.requirement_misses(estimate, truth, estimate['v_terminal'],
                                                   test_truth_paths.inflation_truth(paths[drop]))
