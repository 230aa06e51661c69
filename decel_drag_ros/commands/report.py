"""
``decel-drag report BAG... -o DIR [--jobs N] [--config-dir DIR]``.

The paper's figures and Table 3 from recordings.

Every recording is replayed offline (:func:`replay.replay_recording`, the node's own pipeline)
and gets the figures of :mod:`decel_drag_ros.commands.figures` (after the paper's Figs. 3-6
and 8-11, and the opening load predicted during the inflation). The campaign table has one
row per recording: the paper's Table 3 columns
(C_init/C_D^steady, V_i/V_f, beta, delta(t_i)) beside the recording's truth and, for the
bundled drops, the paper's own row; then C_init, t_f, the peak load, the RMS error of the first
post-inflation forecast and of the two constant-C baselines, and the estimate's error against
the truth. It is written as ``table3.csv`` (numbers at full precision, exactly the values of
``decel-drag replay --json``) and ``table3.md``; ``report.md`` embeds the table and links the
figures (in ``figures/``). With ``--config-dir DIR``, a recording ``NAME.mcap`` is replayed
with the params file ``DIR/NAME.yaml`` where there is one (as ``decel-drag replay
--params-file``: the bundled IMU + GNSS drop needs the wind of ``config/``).

Recordings are processed in parallel with ``--jobs`` (a process pool; each worker replays and
renders its recording), with a progress bar on stderr. A recording that cannot be replayed
is a row marked ``failed`` with the reason and does not stop the others; one replayed without
reaching a post-inflation estimate is marked ``no estimate``. Exit status: 0 if at least one
recording was replayed, 1 if all failed, 2 for a usage error.
"""
import concurrent.futures
import csv
import io
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence

from ..recording.bag import RecordingError, is_bag_directory
from .figures import PARACHUTE_NAMES, render_figures
from .fit import add_fit_option, asked_replicates, fit_replayed
from ..ros.parameters import load_params_file
from ..sim.presets import PRESETS
from .replay import SCORE_WINDOW, ReplayResult, replay_recording

#: Table 3 columns: label, (estimate/truth) -> value
TABLE3_COLUMNS = (
    ('C_init/C_D_steady', 'c_init_ratio', lambda s: _ratio(s.get('c_init'), s.get('cd_steady'))),
    ('V_i/V_f', 'speed_ratio', lambda s: _ratio(s.get('v_i'), s.get('v_terminal'))),
    ('beta', 'beta', lambda s: s.get('beta')),
    ('delta(t_i)', 'delta_i', lambda s: s.get('delta_i')),
)


def _ratio(a, b):
    return None if a is None or b is None or not b else a / b


#: recording statuses
OK, NO_ESTIMATE, FAILED = 'ok', 'no estimate', 'failed'
#: further keys of ``replay --json`` copied into the table unchanged (beta, delta_i are Table 3's)
SUMMARY_COLUMNS = ('c_init', 'cd_steady', 'v_i', 'v_terminal', 't_line_stretch',
                   't_inflation_end', 'peak_riser_load', 'forecast_rms_error',
                   'baseline_steady_rms_error', 'baseline_cinit_rms_error')
#: estimate quantities compared with the truth, relative error (estimate - truth) / truth
RELATIVE_ERRORS = ('c_init', 'beta', 'v_i', 'delta_i')
#: the inflation law's coefficients (Eq. 18): b0 (m^2), b1 (m^2/s^6), beside the truth's
INFLATION_KEYS = ('b0', 'b1')
#: quantities of the first published estimate (``replay --json`` ``first_published``; t_f as
#: the time since line stretch)
FIRST_KEYS = RELATIVE_ERRORS + ('t_f',) + INFLATION_KEYS
_TABLE3_KEYS = tuple(key for _, key, _ in TABLE3_COLUMNS)
#: quantities of the whole-record fit (``--fit``: ``decel-drag fit``), beside the online final
#: estimate (t_f as the time since line stretch)
FIT_KEYS = ('c_init', 'beta', 'v_i', 't_f')
#: ``table3.csv`` columns, in order
CSV_COLUMNS = (('recording', 'parachute', 'status', 'reason', 'path') + _TABLE3_KEYS
               + tuple(f'truth_{k}' for k in _TABLE3_KEYS)
               + tuple(f'paper_{k}' for k in _TABLE3_KEYS)
               + SUMMARY_COLUMNS + ('t_f', 'peak_load_per_weight')
               + tuple(f'{k}_error' for k in RELATIVE_ERRORS) + ('t_f_error',)
               + INFLATION_KEYS + tuple(f'truth_{k}' for k in INFLATION_KEYS)
               + tuple(f'{k}_error' for k in INFLATION_KEYS)
               + tuple(f'first_{k}' for k in FIRST_KEYS)
               + tuple(f'first_{k}_error' for k in FIRST_KEYS)
               + tuple(f'fit_{k}{suffix}' for k in FIT_KEYS for suffix in ('', '_std', '_error'))
               + ('fit_failure',))
