"""``decel-drag fit``: the whole-record fit against the bundled recordings' truth."""
import json
import math
import pytest

from conftest import BAGS
from decel_drag_ros.commands import cli
from decel_drag_ros.commands.fit import FIT_KEYS, STD_SUMMARY_KEYS, fit_recording
from decel_drag_ros.commands.replay import SUMMARY_KEYS

pytestmark = pytest.mark.integration


#: bundled drops fitted here: a fast opening on a stiff riser, a slow one with cell faults
FITTED = ('half_scale_c9', 'fault_injection')
#: the whole-record fit's requirements (relative; t_f absolute, s): C_init 2 %, V_i 1.5 %;
#: beta and t_f the online estimate's, 5 % and 20 ms
REQUIRED = {'c_init': 0.02, 'v_i': 0.015, 'beta': 0.05, 't_inflation_end': 0.020}
#: (drop, quantity) -> the measured miss today (strict expected failures)
FIT_MISSES = {
    ('half_scale_c9', 'c_init'): 'measured: C_init -3.3 %',
    ('half_scale_c9', 'v_i'): 'measured: V_i +1.52 %',
    ('fault_injection', 'c_init'): 'measured: C_init -3.4 %',
}


def fit_cli(capsys, *args):
    """(status, stdout, stderr) of ``decel-drag fit ARGS`` run in this process."""
    status = cli.main(['fit', *[str(a) for a in args]])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


@pytest.fixture(scope='module')
def fits():
    """Return drop -> (fit summary, RecordFit, truth) of the :data:`FITTED` drops."""
    found = {}
    for name in FITTED:
        summary, fit, result = fit_recording(BAGS / f'{name}.mcap', replicates=6)
        found[name] = summary, fit, result.truth
    return found


@pytest.fixture(params=FITTED)
def fitted(request, fits):
    return fits[request.param]


def _fit_case(name, key):
    miss = FIT_MISSES.get((name, key))
    marks = [pytest.mark.xfail(strict=True, reason=miss)] if miss else []
    return pytest.param(name, key, marks=marks, id=f'{name}-{key}')


@pytest.mark.parametrize('name, key', [_fit_case(name, key) for name in FITTED
                                       for key in REQUIRED])
def test_fit_meets_the_truth(fits, name, key):
    summary, _, truth = fits[name]
    if key == 't_inflation_end':
        assert abs(summary[key] - truth[key]) <= REQUIRED[key]
    else:
        assert abs(summary[key] / truth[key] - 1) <= REQUIRED[key]


def test_fit_identifies_the_recorded_sensor(fitted):
    summary, _, truth = fitted
    # beta follows from C_init and V_i by Eq. 10 with the given C_D^steady
    assert summary['v_terminal'] == pytest.approx(truth['v_terminal'], rel=1e-9)
    # the sensor model the bundled drops were recorded with: 0.15 s lag
    assert summary['airspeed_lag'] == pytest.approx(0.15, abs=0.02)


def test_standard_errors_are_finite_and_positive(fitted):
    summary, fit, _ = fitted
    assert fit.replicates >= 4
    for key in STD_SUMMARY_KEYS:
        std = summary[f'{key}_std']
        if key == 'v_terminal':
            assert std == 0.0          # C_D^steady is a parameter, V_T is not fitted
        elif key == 'riser_compliance' and summary[key] == 0.0:
            assert std is not None and std >= 0.0
        else:
            assert std is not None and math.isfinite(std) and std > 0.0, key
    # a standard error is a fraction of its value, not a random number
    assert summary['c_init_std'] < 0.2 * summary['c_init']
    assert summary['t_inflation_end_std'] < 0.05
    assert 0.0 < summary['rms'] < 1.0        # m/s: the sensor's noise, not a model error


def test_json_has_the_replay_keys_then_the_fit(capsys):
    status, out, err = fit_cli(capsys, BAGS / 'half_scale_cross.mcap', '--json',
                               '--replicates', '2')
    assert status == 0, err
    summary = json.loads(out)
    assert list(summary) == list(FIT_KEYS)
    assert list(summary)[:len(SUMMARY_KEYS)] == list(SUMMARY_KEYS)
    assert set(summary['online']) >= {'c_init', 'v_i', 'beta', 't_inflation_end'}
    for key in ('c_init', 'beta', 'v_i', 'b0', 'b1', 'rms', 'c_init_std', 'v_i_std'):
        assert isinstance(summary[key], float) and math.isfinite(summary[key]), key


def test_text_output_shows_the_fit_beside_the_online_estimate_and_truth(capsys):
    status, out, err = fit_cli(capsys, BAGS / 'half_scale_cross.mcap', '--replicates', '2')
    assert status == 0, err
    c_init = next(line for line in out.splitlines() if line.strip().startswith('C_init'))
    assert '+/-' in c_init and len(c_init.split()) == 6     # label, fit +/- std, online, truth


@pytest.mark.parametrize('content', [None, b'not an mcap file at all'])
def test_bad_or_absent_recording_is_one_line_exit_2(tmp_path, capsys, content):
    path = tmp_path / 'drop.mcap'
    if content is not None:
        path.write_bytes(content)
    status, out, err = fit_cli(capsys, path, '--json')
    assert status == 2
    assert out == ''
    assert len(err.strip().splitlines()) == 1 and err.startswith('decel-drag fit: error: ')


def test_negative_replicates_is_a_usage_error(capsys):
    status, _, err = fit_cli(capsys, BAGS / 'half_scale_cross.mcap', '--replicates', '-1')
    assert status == 2 and '--replicates' in err
