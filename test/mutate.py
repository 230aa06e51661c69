#!/usr/bin/env python3
"""
Mutation check: whether the test suite notices realistic errors in the physics and estimates.

Each mutation is a small text substitution in one file of ``decel_drag_ros/``, applied on a
scratch copy of the package and the tests (the working tree is never touched). A chosen fast
subset of the tests then runs against the mutated copy (``PYTHONPATH`` pointing at it); the
mutation is *caught* when at least one test fails, *NOT caught* when they all pass.

Every mutation finds its place by a regular expression on one stable line (its anchor). An
anchor that matches nothing, or more than one place, is a failure of this tool (the source has
moved under it: update the anchor), never counted as a caught mutation.

Exit status: 0 if every mutation is caught, 1 if any survives, 2 if the tool itself failed (an
anchor not found or ambiguous, a mutation that changes nothing, or the unmutated subset not
passing).

Usage (from the repository root; ``make mutate`` does this with the venv)::

    python test/mutate.py                 # every mutation, in parallel
    python test/mutate.py --list          # names and descriptions
    python test/mutate.py --only NAME     # one mutation (repeatable)
    python test/mutate.py --keep          # keep the scratch copies (their path is printed)

docs/mutations.md lists the mutations and how to add one.
"""
import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
#: copied into each scratch tree (and mutated there); everything else at the root is linked
COPIED = ('decel_drag_ros', 'test')
#: never linked into a scratch tree
SKIPPED = ('.git', '.venv', 'build', 'install', 'log', 'out', '.pytest_cache')

#: the fast subset of the suite each mutation runs against (no colcon build, no live DDS)
TESTS = (
    'unit/test_physics_references.py',
    'unit/test_model.py',
    'unit/test_model_properties.py',
    'unit/test_forecast.py',
    'unit/test_inflation.py',
    'unit/test_trajectory.py',
    'unit/test_identification.py',
    'unit/test_estimator.py',
    'integration/test_replay.py',
    'integration/test_truth_paths.py',
)
#: per-mutation limit on the test run, s
TIMEOUT = 900


@dataclass(frozen=True)
class Mutation:
    """
    One substitution.

    In ``path`` (relative to the repository), the single match of ``anchor`` (a regex, multi-line
    mode) is replaced by ``replacement`` (``re.sub`` syntax).
    """

    name: str
    path: str
    anchor: str
    replacement: str
    description: str


MUTATIONS = (
    Mutation(
        'forecast_drops_added_mass', 'decel_drag_ros/physics/forecast.py',
        r'^(\s*self\.inv_total_mass\s*=\s*1\.0\s*/\s*)'
        r'\(drop\.payload_mass\s*\+\s*rho\s*\*\s*drop\.chute_air_volume\)',
        r'\g<1>drop.payload_mass',
        'Eq. 20 without the added air mass: the forecast integrates m dV/dt instead of '
        '(m + rho v_chute) dV/dt'),
    Mutation(
        'identification_b0_plus_10pct', 'decel_drag_ros/estimation/identification.py',
        r'\bb0=float\(b0\)',
        r'b0=1.1 * float(b0)',
        'the identified drag area at line stretch b0 (Eq. 18) reported 10 % high'),
    Mutation(
        'identification_b1_plus_10pct', 'decel_drag_ros/estimation/identification.py',
        r'\bb1=float\(b1\)',
        r'b1=1.1 * float(b1)',
        'the identified t^6 growth rate b1 (Eq. 18) reported 10 % high'),
    Mutation(
        'estimator_delta_i_plus_10pct', 'decel_drag_ros/estimation/drag_law.py',
        r'^(\s*return\s+)(model\.acceleration_modulus\(drop\.canopy_diameter, a_i, v_i\))',
        r'\g<1>1.1 * \g<2>',
        "the estimator's acceleration modulus delta(t_i) (Eq. 6 at t_i) 10 % high"),
    Mutation(
        'replay_v_i_plus_5pct', 'decel_drag_ros/commands/replay.py',
        r"^(\s*'v_i':\s*)_number\(estimate\.v_i\)",
        r'\g<1>_number(None if estimate.v_i is None else 1.05 * estimate.v_i)',
        "replay's summary reports V_i 5 % high (the requirement is 3 %)"),
    Mutation(
        'replay_beta_plus_10pct', 'decel_drag_ros/commands/replay.py',
        r"^(\s*'beta':\s*)_number\(estimate\.beta\)",
        r'\g<1>_number(None if estimate.beta is None else 1.1 * estimate.beta)',
        "replay's summary reports beta 10 % high (the requirement is 5 %)"),
    Mutation(
        'model_beta_exponent_plus_3pct', 'decel_drag_ros/physics/model.py',
        r'^(\s*return _out\()(2\.0 \+ np\.log\(np\.asarray\(c_init\) / cd\)'
        r' / np\.log\(np\.asarray\(v_i\) / v_t\))\)',
        r'\g<1>1.03 * (\g<2>))',
        'Eq. 10 beta 3 % high (model.beta_exponent)'),
    Mutation(
        'model_terminal_speed_plus_3pct', 'decel_drag_ros/physics/model.py',
        r'^(\s*return _out\()(np\.sqrt\(2\.0 \* m \* g / \(rho \* s \* cd\)\))\)',
        r'\g<1>1.03 * \g<2>)',
        'V_T 3 % high (model.terminal_speed)'),
)