FIGURE_DIR = 'figures'


def _difference(a, b):
    return None if a is None or b is None else a - b


def _fill_time(values: dict):
    """t_f since line stretch, s (the paper's t_f^infl)."""
    return _difference(values.get('t_inflation_end'), values.get('t_line_stretch'))


def _relative_error(estimate, true):
    return None if estimate is None or not true else (estimate - true) / true


def _estimate_errors(values: dict, truth: dict, keys) -> Dict[str, Optional[float]]:
    """Return key -> error of ``values`` against ``truth``: relative, t_f's in s."""
    errors = {key: _relative_error(values.get(key), truth.get(key)) for key in keys
              if key != 't_f'}
    if 't_f' in keys:
        errors['t_f'] = _difference(_fill_time(values), _fill_time(truth)) if truth else None
    return errors


def table_row(name: str, result: ReplayResult) -> Dict[str, object]:
    """
    Return the campaign-table row of one replayed recording.

    Its columns are :data:`CSV_COLUMNS`, None where unknown.

    Parameters
    ----------
    name : str
        The recording's name (file stem; a preset name brings the paper's Table 3 row).
    result : ReplayResult
        The replayed recording.

    """
    s, truth = result.summary, result.truth or {}
    paper = PRESETS[name].paper if name in PRESETS else {}
    status = OK if s['c_init'] is not None else NO_ESTIMATE
    row = {'recording': name, 'parachute': PARACHUTE_NAMES.get(name, ''), 'status': status,
           'reason': '' if status == OK else
           f'no post-inflation estimate (estimator phase: {result.estimate.phase})',
           'path': str(result.path)}
    for _, key, of in TABLE3_COLUMNS:
        row[key] = of(s)
        row[f'truth_{key}'] = of(truth) if truth else None
        row[f'paper_{key}'] = paper.get(key)
    row.update({key: s[key] for key in SUMMARY_COLUMNS})
    row['t_f'] = _fill_time(s)
    peak = s['peak_riser_load']
    row['peak_load_per_weight'] = None if peak is None else peak / result.drop.weight
    errors = _estimate_errors(s, truth, RELATIVE_ERRORS + ('t_f',) + INFLATION_KEYS)
    row.update({f'{key}_error': error for key, error in errors.items()})
    for key in INFLATION_KEYS:
        row[key], row[f'truth_{key}'] = s[key], truth.get(key)
    first = dict(s['first_published'] or {}, t_line_stretch=s['t_line_stretch'])
    row.update({f'first_{key}': _fill_time(first) if key == 't_f' else first.get(key)
                for key in FIRST_KEYS})
    row.update({f'first_{key}_error': error
                for key, error in _estimate_errors(first, truth, FIRST_KEYS).items()})
    return row


def fit_columns(fit: dict, truth: Optional[dict]) -> Dict[str, object]:
    """
    Return the ``fit_*`` columns of a row from a ``fit --json`` summary.

    ``fit_<key>``, ``fit_<key>_std`` (1 sigma) and ``fit_<key>_error`` (against ``truth``) for
    :data:`FIT_KEYS`; t_f since line stretch (its error in s).
    """
    values = dict(fit, t_f=_fill_time(fit), t_f_std=fit.get('t_inflation_end_std'))
    errors = _estimate_errors(fit, truth or {}, FIT_KEYS)
    out = {}
    for key in FIT_KEYS:
        out.update({f'fit_{key}': values.get(key), f'fit_{key}_std': values.get(f'{key}_std'),
                    f'fit_{key}_error': errors[key]})
    return out


