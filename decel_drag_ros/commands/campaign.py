"""
Campaigns: simulated drops drawn across real test drops' variability, and the accuracy there.

The drops come from ``decel-drag simulate --campaign``; ``decel-drag campaign`` gives the
accuracy distribution of the estimator over them.

Generation (:func:`draw_values`, :func:`campaign_drop`, :func:`write_campaign`): drop k of a
campaign of seed S is drawn from a numpy Generator seeded by (S, k, attempt) only, so a drop
never depends on how many drops the campaign has; a draw whose simulation fails (the canopy
reaching V_T during inflation, a riser too soft for the drop, ...) is redrawn with the next
attempt. The ranges are :data:`RANGES`.

Scoring (:func:`score_result`, :func:`distribution`, :func:`run_campaign`): each recording is
replayed with :func:`decel_drag_ros.commands.replay.replay_recording`; the errors of the first
published estimate (``ReplayResult.first_estimate``) and of the final one
(``ReplayResult.estimate``) are measured against the recording's truth; :data:`METRICS` and
:data:`TARGETS` are the one table the text output, the JSON and the plot use.

No rclpy here: the replay imports only the ROS message packages.
"""
import json
import math
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np

from ..drop import STANDARD_GRAVITY, DropParameters
from ..physics import model

# ----------------------------------------------------------------------------- ranges

#: drawn quantity -> (low, high, distribution, unit, meaning). Distributions: 'uniform',
#: 'log' (log-uniform), 'int' (integers low..high inclusive), 'cell_rate' (70 % log-uniform in
#: 100-1000 Hz, 30 % log-uniform over the whole range), 'lag' (10 % exactly 0, else uniform),
#: 'kind' (round or cross, even odds), 'v_terminal' (uniform over [low + 2 x, low + 4 + 2 x],
#: x = log10(m / 10 kg) / 2: heavier payloads fall faster)
RANGES = {
    'kind': (0, 1, 'kind', '', 'canopy type: 0 round (S = pi D^2 / 4), 1 cross (S = cloth area)'),
    'payload_mass': (10.0, 1000.0, 'log', 'kg', 'total suspended mass m (payload and canopy)'),
    'air_density': (0.9, 1.25, 'uniform', 'kg/m^3', 'air density rho'),
    'v_terminal': (4.0, 10.0, 'v_terminal', 'm/s', 'terminal speed V_T'),
    'cd_round': (0.55, 1.0, 'uniform', '', 'C_D^steady of a round canopy (nominal area)'),
    'cd_cross': (0.7, 1.4, 'uniform', '', 'C_D^steady of a cross canopy (cloth area)'),
    'cross_arm_ratio': (0.3, 0.4, 'uniform', '', 'cross canopy: arm width / arm length (= D)'),
    'air_volume_fraction': (0.2, 1.0, 'uniform', '', 'v_chute / enclosed volume of 0.67 D'),
    'canopy_mass_fraction': (0.005, 0.04, 'uniform', '', 'canopy mass m_c / m'),
    'c_init_ratio': (0.9, 3.5, 'uniform', '', 'C_init / C_D^steady'),
    'b0_fraction': (0.01, 0.08, 'uniform', '', 'b0 / S (drag area at line stretch)'),
    'fill_constant': (3.0, 14.0, 'uniform', '', 'n = t_fill V_ls / D, V_ls speed at line stretch'),
    'release_speed': (30.0, 80.0, 'uniform', 'm/s', 'true airspeed at release'),
    'deployment_time': (0.2, 1.0, 'uniform', 's', 'release to line stretch'),
    'riser_frequency': (3.0, 100.0, 'log', 'Hz', 'riser natural frequency, bare canopy mass'),
    'riser_damping': (0.05, 0.7, 'uniform', '', 'riser damping ratio, bare canopy mass'),
    'riser_length_ratio': (0.6, 1.2, 'uniform', '', 'riser length / D'),
    'added_mass_ramp': (0.0, 0.03, 'uniform', 's', 'added air mass ramp after t_f'),
    'flutter_amplitude': (0.005, 0.03, 'uniform', '', 'relative drag flutter'),
    'cells': (1, 8, 'int', '', 'number of load cells'),
    'cell_rate': (20.0, 2000.0, 'cell_rate', 'Hz', 'load cell sample rate'),
    'cell_share_spread': (0.0, 0.3, 'uniform', '', 'cell mean shares 1 +- this, normalised'),
    'share_variation': (0.0, 0.1, 'uniform', '', 'relative slow drift of each cell share'),
    'cell_gain_sigma': (0.0, 0.02, 'uniform', '', 'per-cell gain error (1 sigma, relative)'),
    'cell_noise_fraction': (0.002, 0.01, 'uniform', '', 'cell noise, fraction of reading'),
    'cell_noise_floor_fraction': (0.0005, 0.003, 'uniform', '', 'cell noise floor / weight'),
    'airspeed_rate': (5.0, 100.0, 'log', 'Hz', 'airspeed sample rate'),
    'airspeed_lag': (0.0, 0.3, 'lag', 's', 'airspeed first-order lag'),
    'airspeed_noise': (0.05, 0.3, 'uniform', 'm/s', 'airspeed noise per component (1 sigma)'),
}
#: the band most real load cells sample in, drawn 70 % of the time
CELL_RATE_COMMON = (100.0, 1000.0)
#: attempts before a drop is given up
MAX_ATTEMPTS = 50
#: a draw whose riser stretches beyond this fraction of its length at the peak load is redrawn
#: (nylon breaks at 20-30 % elongation)
MAX_RISER_ELONGATION = 0.3
#: a campaign recording ends this long after the speed settles (within 0.5 % of V_T) ...
CAMPAIGN_SETTLE_TIME = 0.5
#: ... and lasts at least this long after t_f (the forecast is scored over 2 s)
CAMPAIGN_MIN_AFTER_INFLATION = 3.0


