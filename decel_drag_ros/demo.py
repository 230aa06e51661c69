"""``decel-drag demo``: replay the bundled drops, print each estimate beside its truth and the
paper's Table 3 row, then write the report.

Run by ``make demo`` from the repository root (the recordings are in ``bags/``).
"""
import sys
from pathlib import Path

from .bag import RecordingError
from .presets import PRESETS
from .replay import format_summary, replay_recording
from .report import TABLE3_COLUMNS, write_report


def _cell(value) -> str:
    return f'{value:8.3f}' if isinstance(value, (int, float)) else f'{"-":>8s}'


def table3_lines(name: str, summary: dict, truth: dict) -> list:
    """The drop's Table 3 row: paper, recording truth, live estimate."""
    paper = PRESETS[name].paper if name in PRESETS else {}
    lines = [f'  {"Table 3":20s} {"paper":>8s} {"truth":>8s} {"estimate":>8s}']
    for label, key, of in TABLE3_COLUMNS:
        lines.append(
            f'  {label:20s} {_cell(paper.get(key))} {_cell(of(truth or {}))} {_cell(of(summary))}')
    return lines


def add_arguments(parser) -> None:
    """``decel-drag demo [--bags DIR] [--report DIR]``."""
    parser.add_argument('--bags', default='bags', help='folder of drop recordings (default: bags)')
    parser.add_argument('--report', default='out/report',
                        help='where to write the report (default: out/report); "" to skip')


def run(args) -> int:
    """Replay every recording in ``args.bags``; returns 0, or 2 when there is none."""
    from .errors import CliError
    bags = sorted(Path(args.bags).glob('*.mcap'))
    if not bags:
        raise CliError(f'no recordings (*.mcap) in {args.bags}')
    for path in bags:
        try:
            result = replay_recording(path)
        except (RecordingError, ValueError) as exc:
            print(f'{path.name}: failed: {exc}')
            continue
        print(format_summary(result))
        print('\n'.join(table3_lines(path.stem, result.summary, result.truth)))
        print()
    if args.report:
        index = write_report(bags, args.report, jobs=0)
        print(f'report: {index}')
    sys.stdout.flush()
    return 0