def _one_line(exc: BaseException) -> str:
    text = ' '.join(str(exc).split()) or type(exc).__name__
    if isinstance(exc, (RecordingError, ValueError, OSError)):
        return text
    return f'{type(exc).__name__}: {text}'


def report_recording(path, figure_dir, stem: str, params_file=None,
                     fit_replicates: Optional[int] = None) -> dict:
    """
    Replay one recording and render its figures (runs in a worker process).

    ``params_file`` (optional): a ROS 2 params file whose parameters win over the recording's
    ``drop`` metadata. ``fit_replicates`` (optional): also make the whole-record fit with this
    many bootstrap replicates (:func:`fit.fit_replayed`; its columns :func:`fit_columns`, or
    ``fit_failure`` saying why there is none).

    Never raises: a recording that cannot be replayed comes back with status :data:`FAILED`
    and the reason in one line; figures that cannot be drawn are a note, the row stands.

    Returns
    -------
    dict
        ``row`` (:func:`table_row`), ``figures`` (figure name -> PNG path), ``notes`` (what a
        figure could not draw), ``warnings`` (the replay's), ``checks`` (validity checks),
        ``params_file`` (the params file replayed with, or None).

    """
    path = Path(path)
    name = path.stem
    out = {'row': {'recording': stem, 'status': FAILED, 'path': str(path)}, 'figures': {},
           'notes': [], 'warnings': [], 'checks': {},
           'params_file': None if params_file is None else str(params_file)}
    try:
        overrides = load_params_file(params_file) if params_file else None
        result = replay_recording(path, overrides)
        out['row'] = table_row(name, result)
    except Exception as exc:  # noqa: BLE001 - one bad recording must not stop the campaign
        out['row'].update(status=FAILED, reason=_one_line(exc))
        return out
    out['row']['recording'] = stem
    if fit_replicates is not None:
        try:
            fit, _ = fit_replayed(result, overrides=overrides, replicates=fit_replicates)
            out['row'].update(fit_columns(fit, result.truth))
        except ValueError as exc:
            out['row']['fit_failure'] = _one_line(exc)
    out['warnings'], out['checks'] = list(result.warnings), dict(result.summary['checks'])
    try:
        figures, out['notes'] = render_figures(result, figure_dir, stem, name)
        out['figures'] = {key: str(p) for key, p in figures.items()}
    except Exception as exc:  # noqa: BLE001 - the row stands without its figures
        out['notes'] = [f'not drawn: {_one_line(exc)}']
    return out


class Progress:
    """
    A progress bar on a text stream: ``report [######------] 3/5 name``.

    On a terminal the bar is redrawn in place; otherwise (a log, a pipe) each step is a line.
    """

    WIDTH = 30

    def __init__(self, total: int, stream=None):
        self.total, self.done, self.stream = total, 0, stream
        self.tty = bool(stream is not None and getattr(stream, 'isatty', lambda: False)())

    def step(self, label: str) -> None:
        """One more recording done."""
        self.done += 1
        if self.stream is None:
            return
        filled = round(self.WIDTH * self.done / max(self.total, 1))
        text = (f'report [{"#" * filled}{"-" * (self.WIDTH - filled)}] '
                f'{self.done}/{self.total} {label}')
        if self.tty:
            self.stream.write('\r' + text.ljust(self.WIDTH + 60)[:self.WIDTH + 60]
                              + ('\n' if self.done == self.total else ''))
        else:
            self.stream.write(text + '\n')
        self.stream.flush()


def recording_paths(bags: Sequence) -> List[Path]:
    """
    Return the recordings named by ``bags``.

    Files and rosbag2 bag directories as given, other folders expanded to their ``*.mcap``.
    """
    paths = []
    for bag in bags:
        bag = Path(bag)
        paths.extend(sorted(bag.glob('*.mcap')) if bag.is_dir() and not is_bag_directory(bag)
                     else [bag])
    return paths