def draw_values(seed: int, k: int, attempt: int = 0) -> Dict[str, float]:
    """
    Return the drawn quantities (:data:`RANGES`) of drop ``k`` of campaign ``seed``.

    The draw is attempt number ``attempt`` of that drop.
    """
    rng = np.random.default_rng([int(seed), int(k), int(attempt)])
    out = {}
    for name, (low, high, kind, _, _) in RANGES.items():
        if kind == 'uniform':
            value = rng.uniform(low, high)
        elif kind == 'log':
            value = math.exp(rng.uniform(math.log(low), math.log(high)))
        elif kind == 'int':
            value = int(rng.integers(low, high + 1))
        elif kind == 'kind':
            value = int(rng.integers(0, 2))
        elif kind == 'cell_rate':
            lo, hi = CELL_RATE_COMMON if rng.uniform() < 0.7 else (low, high)
            value = math.exp(rng.uniform(math.log(lo), math.log(hi)))
        elif kind == 'lag':
            value = 0.0 if rng.uniform() < 0.1 else rng.uniform(low, high)
        elif kind == 'v_terminal':
            x = math.log10(out['payload_mass'] / 10.0) / 2.0
            value = rng.uniform(low + 2.0 * x, low + 4.0 + 2.0 * x)
        else:  # pragma: no cover - the table above is the only input
            raise AssertionError(kind)
        out[name] = float(value) if not isinstance(value, int) else value
    out['cell_shares'] = rng.uniform(1.0 - out['cell_share_spread'],
                                     1.0 + out['cell_share_spread'], out['cells']).tolist()
    out['simulation_seed'] = int(rng.integers(0, 2 ** 31))
    return out


def scenario_from_values(values: Dict[str, float], name: str):
    """
    Return the :class:`~decel_drag_ros.commands.simulate.DropScenario` of drawn ``values``.

    Returns
    -------
    (DropScenario, dict)
        The scenario and the derived quantities (S, D, C_D^steady, v_chute, canopy mass, b0,
        C_init, V_ls, fill time, ...) in SI units.

    """
    from dataclasses import replace
    from ..sim.presets import enclosed_volume
    from ..sim.simulator import (DT, KNOT, RHO_SEA_LEVEL, DropScenario, SensorModel,
                                 line_stretch_speed)
    v = values
    m, rho, v_t = v['payload_mass'], v['air_density'], v['v_terminal']
    cross = v['kind'] == 1
    cd = v['cd_cross'] if cross else v['cd_round']
    area = 2.0 * m * STANDARD_GRAVITY / (rho * cd * v_t ** 2)
    if cross:
        r = v['cross_arm_ratio']
        diameter = math.sqrt(area / (2.0 * r - r * r))
    else:
        diameter = math.sqrt(4.0 * area / math.pi)
    volume = v['air_volume_fraction'] * enclosed_volume(diameter)
    drop = DropParameters(payload_mass=m, canopy_area=area, canopy_diameter=diameter,
                          chute_air_volume=volume, cd_steady=cd, air_density=rho)
    weight = m * STANDARD_GRAVITY
    floor = v['cell_noise_floor_fraction'] * weight
    cells = tuple(f'r{j}' for j in range(v['cells']))
    sensors = SensorModel(cells=cells, cell_shares=tuple(v['cell_shares']),
                          cell_rate=v['cell_rate'], share_variation=v['share_variation'],
                          cell_gain_sigma=v['cell_gain_sigma'],
                          cell_noise_fraction=v['cell_noise_fraction'], cell_noise_floor=floor,
                          cell_offset_sigma=floor, cell_quantum=1e-4 * weight,
                          airspeed_rate=v['airspeed_rate'], airspeed_lag=v['airspeed_lag'],
                          airspeed_noise=v['airspeed_noise'])
    release_kias = v['release_speed'] / (KNOT * math.sqrt(RHO_SEA_LEVEL / rho))
    b0 = v['b0_fraction'] * area
    c_init = v['c_init_ratio'] * cd
    scenario = DropScenario(name=name, drop=drop, c_init=c_init, fill_time=1.0, b0=b0,
                            canopy_mass=v['canopy_mass_fraction'] * m, release_kias=release_kias,
                            deployment_time=v['deployment_time'],
                            riser_length=v['riser_length_ratio'] * diameter,
                            riser_frequency=v['riser_frequency'], riser_damping=v['riser_damping'],
                            flutter_amplitude=v['flutter_amplitude'],
                            added_mass_ramp=v['added_mass_ramp'], settle_time=CAMPAIGN_SETTLE_TIME,
                            min_after_inflation=CAMPAIGN_MIN_AFTER_INFLATION, sensors=sensors)
    v_ls = line_stretch_speed(scenario)
    # on the integration grid, so the drag law takes over exactly at t_f
    fill_time = max(1, math.ceil(v['fill_constant'] * diameter / v_ls / DT - 1e-9)) * DT
    scenario = replace(scenario, fill_time=fill_time)
    derived = {'canopy_area': area, 'canopy_diameter': diameter, 'cd_steady': cd,
               'chute_air_volume': volume, 'canopy_mass': scenario.canopy_mass, 'b0': b0,
               'c_init': c_init, 'line_stretch_speed': v_ls, 'fill_time': fill_time,
               'release_kias': release_kias, 'riser_length': scenario.riser_length}
    return scenario, derived