class AnchorError(Exception):
    """The anchor of a mutation matches nothing, or more than one place, or changes nothing."""


def apply(mutation: Mutation, root: Path) -> str:
    """Apply ``mutation`` to the tree at ``root``; return the mutated line (for the report)."""
    path = root / mutation.path
    if not path.is_file():
        raise AnchorError(f'{mutation.path} does not exist')
    text = path.read_text()
    matches = list(re.finditer(mutation.anchor, text, flags=re.MULTILINE))
    if not matches:
        raise AnchorError(f'anchor not found in {mutation.path}: /{mutation.anchor}/')
    if len(matches) > 1:
        lines = [text.count('\n', 0, m.start()) + 1 for m in matches]
        raise AnchorError(f'anchor ambiguous in {mutation.path} (lines {lines}): '
                          f'/{mutation.anchor}/')
    match = matches[0]
    new = match.expand(mutation.replacement)
    if new == match.group(0):
        raise AnchorError(f'the substitution changes nothing in {mutation.path}')
    mutated = text[:match.start()] + new + text[match.end():]
    path.write_text(mutated)
    start = mutated.rfind('\n', 0, match.start()) + 1
    end = mutated.find('\n', match.start() + len(new))
    line_no = text.count('\n', 0, match.start()) + 1
    return f'{mutation.path}:{line_no}: {mutated[start:end if end >= 0 else None].strip()}'


def scratch_tree(base: Path, name: str) -> Path:
    """Return a copy of the package and tests under ``base/name``, the rest linked."""
    root = base / name
    root.mkdir()
    ignore = shutil.ignore_patterns('__pycache__', '*.pyc', '.pytest_cache', '.hypothesis')
    for entry in REPO.iterdir():
        if entry.name in COPIED:
            shutil.copytree(entry, root / entry.name, ignore=ignore)
        elif entry.name not in SKIPPED:
            (root / entry.name).symlink_to(entry)
    return root