def params_files(paths: List[Path], config_dir=None) -> List[Optional[Path]]:
    """
    Return each recording's params file: ``config_dir/<stem>.yaml``, or None.

    None where ``config_dir`` is not given or the file does not exist.
    """
    if not config_dir:
        return [None] * len(paths)
    candidates = [Path(config_dir) / f'{p.stem}.yaml' for p in paths]
    return [c if c.is_file() else None for c in candidates]


def _unique_stems(paths: List[Path]) -> List[str]:
    seen: Dict[str, int] = {}
    stems = []
    for p in paths:
        seen[p.stem] = seen.get(p.stem, 0) + 1
        stems.append(p.stem if seen[p.stem] == 1 else f'{p.stem}-{seen[p.stem]}')
    return stems


@dataclass
class Report:
    """
    What :func:`build_report` wrote.

    Attributes
    ----------
    index : Path
        ``report.md``.
    results : list of dict
        Per recording, in the input order, as :func:`report_recording` returns.

    """

    index: Path
    results: List[dict]

    def count(self, status: str) -> int:
        """Return the number of recordings with ``status``."""
        return sum(r['row']['status'] == status for r in self.results)


def _process(paths: List[Path], stems: List[str], params: List[Optional[Path]],
             figure_dir: Path, jobs: int, progress: Progress,
             fit_replicates: Optional[int]) -> List[dict]:
    if jobs <= 1 or len(paths) <= 1:
        results = []
        for path, stem, params_file in zip(paths, stems, params):
            results.append(report_recording(path, figure_dir, stem, params_file,
                                            fit_replicates))
            progress.step(f'{stem}: {results[-1]["row"]["status"]}')
        return results
    results: List[Optional[dict]] = [None] * len(paths)
    with concurrent.futures.ProcessPoolExecutor(max_workers=min(jobs, len(paths))) as pool:
        futures = {pool.submit(report_recording, path, figure_dir, stem, params_file,
                               fit_replicates): i
                   for i, (path, stem, params_file) in enumerate(zip(paths, stems, params))}
        for future in concurrent.futures.as_completed(futures):
            i = futures[future]
            try:
                results[i] = future.result()
            except Exception as exc:  # noqa: BLE001 - a crashed worker fails its recording only
                results[i] = {'row': {'recording': stems[i], 'status': FAILED,
                                      'path': str(paths[i]),
                                      'reason': f'worker failed: {_one_line(exc)}'},
                              'figures': {}, 'notes': [], 'warnings': [], 'checks': {}}
            progress.step(f'{stems[i]}: {results[i]["row"]["status"]}')
    return results


def build_report(bags: Sequence, out_dir, jobs: int = 1, progress: bool = True,
                 config_dir=None, fit_replicates: Optional[int] = None) -> Report:
    """
    Replay ``bags``, render their figures and write ``table3.csv``, ``table3.md``, ``report.md``.

    Parameters
    ----------
    bags : sequence of str or Path
        Recordings (folders stand for their ``*.mcap``).
    out_dir : str or Path
        Output folder (created); figures go to ``out_dir/figures``.
    jobs : int, optional
        Worker processes (1: in this process; 0: one per CPU).
    progress : bool, optional
        Draw the progress bar on stderr.
    config_dir : str or Path, optional
        Folder of params files: ``NAME.yaml`` is replayed with ``NAME.mcap`` (see
        :func:`params_files`).
    fit_replicates : int, optional
        Also fit each recording whole (``decel-drag fit``) with this many bootstrap replicates;
        ``table3.md`` then shows the fit beside the online estimate.

    Raises
    ------
    ValueError
        No recording given, a bad ``jobs``, or an output folder that cannot be created.

    """
    paths = recording_paths(bags)
    if not paths:
        raise ValueError('no recordings given')
    if not isinstance(jobs, int) or jobs < 0:
        raise ValueError(f'jobs={jobs!r} must be an integer >= 0 (0: one per CPU)')
    jobs = jobs or os.cpu_count() or 1
    out_dir = Path(out_dir)
    figure_dir = out_dir / FIGURE_DIR
    try:
        figure_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(
            f'cannot create the report folder {out_dir}: {exc.strerror or exc}') from None
    results = _process(paths, _unique_stems(paths), params_files(paths, config_dir), figure_dir,
                       jobs, Progress(len(paths), sys.stderr if progress else None),
                       fit_replicates)
    rows = [r['row'] for r in results]
    (out_dir / 'table3.csv').write_text(table_csv(rows), encoding='utf-8')
    table = table_markdown(rows)
    (out_dir / 'table3.md').write_text(table, encoding='utf-8')
    index = out_dir / 'report.md'
    index.write_text(report_markdown(results, table, out_dir), encoding='utf-8')
    return Report(index=index, results=results)