def riser_stiffness(scenario) -> float:
    """
    Return the simulated riser's stiffness k = mu (2 pi f)^2, N/m.

    (mu the reduced mass of payload and bare canopy).
    """
    m, m_c = scenario.drop.payload_mass, scenario.canopy_mass
    mu = (m - m_c) * m_c / m
    return mu * (2.0 * math.pi * scenario.riser_frequency) ** 2


def campaign_drop(seed: int, k: int):
    """
    Drop ``k`` of campaign ``seed``: the first attempt whose simulation succeeds.

    Returns
    -------
    (SimulatedDrop, dict)
        The simulated drop and its record for ``drop_NNN.json``: ``truth``, ``scenario`` (every
        drawn and derived value, SI units), ``campaign_seed``, ``index``, ``attempt``,
        ``rejected`` (the failed attempts' reasons).

    Raises
    ------
    RuntimeError
        No attempt of :data:`MAX_ATTEMPTS` simulated.

    """
    from ..sim.simulator import simulate_scenario
    rejected = []
    for attempt in range(MAX_ATTEMPTS):
        values = draw_values(seed, k, attempt)
        try:
            scenario, derived = scenario_from_values(values, f'drop_{k:03d}')
            sim = simulate_scenario(scenario, seed=values['simulation_seed'])
        except ValueError as exc:
            rejected.append(str(exc))
            continue
        elongation = (sim.truth['peak_riser_load'] / riser_stiffness(scenario)
                      / scenario.riser_length)
        if elongation > MAX_RISER_ELONGATION:
            rejected.append(f'the riser stretches {100 * elongation:.0f} % of its length at the '
                            f'peak load (> {100 * MAX_RISER_ELONGATION:g} %)')
            continue
        derived['riser_elongation'] = elongation
        record = {'truth': dict(sim.truth), 'scenario': {**values, **derived},
                  'campaign_seed': int(seed), 'index': int(k), 'attempt': attempt,
                  'rejected': rejected, 'sensors': _jsonable(asdict(scenario.sensors))}
        return sim, record
    raise RuntimeError(f'campaign seed {seed}, drop {k}: no simulation in {MAX_ATTEMPTS} attempts '
                       f'(last: {rejected[-1]})')


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value


def _line(k: int, record: dict, path: Path) -> str:
    t, s = record['truth'], record['scenario']
    return (f'{path.name}: m={s["payload_mass"]:.4g} kg V_T={t["v_terminal"]:.3g} m/s '
            f'C_init/C_D={t["c_init"] / t["cd_steady"]:.3g} '
            f'V_i/V_T={t["v_i"] / t["v_terminal"]:.3g} '
            f'beta={t["beta"]:.3g} riser {s["riser_frequency"]:.3g} Hz, {s["cells"]} x '
            f'{s["cell_rate"]:.0f} Hz cells, airspeed {s["airspeed_rate"]:.3g} Hz lag '
            f'{s["airspeed_lag"]:.3g} s'
            + (f' ({record["attempt"]} redrawn)' if record['attempt'] else ''))


def write_campaign(count: int, seed: int, directory, out=None) -> List[Path]:
    """
    Write drops 0 .. count-1 of campaign ``seed`` as ``drop_NNN.mcap`` and ``drop_NNN.json``.

    Prints one line per drop on ``out`` (default stderr). Returns the recordings' paths.
    """
    out = sys.stderr if out is None else out
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for k in range(count):
        sim, record = campaign_drop(seed, k)
        path = sim.write(directory / f'drop_{k:03d}.mcap')
        (directory / f'drop_{k:03d}.json').write_text(
            json.dumps(_jsonable(record), indent=1, allow_nan=False) + '\n', encoding='utf-8')
        paths.append(path)
        print(f'[{k + 1}/{count}] ' + _line(k, record, path), file=out, flush=True)
    return paths


# ----------------------------------------------------------------------------- scoring

def _rel(key):
    def f(est, truth, summary):
        value = getattr(est, key)
        return None if value is None or not truth.get(key) else 100.0 * (value / truth[key] - 1.0)
    return f


def _tf(est, truth, summary):
    t = est.t_inflation_end
    return None if t is None else 1000.0 * (float(t) - truth['t_inflation_end'])


def _delay(est, truth, summary):
    t = est.estimate_stamp
    return None if t is None else 1000.0 * (float(t) - truth['t_inflation_end'])


def _forecast_rms(est, truth, summary):
    rms, peak = summary.get('forecast_rms_error'), truth.get('peak_riser_load')
    return None if rms is None or not peak else 100.0 * rms / peak


