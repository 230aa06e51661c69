"""
decel-drag bench: the smoke run (tiny sizes, every result key finite) and its pure helpers.

The benchmark is a measurement, not a timed test: nothing here asserts a speed.
"""
import json
import math
import os
import subprocess
import sys
from types import SimpleNamespace

import pytest

from conftest import BAGS
from decel_drag_ros.recording.bag import Recording
from decel_drag_ros.bench.bench import KEYS
from decel_drag_ros.bench.bench_live import search_max_rate
from decel_drag_ros.bench.bench_offline import looped_recording, scaling_exponent
from decel_drag_ros.bench.bench_publisher import load_input_stream
from decel_drag_ros.recording.cdr import decode_stamped6

pytestmark = pytest.mark.system

BAG = BAGS / 'half_scale_c9.mcap'


def test_scaling_exponent_recovers_a_power_law():
    factors = [1, 10, 100]
    assert scaling_exponent(factors, [0.3 * f ** 1.0 for f in factors]) == pytest.approx(1.0)
    assert scaling_exponent(factors, [0.02 * f ** 1.5 for f in factors]) == pytest.approx(1.5)
    # a fixed start-up cost on top of linear work bends the fit below 1
    assert scaling_exponent(factors, [1.0 + 0.1 * f for f in factors]) < 0.9
    with pytest.raises(ValueError, match='distinct'):
        scaling_exponent([10, 10], [1.0, 1.0])


def test_search_doubles_then_bisects_to_the_limit():
    tried = []

    def trial(rate):  # a subscriber that keeps up to 5000 msg/s
        tried.append(rate)
        return SimpleNamespace(lossless=rate <= 5000.0, achieved=rate)

    assert search_max_rate(trial, start=2000.0, cap=64000.0, bisections=3, attempts=1) == 5000.0
    assert tried == [2000.0, 4000.0, 8000.0, 6000.0, 5000.0, 5500.0]
    tried.clear()
    assert search_max_rate(trial, start=1000.0, cap=3000.0, bisections=3) == 2000.0  # capped
    assert tried == [1000.0, 2000.0]
    tried.clear()
    assert search_max_rate(trial, start=8000.0, cap=8000.0, bisections=1) == 4000.0  # from 0 up
    assert tried == [8000.0, 8000.0, 4000.0]        # a lossy rate is tried twice before it counts
    never = SimpleNamespace(lossless=False, achieved=1.0)
    assert search_max_rate(lambda r: never, 1000.0, 8000.0, 2) == 0.0


def test_search_is_not_ended_by_one_stall():
    def stalling_once():
        stalls = iter([True])                         # the first trial at 8000 hits a stall

        def trial(rate):
            stalled = rate == 8000.0 and next(stalls, False)
            return SimpleNamespace(lossless=rate <= 10000.0 and not stalled, achieved=rate)
        return trial

    assert search_max_rate(stalling_once(), start=4000.0, cap=16000.0, bisections=1) == 8000.0
    assert search_max_rate(stalling_once(), start=4000.0, cap=16000.0, bisections=1,
                           attempts=1) == 6000.0


def test_looped_recording_shifts_every_pass_forward(tmp_path):
    stream = load_input_stream(BAG)
    source = Recording(BAG)
    inputs = sum(n for t, n in source.message_counts().items() if not t.startswith('/truth/'))
    assert len(stream.entries) == inputs
    assert 2000 < stream.natural_rate < 2100     # 4 cells x 500 Hz + 50 Hz airspeed

    path = tmp_path / 'looped.mcap'
    assert looped_recording(stream, 3, path, source.metadata['drop']) == 3 * inputs
    looped = Recording(path)
    assert looped.metadata['drop'] == source.metadata['drop']
    stamps = [decode_stamped6(m.data)[0] for m in looped.messages(['/drop/riser_load/r0'])]
    per_pass = len(stamps) // 3
    assert len(stamps) == 3 * per_pass
    assert all(b > a for a, b in zip(stamps, stamps[1:]))      # time never goes backwards
    period = stream.period_ns * 1e-9
    for j in (1, 2):
        assert stamps[j * per_pass] - stamps[0] == pytest.approx(j * period, abs=1e-6)


def test_quick_bench_prints_every_key_finite():
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    out = subprocess.run([sys.executable, '-m', 'decel_drag_ros.commands.cli', 'bench', '--quick',
                          '--json', '--bag', str(BAG), '--scaling', '1,2'],
                         capture_output=True, text=True, env=env, timeout=150)
    assert out.returncode == 0, out.stderr[-2000:]
    result = json.loads(out.stdout)          # --json: nothing but the object on stdout
    assert list(result) == list(KEYS)
    for key in KEYS:
        if key == 'replay_scaling':
            assert [s['factor'] for s in result[key]] == [1, 2]
            assert all(math.isfinite(s['seconds']) and s['seconds'] > 0 for s in result[key])
        else:
            assert isinstance(result[key], float) and math.isfinite(result[key]), key
    assert result['node_max_lossless_hz'] > 0 and result['rclpy_raw_max_hz'] > 0
    assert result['forecast_max_rel_error'] < 1e-3
    assert result['replay_vs_raw'] == pytest.approx(
        result['replay_msgs_per_s'] / result['mcap_raw_msgs_per_s'])


def test_bad_options_are_one_line_errors(tmp_path):
    out = subprocess.run([sys.executable, '-m', 'decel_drag_ros.commands.cli', 'bench',
                          '--bag', str(tmp_path / 'none.mcap')], capture_output=True, text=True)
    assert out.returncode == 2
    assert 'no recording' in out.stderr and 'Traceback' not in out.stderr
    out = subprocess.run([sys.executable, '-m', 'decel_drag_ros.commands.cli', 'bench',
                          '--scaling', '10'], capture_output=True, text=True)
    assert out.returncode == 2 and 'two distinct factors' in out.stderr