def write_report(bags: Sequence, out_dir, jobs: int = 1, progress: bool = True,
                 config_dir=None) -> Path:
    """:func:`build_report`, returning the path of ``report.md``."""
    return build_report(bags, out_dir, jobs=jobs, progress=progress,
                        config_dir=config_dir).index


def table_csv(rows: List[dict]) -> str:
    """
    Return ``table3.csv``: :data:`CSV_COLUMNS`, numbers as Python writes them.

    Numbers are exact; '' stands for unknown.
    """
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator='\n')
    writer.writerow(CSV_COLUMNS)
    for row in rows:
        writer.writerow(['' if row.get(key) is None else row[key] for key in CSV_COLUMNS])
    return buf.getvalue()


def number(value, digits: int = 3) -> str:
    """``value`` to ``digits`` significant figures (integers shown whole), '–' if unknown."""
    if value is None:
        return '–'
    if abs(value) >= 10 ** digits:
        return f'{value:.0f}'
    return f'{value:#.{digits}g}'.rstrip('.')


def _percent(value) -> str:
    return '–' if value is None else f'{100.0 * value:+.1f} %'


def _cell(text: str) -> str:
    return text.replace('|', '\\|')


def _error_cell(key: str, error) -> str:
    """Return an error cell: relative in %, t_f's (s) in ms."""
    if key == 't_f':
        return number(None if error is None else 1e3 * error)
    return _percent(error)


def table_markdown(rows: List[dict]) -> str:
    """``table3.md``: the Table 3 reproduction, then the forecast, loads and errors table."""
    labels = {'c_init_ratio': 'C_init/C_D^steady', 'speed_ratio': 'V_i/V_f', 'beta': 'β',
              'delta_i': 'δ(t_i)'}
    lines = ['### Table 3: deceleration properties (estimate / truth / paper)', '',
             '| recording | parachute | ' + ' | '.join(labels[k] for k in _TABLE3_KEYS)
             + ' | status |',
             '|---|---|' + '---:|' * len(_TABLE3_KEYS) + '---|']
    for row in rows:
        cells = [' / '.join(number(row.get(f'{prefix}{key}'))
                            for prefix in ('', 'truth_', 'paper_'))
                 for key in _TABLE3_KEYS]
        status = row['status'] + (f': {row["reason"]}' if row.get('reason') else '')
        lines.append(f'| {row["recording"]} | {row.get("parachute", "")} | ' + ' | '.join(cells)
                     + f' | {_cell(status)} |')
    lines += ['', 'estimate: this replay (the node\'s estimator); truth: the simulator\'s, '
              'from the recording; paper: Potvin et al., Table 3 (bundled drops); – unknown.', '',
              '### Forecast, loads and the estimate\'s error', '',
              '| recording | C_init | C_D^steady | t_f (s) | peak load (N) | peak / W | '
              'forecast RMS (N) | const. C_D^steady RMS (N) | const. C_init RMS (N) | '
              'error C_init | error β | error V_i | error δ(t_i) | error t_f (ms) |',
              '|---|' + '---:|' * 13]
    for row in rows:
        cells = [number(row.get(k)) for k in ('c_init', 'cd_steady', 't_f', 'peak_riser_load',
                                              'peak_load_per_weight', 'forecast_rms_error',
                                              'baseline_steady_rms_error',
                                              'baseline_cinit_rms_error')]
        cells += [_error_cell(k, row.get(f'{k}_error')) for k in RELATIVE_ERRORS + ('t_f',)]
        lines.append(f'| {row["recording"]} | ' + ' | '.join(cells) + ' |')
    lines += ['', 't_f: end of inflation since line stretch. RMS: riser force over the '
              f'{SCORE_WINDOW:g} s after the first post-inflation forecast, for it and for the '
              'constant-C (β = 2) baselines integrated from the same state. Errors: estimate '
              'against the truth (relative; t_f in ms).', '']
    fitted = any('fit_c_init' in row or 'fit_failure' in row for row in rows)
    return '\n'.join(lines + _first_published_lines(rows) + _inflation_lines(rows)
                     + (_fit_lines(rows) if fitted else []))