#: metric -> (label, unit, error function (estimate, truth, summary) -> signed value or None,
#: whether the distribution is of |value| (else of the value itself)). The forecast RMS is that
#: of the first post-inflation forecast, the same for both estimates.
METRICS = {
    'c_init': ('C_init', '%', _rel('c_init'), True),
    'v_i': ('V_i', '%', _rel('v_i'), True),
    'beta': ('beta', '%', _rel('beta'), True),
    'v_terminal': ('V_T', '%', _rel('v_terminal'), True),
    't_f': ('t_f', 'ms', _tf, True),
    'delay': ('publication delay', 'ms', _delay, False),
    'forecast_rms': ('first-forecast RMS / peak load', '%', _forecast_rms, True),
}
#: target -> (metric or None, limit on |value| (value for 'delay'), bound every drop must meet
#: or None, description); scored with the first published estimate
TARGETS = {
    'estimate': (None, None, None, 'an estimate is published'),
    'delay': ('delay', 50.0, None, 'published <= 50 ms after the true t_f'),
    'c_init': ('c_init', 5.0, 10.0, 'C_init within 5 % (10 % on every drop)'),
    'v_i': ('v_i', 3.0, 6.0, 'V_i within 3 % (6 % on every drop)'),
    'beta': ('beta', 5.0, 10.0, 'beta within 5 % (10 % on every drop)'),
    't_f': ('t_f', 20.0, None, 't_f within 20 ms'),
    'forecast_rms': ('forecast_rms', 5.0, None,
                     'first-forecast RMS <= 5 % of the peak riser load'),
    'baselines': (None, None, None,
                  'first-forecast RMS below both baselines where |beta - 2| > 0.3'),
}
#: quantity -> (label, the estimate's field, its standard error's field, unit of the median
#: sigma: '%' of the value, or 'ms' for t_f): the calibration of the 1-sigma standard errors
CALIBRATION = {
    'c_init': ('C_init', 'c_init', 'c_init_std', '%'),
    'v_i': ('V_i', 'v_i', 'v_i_std', '%'),
    'beta': ('beta', 'beta', 'beta_std', '%'),
    't_f': ('t_f', 't_inflation_end', 't_inflation_end_std', 'ms'),
    'v_terminal': ('V_T', 'v_terminal', 'v_terminal_std', '%'),
}
#: an error within this many sigma counts as covered
COVERAGE_SIGMAS = 2.0
#: the validity range of V_i / V_T judged (truth values): the checks warn below, fail above
VALIDITY = (model.SPEED_RATIO_WARN, model.SPEED_RATIO_LIMIT)
#: |beta - 2| above which the forecast must beat the constant-coefficient baselines
BASELINE_BETA_MARGIN = 0.3
#: metrics of the whole-record fit (``--fit``) -> its target on |error| (%) or None
FIT_TARGETS = {'c_init': 2.0, 'v_i': 1.5, 'beta': None, 't_f': None}


def inside_validity(truth: Dict[str, float]) -> bool:
    """1.15 <= V_i / V_T < 4 with the truth values."""
    ratio = truth['v_i'] / truth['v_terminal']
    return VALIDITY[0] <= ratio < VALIDITY[1]


def _errors(est, truth, summary) -> Optional[Dict[str, Optional[float]]]:
    if est is None or est.c_init is None:
        return None
    return {key: _finite(f(est, truth, summary)) for key, (_, _, f, _) in METRICS.items()}


def _calibration(est, truth) -> Optional[Dict[str, Optional[dict]]]:
    """
    Return the calibration cells of one estimate against the truth (None without an estimate).

    Per :data:`CALIBRATION` quantity: ``{'within': |error| <= 2 sigma, 'sigma': sigma / value in
    % (t_f: sigma in ms), 'z': error / sigma}``, or None where the estimate has no sigma.
    """
    if est is None or est.c_init is None:
        return None
    out = {}
    for name, (_, key, std_key, unit) in CALIBRATION.items():
        value, std = getattr(est, key), getattr(est, std_key, None)
        if value is None or std is None or truth.get(key) is None:
            out[name] = None
            continue
        error = float(value) - float(truth[key])
        sigma = 1000.0 * std if unit == 'ms' else (100.0 * std / abs(value) if value else None)
        out[name] = {'within': abs(error) <= COVERAGE_SIGMAS * std, 'sigma': _finite(sigma),
                     'z': _finite(error / std) if std > 0.0 else None}
    return out


def band_coverage(first_forecast, measured_t, measured_load) -> Optional[float]:
    """
    Return the share of the measured load within the first forecast's riser-load band.

    The share of the measured total riser load samples in the scoring window (``replay``'s
    ``SCORE_WINDOW``, 2 s) after the first forecast that lie within its 5-95 % riser-load band
    (``riser_load_p05``, ``riser_load_p95``, linearly interpolated; held after the forecast's
    end), or None without a forecast or measurements.
    """
    from ..events import FORECAST_COLUMNS
    from .replay import SCORE_WINDOW as window
    if first_forecast is None or measured_t is None or not len(first_forecast.points):
        return None
    p = first_forecast.points
    t0 = float(p[0, 0])
    inside = (measured_t >= t0) & (measured_t <= t0 + window) & np.isfinite(measured_load)
    if inside.sum() < 2:
        return None
    t, y = measured_t[inside], measured_load[inside]
    lo, hi = (np.interp(t, p[:, 0], p[:, FORECAST_COLUMNS.index(c)])
              for c in ('riser_load_p05', 'riser_load_p95'))
    return float(np.mean((y >= lo) & (y <= hi)))


def _finite(value):
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def _targets(first: Optional[dict], truth, summary) -> Dict[str, bool]:
    met = {}
    for name, (metric, limit, _, _) in TARGETS.items():
        if name == 'estimate':
            met[name] = first is not None
        elif name == 'baselines':
            if abs(truth['beta'] - 2.0) <= BASELINE_BETA_MARGIN:
                met[name] = first is not None
            else:
                rms = summary.get('forecast_rms_error')
                steady = summary.get('baseline_steady_rms_error')
                cinit = summary.get('baseline_cinit_rms_error')
                met[name] = (first is not None and None not in (rms, steady, cinit)
                             and rms < steady and rms < cinit)
        else:
            value = None if first is None else first.get(metric)
            if value is None:
                met[name] = False
            elif name == 'delay':
                met[name] = value <= limit
            else:
                met[name] = abs(value) <= limit
    return met


