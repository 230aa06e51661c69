"""
``decel-drag demo``.

Replay the bundled drops, print each estimate beside its truth and the paper's Table 3 row, then
write the report.

Run by ``make demo`` from the repository root (the recordings are in ``bags/``, their params
files in ``config/``: ``NAME.mcap`` is replayed with ``config/NAME.yaml`` where there is one,
which gives the IMU + GNSS drop its wind).
"""
import sys
from pathlib import Path

from ..recording.bag import RecordingError
from ..ros.parameters import load_params_file
from ..sim.presets import PRESETS
from .replay import format_summary, replay_recording
from .report import TABLE3_COLUMNS, params_files, write_report


def _cell(value) -> str:
    return f'{value:8.3f}' if isinstance(value, (int, float)) else f'{"-":>8s}'


def table3_lines(name: str, summary: dict, truth: dict) -> list:
    """Return the drop's Table 3 row: paper, recording truth, live estimate."""
    paper = PRESETS[name].paper if name in PRESETS else {}
    lines = [f'  {"Table 3":20s} {"paper":>8s} {"truth":>8s} {"estimate":>8s}']
    for label, key, of in TABLE3_COLUMNS:
        lines.append(
            f'  {label:20s} {_cell(paper.get(key))} {_cell(of(truth or {}))} {_cell(of(summary))}')
    return lines


def add_arguments(parser) -> None:
    """``decel-drag demo [--bags DIR] [--config-dir DIR] [--report DIR]``."""
    parser.add_argument('--bags', default='bags', help='folder of drop recordings (default: bags)')
    parser.add_argument('--config-dir', default='config', metavar='DIR',
                        help='folder of params files: NAME.mcap is replayed with DIR/NAME.yaml '
                             'where there is one (default: config; "" for none)')
    parser.add_argument('--report', default='out/report',
                        help='where to write the report (default: out/report); "" to skip')


def run(args) -> int:
    """Replay every recording in ``args.bags``; returns 0, or 2 when there is none."""
    from ..errors import CliError
    bags = sorted(Path(args.bags).glob('*.mcap'))
    if not bags:
        raise CliError(f'no recordings (*.mcap) in {args.bags}')
    for path, params in zip(bags, params_files(bags, args.config_dir)):
        try:
            result = replay_recording(path, load_params_file(params) if params else None)
        except (RecordingError, ValueError) as exc:
            print(f'{path.name}: failed: {exc}')
            continue
        print(format_summary(result))
        print('\n'.join(table3_lines(path.stem, result.summary, result.truth)))
        print()
    if args.report:
        index = write_report(bags, args.report, jobs=0, config_dir=args.config_dir)
        print(f'report: {index}')
    sys.stdout.flush()
    return 0