def _error_label(label: str, key: str) -> str:
    """Return an error column's header: 'error <label without its unit>', t_f's in ms."""
    return f'error {label.split(" (")[0]}' + (' (ms)' if key == 't_f' else '')


def _first_published_lines(rows: List[dict]) -> List[str]:
    """Return the lines of the first published estimate of each recording, with its errors."""
    labels = {'c_init': 'C_init', 'beta': 'β', 'v_i': 'V_i (m/s)', 'delta_i': 'δ(t_i)',
              't_f': 't_f (s)', 'b0': 'b0 (m²)', 'b1': 'b1 (m²/s⁶)'}
    lines = ['### The first published estimate', '',
             '| recording | ' + ' | '.join(labels[k] for k in FIRST_KEYS) + ' | '
             + ' | '.join(_error_label(labels[k], k) for k in FIRST_KEYS) + ' |',
             '|---|' + '---:|' * (2 * len(FIRST_KEYS))]
    for row in rows:
        cells = [number(row.get(f'first_{k}')) for k in FIRST_KEYS]
        cells += [_error_cell(k, row.get(f'first_{k}_error')) for k in FIRST_KEYS]
        lines.append(f'| {row["recording"]} | ' + ' | '.join(cells) + ' |')
    return lines + ['', 'The estimate a range engineer first acts on (the first estimate status '
                    'that carries numbers), before the refinement the tables above show.', '']


def _inflation_lines(rows: List[dict]) -> List[str]:
    """Return the lines of the inflation law's coefficients: estimate, truth, error."""
    lines = ['### The inflation law S·C = b0 + b1 τ⁶ (Eq. 18), final estimate', '',
             '| recording | b0 (m²) | truth b0 (m²) | b1 (m²/s⁶) | truth b1 (m²/s⁶) | error b0 | '
             'error b1 |', '|---|' + '---:|' * 6]
    for row in rows:
        cells = []
        for key in INFLATION_KEYS:
            cells += [number(row.get(key)), number(row.get(f'truth_{key}'))]
        cells += [_percent(row.get(f'{key}_error')) for key in INFLATION_KEYS]
        lines.append(f'| {row["recording"]} | ' + ' | '.join(cells) + ' |')
    return lines + ['', 'τ: time since line stretch; truth: the simulator\'s inflation law, '
                    'from the recording.', '']


def _fit_lines(rows: List[dict]) -> List[str]:
    """Return the lines of the whole-record fit beside the online final estimate."""
    labels = {'c_init': 'C_init', 'beta': 'β', 'v_i': 'V_i (m/s)', 't_f': 't_f (s)'}
    lines = ['### The whole-record fit beside the online estimate', '',
             '| recording | ' + ' | '.join(f'{labels[k]}: fit ± 1σ | online' for k in FIT_KEYS)
             + ' | ' + ' | '.join(_error_label(labels[k], k) + ': fit / online'
                                  for k in FIT_KEYS) + ' |',
             '|---|' + '---:|' * (3 * len(FIT_KEYS))]
    for row in rows:
        if row.get('fit_failure'):
            lines.append(f'| {row["recording"]} | ' + _cell(f'no fit: {row["fit_failure"]}')
                         + ' |' * (3 * len(FIT_KEYS)))
            continue
        cells = []
        for key in FIT_KEYS:
            value, std = row.get(f'fit_{key}'), row.get(f'fit_{key}_std')
            cells += [number(value) + ('' if std is None else f' ± {number(std, 2)}'),
                      number(row.get(key) if key != 't_f' else row.get('t_f'))]
        cells += [f'{_error_cell(key, row.get(f"fit_{key}_error"))} / '
                  f'{_error_cell(key, row.get(f"{key}_error"))}' for key in FIT_KEYS]
        lines.append(f'| {row["recording"]} | ' + ' | '.join(cells) + ' |')
    return lines + ['', 'fit: `decel-drag fit`, the whole recording fitted at once (speed, sensor '
                    'lag, load scale, inflation, drag law, riser), ± its bootstrap 1σ; online: '
                    'the final (refined) estimate of the tables above.', '']