def score_result(result, truth: Optional[Dict[str, float]] = None) -> dict:
    """
    One drop's row from a replay result.

    (or anything with ``truth``, ``first_estimate``, ``estimate`` and ``summary``).

    Returns
    -------
    dict
        ``first`` and ``final``: metric -> signed error (None without an estimate; % or ms,
        :data:`METRICS`); ``targets``: target -> met (:data:`TARGETS`, first estimate);
        ``meets_all``; ``within_bounds`` (the every-drop bounds); ``valid`` (inside the paper's
        validity); ``speed_ratio``.

    """
    truth = truth if truth is not None else result.truth
    if not truth:
        raise ValueError('the recording has no truth to score against')
    summary = result.summary or {}
    first = _errors(result.first_estimate, truth, summary)
    final = _errors(result.estimate, truth, summary)
    targets = _targets(first, truth, summary)
    bounds = all(first is not None and first.get(TARGETS[name][0]) is not None
                 and abs(first[TARGETS[name][0]]) <= TARGETS[name][2]
                 for name in TARGETS if TARGETS[name][2] is not None)
    calibration = {'first': _calibration(result.first_estimate, truth),
                   'final': _calibration(result.estimate, truth),
                   'band_coverage': band_coverage(getattr(result, 'first_forecast', None),
                                                  getattr(result, 'measured_t', None),
                                                  getattr(result, 'measured_load', None))}
    return {'first': first, 'final': final, 'calibration': calibration,
            'targets': targets, 'meets_all': all(targets.values()),
            'within_bounds': bounds, 'valid': inside_validity(truth),
            'speed_ratio': truth['v_i'] / truth['v_terminal']}


def _stats(values: List[float], absolute: bool) -> dict:
    values = [abs(v) if absolute else v for v in values if v is not None]
    if not values:
        return {'n': 0, 'median': None, 'p90': None, 'max': None}
    arr = np.array(values)
    return {'n': len(values), 'median': float(np.median(arr)),
            'p90': float(np.percentile(arr, 90)), 'max': float(arr.max())}


def distribution(rows: List[dict]) -> dict:
    """
    Return the accuracy distribution of scored rows.

    (those with an ``error`` count as failing every target).

    Returns
    -------
    dict
        ``drops``, ``errors`` (replays that raised), ``without_estimate``; ``first`` and
        ``final``: metric -> {n, median, p90, max} (of |error|; of the value for the delay);
        ``targets``: target -> share of drops meeting it; ``bounds``: metric -> share within its
        every-drop bound; ``all_targets``: share meeting every target; ``all_within_bounds``.

    """
    n = len(rows)
    scored = [r for r in rows if r.get('error') is None]
    out = {'drops': n, 'errors': n - len(scored),
           'without_estimate': sum(1 for r in scored if r['first'] is None)}
    for kind in ('first', 'final'):
        out[kind] = {key: _stats([r[kind][key] for r in scored if r[kind] is not None], absolute)
                     for key, (_, _, _, absolute) in METRICS.items()}

    def share(count):
        return count / n if n else None

    out['targets'] = {name: share(sum(1 for r in scored if r['targets'][name]))
                      for name in TARGETS}
    out['bounds'] = {}
    for name, (metric, _, bound, _) in TARGETS.items():
        if bound is not None:
            out['bounds'][metric] = share(sum(
                1 for r in scored if r['first'] is not None and r['first'][metric] is not None
                and abs(r['first'][metric]) <= bound))
    out['calibration'] = calibration_distribution(scored)
    if any('fit' in r for r in rows):
        out['fit'] = fit_distribution(rows)
    out['all_targets'] = share(sum(1 for r in scored if r['meets_all']))
    out['all_within_bounds'] = share(sum(1 for r in scored if r['within_bounds']))
    return out


def calibration_distribution(rows: List[dict]) -> dict:
    """
    Return the calibration of the standard errors over scored rows.

    ``first`` and ``final``: quantity -> {n (drops with a sigma), within_2_sigma (their share
    with |error| <= 2 sigma), median_sigma (median sigma / value in %, t_f in ms)}.
    """
    out = {}
    for kind in ('first', 'final'):
        out[kind] = {}
        for name in CALIBRATION:
            cells = [(r.get('calibration') or {}).get(kind) for r in rows]
            cells = [c[name] for c in cells if c is not None and c.get(name) is not None]
            sigmas = [c['sigma'] for c in cells if c['sigma'] is not None]
            out[kind][name] = {
                'n': len(cells),
                'within_2_sigma': (sum(1 for c in cells if c['within']) / len(cells)
                                   if cells else None),
                'median_sigma': float(np.median(sigmas)) if sigmas else None}
    shares = [(r.get('calibration') or {}).get('band_coverage') for r in rows]
    shares = [x for x in shares if x is not None]
    out['band_coverage'] = {'n': len(shares),
                            'mean': float(np.mean(shares)) if shares else None}
    return out