def run_tests(root: Path, tests, deselect=(), stop_first=True, timeout=TIMEOUT):
    """
    Run ``tests`` against the tree at ``root`` (without the ``deselect`` node ids).

    Returns ``(passed, failing node ids, output tail, seconds)``; with ``stop_first`` the run
    stops at the first failure (enough to call a mutation caught).
    """
    env = dict(os.environ, PYTHONPATH=str(root), PYTHONDONTWRITEBYTECODE='1',
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env.pop('HYPOTHESIS_PROFILE', None)      # the suite's deterministic profile
    cmd = [sys.executable, '-m', 'pytest', '-q', '-rfE', '-p', 'no:cacheprovider', *tests]
    if stop_first:
        cmd.insert(3, '-x')
    for node in deselect:
        # pytest reports ids relative to test/ but matches --deselect against its rootdir's
        cmd += ['--deselect', node, '--deselect', f'test/{node}']
    start = time.monotonic()
    try:
        proc = subprocess.run(cmd, cwd=root / 'test', env=env, capture_output=True, text=True,
                              timeout=timeout)
    except subprocess.TimeoutExpired:
        return False, [], f'timed out after {timeout} s', time.monotonic() - start
    elapsed = time.monotonic() - start
    failed = re.findall(r'^(?:FAILED|ERROR) (\S+)', proc.stdout, flags=re.MULTILINE)
    tail = ' '.join((proc.stdout + proc.stderr).strip().splitlines()[-1:])
    return proc.returncode == 0, failed, tail, elapsed


def check_isolation(root: Path):
    """Check that the tests import the scratch tree's package (not the installed one)."""
    env = dict(os.environ, PYTHONPATH=str(root))
    out = subprocess.run([sys.executable, '-c',
                          'import decel_drag_ros; print(decel_drag_ros.__file__)'],
                         cwd=root / 'test', env=env, capture_output=True, text=True)
    where = out.stdout.strip()
    if not where.startswith(str(root)):
        raise RuntimeError(f'the tests would import decel_drag_ros from {where or out.stderr!r}, '
                           f'not from the scratch copy {root}')


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().split('\n\n')[0])
    parser.add_argument('--list', action='store_true', help='list the mutations and exit')
    parser.add_argument('--only', action='append', metavar='NAME',
                        help='run only this mutation (repeatable)')
    parser.add_argument('--tests', nargs='+', default=list(TESTS), metavar='FILE',
                        help='test files (relative to test/) to run against each mutation')
    parser.add_argument('--jobs', type=int, default=min(len(MUTATIONS) + 1, os.cpu_count() or 1),
                        help='mutations run in parallel')
    parser.add_argument('--keep', action='store_true', help='keep the scratch trees')
    args = parser.parse_args(argv)

    if args.list:
        for m in MUTATIONS:
            print(f'{m.name:34s} {m.path:32s} {m.description}')
        return 0
    chosen = list(MUTATIONS)
    if args.only:
        unknown = sorted(set(args.only) - {m.name for m in MUTATIONS})
        if unknown:
            parser.error(f'unknown mutation(s): {", ".join(unknown)}')
        chosen = [m for m in MUTATIONS if m.name in args.only]

    base = Path(tempfile.mkdtemp(prefix='decel-drag-mutate-'))
    status = 0
    try:
        # every anchor first: a moved anchor is reported before any slow test run
        trees, mutated_lines, tool_errors = {}, {}, {}
        for m in chosen:
            root = scratch_tree(base, m.name)
            try:
                mutated_lines[m.name] = apply(m, root)
                trees[m.name] = root
            except AnchorError as exc:
                tool_errors[m.name] = str(exc)
        baseline = scratch_tree(base, 'unmutated')
        check_isolation(baseline)
        print(f'mutation check: {len(chosen)} mutation(s), tests: {" ".join(args.tests)}')
        print(f'scratch trees in {base}', flush=True)
        # the unmutated run first: a test that fails without any mutation proves nothing about
        # one, so it is left out of the mutated runs (and the check as a whole fails)
        ok, broken, tail, elapsed = run_tests(baseline, args.tests, stop_first=False)
        if ok:
            print(f'unmutated: the tests pass ({elapsed:.0f} s)')
        else:
            status = 2
            if not broken:
                print(f'TOOL FAILURE  the unmutated tests do not run: {tail}')
                return status
            print(f'TOOL FAILURE  {len(broken)} test(s) fail unmutated; left out of the mutated '
                  f'runs:')
            for node in broken:
                print(f'    {node}')
        with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            futures = {name: pool.submit(run_tests, root, args.tests, broken)
                       for name, root in trees.items()}
            results = {name: f.result() for name, f in futures.items()}

        survivors = []
        for m in chosen:
            if m.name in tool_errors:
                print(f'TOOL FAILURE  {m.name}: {tool_errors[m.name]}')
                status = 2
                continue
            passed, failed, tail, elapsed = results[m.name]
            print(f'  {mutated_lines[m.name]}')
            if passed:
                survivors.append(m.name)
                print(f'NOT caught    {m.name} ({elapsed:.0f} s): {m.description}')
            else:
                by = failed[0] if failed else tail
                print(f'caught        {m.name} ({elapsed:.0f} s) by {by}')
        caught = len(chosen) - len(survivors) - len(tool_errors)
        print(f'{caught} caught, {len(survivors)} NOT caught, {len(tool_errors)} anchor failures'
              f' of {len(chosen)} mutations')
        if survivors and status == 0:
            status = 1
    finally:
        if args.keep:
            print(f'kept {base}')
        else:
            shutil.rmtree(base, ignore_errors=True)
    return status


if __name__ == '__main__':
    sys.exit(main())