#: figure name -> caption in report.md
CAPTIONS = {'riser_force': 'riser force per unit payload weight', 'speed': 'speed',
            'drag_function': 'drag function C(t) after inflation',
            'forecast_error': 'forecast error',
            'opening': 'opening load predicted during the inflation'}


def report_markdown(results: List[dict], table: str, out_dir: Path) -> str:
    """``report.md``: counts, the embedded table, then each recording's figures and notes."""
    rows = [r['row'] for r in results]
    counts = {s: sum(r['status'] == s for r in rows) for s in (OK, NO_ESTIMATE, FAILED)}
    lines = ['# Decelerating parachute drops: report', '',
             f'{len(rows)} recording(s): {counts[OK]} estimated, {counts[NO_ESTIMATE]} without a '
             f'post-inflation estimate, {counts[FAILED]} failed. Written by `decel-drag report`; '
             'the model is Potvin et al., "New Model of Decelerating Bluff-Body Drag".', '',
             table, '']
    for r in results:
        row = r['row']
        params = f' with `{r["params_file"]}`' if r.get('params_file') else ''
        lines += [f'## {row["recording"]}', '', f'`{row["path"]}`{params}: **{row["status"]}**'
                  + (f': {row["reason"]}' if row.get('reason') else ''), '']
        if r['checks']:
            lines += ['validity checks: '
                      + ', '.join(f'{k} {v}' for k, v in r['checks'].items()), '']
        lines += ([f'- warning: {w}' for w in r['warnings']]
                  + [f'- figures: {n}' for n in r['notes']])
        if r['warnings'] or r['notes']:
            lines.append('')
        for key, path in r['figures'].items():
            link = Path(path).relative_to(out_dir).as_posix()
            lines += [f'![{CAPTIONS.get(key, key)}]({link})', '']
    return '\n'.join(lines)


def add_arguments(parser) -> None:
    """``decel-drag report BAG... -o DIR [--jobs N] [--quiet] [--config-dir DIR] [--fit]``."""
    parser.add_argument('bags', nargs='+', metavar='BAG',
                        help='MCAP drop recordings (or folders of them)')
    parser.add_argument('-o', '--output', required=True,
                        metavar='DIR', help='report folder (created)')
    parser.add_argument('-j', '--jobs', type=int, default=1,
                        help='recordings processed in parallel (default 1; 0: one per CPU)')
    parser.add_argument('-q', '--quiet', action='store_true', help='no progress bar on stderr')
    add_fit_option(parser, 'each recording')
    parser.add_argument('--config-dir', metavar='DIR',
                        help='replay NAME.mcap with the params file DIR/NAME.yaml where there is '
                             'one (e.g. config: the bundled drops)')


def run(args) -> int:
    """
    Write the report; prints the path of ``report.md``.

    0 if any recording was replayed, else 1.
    """
    from ..errors import CliError
    replicates = asked_replicates(args)
    try:
        report = build_report(args.bags, args.output, jobs=args.jobs, progress=not args.quiet,
                              config_dir=args.config_dir, fit_replicates=replicates)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    for r in report.results:
        if r['row']['status'] == FAILED:
            print(f'decel-drag report: {r["row"]["recording"]}: failed: {r["row"]["reason"]}',
                  file=sys.stderr)
    print(report.index)
    return 0 if report.count(FAILED) < len(report.results) else 1