def fit_distribution(rows: List[dict]) -> dict:
    """
    Return the whole-record fit's accuracy beside the online final estimate's.

    ``n`` (drops with a fit), ``fit`` and ``online``: metric -> {n, median, p90, max} of |error|
    over the drops with a fit (:data:`FIT_TARGETS`); ``within_target`` and
    ``online_within_target``: metric -> share of all ``rows`` within its target (a drop
    without a fit or an estimate misses it); ``calibration``: the fit's 1-sigma standard errors
    as :func:`calibration_distribution` gives them.
    """
    fitted = [r for r in rows if r.get('fit') is not None]
    out = {'n': len(fitted)}
    for kind, key in (('fit', 'fit'), ('online', 'final')):
        out[kind] = {m: _stats([r[key][m] for r in fitted if r[key] is not None], True)
                     for m in FIT_TARGETS}
        out[f'{kind}_within_target' if kind == 'online' else 'within_target'] = {
            m: (sum(1 for r in rows if r.get(key) is not None and r[key][m] is not None
                    and abs(r[key][m]) <= limit) / len(rows) if rows else None)
            for m, limit in FIT_TARGETS.items() if limit is not None}
    out['calibration'] = calibration_distribution(
        [{'calibration': {'first': r.get('fit_calibration'), 'final': None}} for r in fitted]
    )['first']
    return out


# ----------------------------------------------------------------------------- replay

#: scenario values a row carries (for the plot and the JSON)
ROW_SCENARIO_KEYS = ('riser_frequency', 'riser_damping', 'canopy_mass_fraction', 'cells',
                     'cell_rate', 'airspeed_rate', 'airspeed_lag', 'airspeed_noise',
                     'payload_mass', 'fill_constant', 'c_init_ratio')


def _scenario_of(path: Path, metadata: Optional[dict]) -> dict:
    """
    Return the scenario values of a campaign recording.

    Its ``.json`` sidecar, else the recording's ``simulation`` metadata.
    """
    sidecar = path.with_suffix('.json')
    if sidecar.is_file():
        try:
            scenario = json.loads(sidecar.read_text(encoding='utf-8')).get('scenario', {})
            return {k: scenario[k] for k in ROW_SCENARIO_KEYS if k in scenario}
        except (OSError, ValueError):
            pass
    sim = (metadata or {}).get('simulation', {})
    out = {}
    for key in ROW_SCENARIO_KEYS:
        if key in sim:
            try:
                out[key] = float(sim[key])
            except ValueError:
                pass
    return out


def _fit_row(result, replicates: int) -> dict:
    """Return a row's whole-record fit entries: ``fit`` (signed errors), its calibration."""
    from types import SimpleNamespace
    from .fit import fit_replayed
    try:
        summary, _ = fit_replayed(result, replicates=replicates)
    except ValueError as exc:
        return {'fit': None, 'fit_calibration': None, 'fit_error': str(exc)}
    fitted = SimpleNamespace(**summary)
    return {'fit': {m: _finite(METRICS[m][2](fitted, result.truth, result.summary))
                    for m in FIT_TARGETS},
            'fit_calibration': _calibration(fitted, result.truth), 'fit_error': None}


def replay_row(path, fit_replicates: Optional[int] = None) -> dict:
    """
    Replay one recording and score it; a replay that raises is a row with its ``error``.

    With ``fit_replicates`` (bootstrap replicates, 0 or more) the whole-record fit
    (``decel-drag fit``) is also made and scored: ``fit``, ``fit_calibration``, ``fit_error``.
    """
    path = Path(path)
    row = {'drop': path.stem, 'path': str(path), 'error': None}
    try:
        from ..recording.bag import Recording
        from .replay import replay_recording
        result = replay_recording(path)
        row['scenario'] = _scenario_of(path, Recording(path).metadata)
        row['truth'] = result.truth
        row.update(score_result(result))
        checks = result.summary.get('checks') or {}
        row['checks'] = dict(checks)
        row['published'] = result.first_estimate is not None
        if fit_replicates is not None:
            row.update(_fit_row(result, fit_replicates))
    except Exception as exc:  # a row, never a traceback
        row['error'] = f'{type(exc).__name__}: {exc}'
        row.setdefault('scenario', {})
        try:
            from ..recording.bag import Recording
            truth = Recording(path).truth()
            row['truth'] = truth
            row['valid'] = inside_validity(truth) if truth else False
        except Exception:
            row['truth'], row['valid'] = None, False
        row.update({'first': None, 'final': None, 'meets_all': False, 'within_bounds': False,
                    'targets': {name: False for name in TARGETS}})
    return row


class Progress:
    """A progress bar on stderr (one line per 10 % when stderr is not a terminal)."""

    def __init__(self, total: int, label: str, stream=None):
        self.total, self.label, self.done = total, label, 0
        self.stream = sys.stderr if stream is None else stream
        self.tty = hasattr(self.stream, 'isatty') and self.stream.isatty()
        self.start = time.monotonic()
        self._last_decile = -1

    def step(self, note: str = '') -> None:
        self.done += 1
        elapsed = time.monotonic() - self.start
        width = 30
        filled = int(width * self.done / max(self.total, 1))
        text = (f'{self.label} [{"#" * filled}{"." * (width - filled)}] {self.done}/{self.total} '
                f'{elapsed:.1f} s {note}')
        if self.tty:
            self.stream.write('\r' + text[:120].ljust(120))
            if self.done == self.total:
                self.stream.write('\n')
        else:
            decile = 10 * self.done // max(self.total, 1)
            if decile != self._last_decile:
                self._last_decile = decile
                self.stream.write(text + '\n')
        self.stream.flush()


def campaign_paths(directory) -> List[Path]:
    """Return the recordings of a campaign directory (``*.mcap``, sorted by name)."""
    directory = Path(directory)
    if not directory.is_dir():
        raise ValueError(f'{directory} is not a directory')
    paths = sorted(directory.glob('*.mcap'))
    if not paths:
        raise ValueError(f'{directory} holds no .mcap recording')
    return paths


def run_campaign(directory, jobs: int = 1, progress: bool = True,
                 fit_replicates: Optional[int] = None) -> List[dict]:
    """
    Replay and score every recording of ``directory``; rows sorted by drop name.

    ``jobs``: worker processes (0: one per core; 1: in this process); ``fit_replicates``: also
    make the whole-record fit with this many bootstrap replicates (:func:`replay_row`).
    """
    from functools import partial
    score = partial(replay_row, fit_replicates=fit_replicates)
    paths = campaign_paths(directory)
    jobs = (os.cpu_count() or 1) if jobs == 0 else max(1, int(jobs))
    bar = Progress(len(paths), 'campaign') if progress else None
    rows = []
    if jobs == 1 or len(paths) == 1:
        for path in paths:
            rows.append(score(path))
            if bar:
                bar.step(path.stem)
    else:
        import multiprocessing
        # fork is the fastest start; spawn where a parent has rclpy (and its DDS threads) loaded
        method = 'fork' if ('fork' in multiprocessing.get_all_start_methods()
                            and 'rclpy' not in sys.modules) else 'spawn'
        with multiprocessing.get_context(method).Pool(min(jobs, len(paths))) as pool:
            for row in pool.imap_unordered(score, [str(p) for p in paths]):
                rows.append(row)
                if bar:
                    bar.step(row['drop'])
    rows.sort(key=lambda r: r['drop'])
    return rows


def report(rows: List[dict]) -> dict:
    """
    Return the campaign's JSON object.

    Per-drop rows and the distribution (inside the paper's validity and over all drops).
    """
    valid = [r for r in rows if r.get('valid')]
    return {'metrics': {k: {'label': v[0], 'unit': v[1], 'absolute': v[3]}
                        for k, v in METRICS.items()},
            'targets': {k: {'metric': v[0], 'limit': v[1], 'bound': v[2], 'meaning': v[3]}
                        for k, v in TARGETS.items()},
            'validity': list(VALIDITY),
            'distribution': {'valid': distribution(valid), 'all': distribution(rows)},
            'drops': rows}


def _fmt(value, digits=3):
    return '-' if value is None else f'{value:.{digits}g}'


def format_report(data: dict) -> str:
    """Return the text output of ``decel-drag campaign`` from :func:`report`'s object."""
    lines = []
    for population, title in (('valid', f'inside the paper\'s validity ({VALIDITY[0]:g} <= '
                               f'V_i/V_T < {VALIDITY[1]:g})'),
                              ('all', 'all drops')):
        d = data['distribution'][population]
        lines.append(f'{title}: {d["drops"]} drops, {d["without_estimate"]} without an estimate'
                     + (f', {d["errors"]} replay errors' if d['errors'] else ''))
        if not d['drops']:
            lines.append('')
            continue
        lines.append(f'  {"|error|":34s} {"first published":>27s}   {"final":>27s}')
        head = ''.join(f' {q:>8s}' for q in ('median', 'p90', 'max'))
        lines.append(f'  {"":34s} {head}   {head}')
        for key, (label, unit, _, absolute) in METRICS.items():
            name = f'{label} ({unit})' + ('' if absolute else ' [signed]')
            cells = []
            for kind in ('first', 'final'):
                s = d[kind][key]
                cells.append(''.join(f' {_fmt(s[q]):>8s}' for q in ('median', 'p90', 'max')))
            lines.append(f'  {name:34s} {cells[0]}   {cells[1]}')
        lines.append('  targets (first published estimate):')
        for name, (metric, _, bound, meaning) in TARGETS.items():
            share = d['targets'][name]
            text = f'    {meaning:78s} {100 * share:5.1f} %'
            if bound is not None:
                text += f'   within {bound:g}: {100 * d["bounds"][metric]:5.1f} %'
            lines.append(text)
        lines.append(f'    {"every target":78s} {100 * d["all_targets"]:5.1f} %')
        lines += _calibration_lines(d['calibration'])
        if 'fit' in d:
            lines += _fit_lines(d['fit'])
        lines.append('')
    failed = [r for r in data['drops'] if r.get('error')]
    for r in failed:
        lines.append(f'{r["drop"]}: replay failed: {r["error"]}')
    return '\n'.join(lines).rstrip()


def _calibration_lines(calibration: dict) -> List[str]:
    """Return the text rows of :func:`calibration_distribution`'s object."""
    lines = [f'  standard errors (1 sigma): {"first published":>27s}   {"final":>27s}',
             f'  {"":26s}' + f' {"<= 2 sigma":>12s} {"median sigma":>14s}  ' * 2]
    for name, (label, _, _, unit) in CALIBRATION.items():
        cells = []
        for kind in ('first', 'final'):
            c = calibration[kind][name]
            share = '-' if c['within_2_sigma'] is None else f'{100 * c["within_2_sigma"]:.1f} %'
            cells.append(f' {share:>12s} {_fmt(c["median_sigma"]) + " " + unit:>14s}  ')
        lines.append(f'    {label:24s}' + ''.join(cells))
    band = calibration['band_coverage']
    lines.append('  first forecast\'s 5-95 % riser-load band: holds '
                 + ('-' if band['mean'] is None else f'{100 * band["mean"]:.1f} %')
                 + f' of the measured load over 2 s (mean of {band["n"]} drops)')
    return lines


def _fit_lines(fit: dict) -> List[str]:
    """Return the text rows of :func:`fit_distribution`'s object."""
    lines = [f'  whole-record fit ({fit["n"]} drops fitted) beside the online final estimate:',
             f'  {"|error|":34s} {"fit":>27s}   {"online final":>27s}']
    for metric, limit in FIT_TARGETS.items():
        label, unit = METRICS[metric][:2]
        cells = [''.join(f' {_fmt(fit[kind][metric][q]):>8s}' for q in ('median', 'p90', 'max'))
                 for kind in ('fit', 'online')]
        lines.append(f'  {label + " (" + unit + ")":34s} {cells[0]}   {cells[1]}')
        if limit is not None:
            shares = [fit[key][metric] for key in ('within_target', 'online_within_target')]
            lines.append(f'    {"within " + f"{limit:g} {unit}" + " (share of all drops)":30s} '
                         + '   '.join(f'{"-" if x is None else f"{100 * x:.1f} %":>27s}'
                                      for x in shares))
    within = {name: c['within_2_sigma'] for name, c in fit['calibration'].items()}
    lines.append('    fit within 2 sigma: ' + ', '.join(
        f'{CALIBRATION[name][0]} {"-" if x is None else f"{100 * x:.1f} %"}'
        for name, x in within.items()))
    return lines


# ----------------------------------------------------------------------------- plot

#: plot axes: scenario key -> (label, log scale)
PLOT_AXES = {'riser_frequency': ('riser natural frequency (Hz)', True),
             'cell_rate': ('load cell rate (Hz)', True),
             'airspeed_lag': ('airspeed lag (s)', False)}
#: plotted errors (first published estimate)
PLOT_METRICS = ('c_init', 'v_i', 'beta')


def plot(rows: List[dict], path) -> Path:
    """
    Plot the first-published |error| of C_init, V_i and beta against the drops' conditions.

    The conditions are riser frequency, cell rate and airspeed lag; with the target lines
    (matplotlib Agg).
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(PLOT_METRICS), len(PLOT_AXES), figsize=(13, 10), squeeze=False)
    floor, missing_y = 0.01, 300.0
    for i, metric in enumerate(PLOT_METRICS):
        label, unit = METRICS[metric][0], METRICS[metric][1]
        limit, bound = TARGETS[metric][1], TARGETS[metric][2]
        for j, (key, (xlabel, log_x)) in enumerate(PLOT_AXES.items()):
            ax = axes[i][j]
            for valid, marker in ((True, 'o'), (False, 's')):
                xs, ys, xm = [], [], []
                for r in rows:
                    if bool(r.get('valid')) != valid or key not in r.get('scenario', {}):
                        continue
                    x = r['scenario'][key]
                    value = None if r.get('first') is None else r['first'].get(metric)
                    if value is None:
                        xm.append(x)
                    else:
                        xs.append(x)
                        ys.append(max(abs(value), floor))
                face = 'C0' if valid else 'none'
                ax.scatter(xs, ys, s=18, marker=marker, facecolors=face, edgecolors='C0',
                           label='inside validity' if valid else 'outside validity')
                if xm:
                    ax.scatter(xm, [missing_y] * len(xm), marker='x', color='C3',
                               label='no value' if valid else None)
            ax.axhline(limit, color='C2', lw=1.2, label=f'target {limit:g} {unit}')
            ax.axhline(bound, color='C1', lw=1.0, ls='--', label=f'bound {bound:g} {unit}')
            ax.set_yscale('log')
            ax.set_ylim(floor * 0.8, missing_y * 2)
            if log_x:
                ax.set_xscale('log')
            ax.set_xlabel(xlabel)
            ax.set_ylabel(f'|{label} error| ({unit})')
            ax.grid(True, which='both', alpha=0.3)
            if i == 0 and j == 0:
                ax.legend(fontsize=7, loc='upper left')
    fig.suptitle(f'first published estimate, {len(rows)} drops')
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ----------------------------------------------------------------------------- CLI

def add_arguments(parser) -> None:
    """``decel-drag campaign DIR [--jobs N] [--json] [--fit [--replicates N]] [--plot F.png]``."""
    parser.add_argument('directory', help='campaign directory (decel-drag simulate --campaign)')
    parser.add_argument('--jobs', type=int, default=1,
                        help='worker processes (0: one per core; default 1)')
    parser.add_argument('--json', action='store_true',
                        help='print one JSON object: per-drop rows and the distribution')
    from .fit import add_fit_option
    add_fit_option(parser, 'each drop')
    parser.add_argument('--plot', metavar='FILE.png',
                        help='plot the first published errors against riser frequency, cell rate '
                             'and airspeed lag')


def run(args) -> int:
    """Run ``decel-drag campaign``."""
    from ..errors import CliError
    from .fit import asked_replicates
    replicates = asked_replicates(args)
    try:
        rows = run_campaign(args.directory, jobs=args.jobs, fit_replicates=replicates)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    data = report(rows)
    if args.plot:
        try:
            print(f'decel-drag campaign: wrote {plot(rows, args.plot)}', file=sys.stderr)
        except OSError as exc:
            raise CliError(f'cannot write {args.plot}: {exc}') from None
    if args.json:
        print(json.dumps(_jsonable(data), allow_nan=False))
    else:
        print(format_report(data))
    return 0
