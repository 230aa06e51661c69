"""
The whole-record fit of a drop: inflation, drag law, sensor lag and riser, with standard errors.

Offline the whole recording is known, so nothing has to be decided from the data so far:

1. **Speed.** The payload's speed V(t) = V_off + int g cos(theta) dt - s int T/m dt (Eq. 17 with
   the measured riser load T) is fitted by least squares to every airspeed sample from
   :data:`ANCHOR_BEFORE` s before line stretch to the end of the record through the sensor's
   first-order lag (:class:`fusion.SpeedFusion`: offset, load scale s, lag, the pack's drag
   before line stretch). After the event the lagged sensor has seen the whole deceleration, so
   the lag, the load scale and the initial speed are all observable.
2. **Inflation.** :func:`identification.identify_inflation_end` (b0 + b1 tau^6 up to t_f, a
   straight line after it, a grid of riser compliances) is fitted with the whole-record
   speed at candidate t_f around the end of inflation found online (:func:`identify_record`);
   the best is fitted once more with :data:`REFINE_POST` s after it: C_init = A(t_f)/S, V_i
   the canopy's speed at t_f, b0, b1, the riser compliance; beta by Eq. 10 and delta(t_i) by
   Eq. 6 with Eq. 20's deceleration.
3. **Standard errors.** A moving-block bootstrap: the airspeed residuals of step 1 (blocks of
   :data:`AIRSPEED_BLOCK` s) are resampled onto the fitted sensor model and the load's
   residuals from its smoothed curve (blocks of :data:`LOAD_BLOCK` s) onto that curve, and
   steps 1-2 are repeated; a value's bootstrap error is the spread (scaled median absolute
   deviation) of its replicates. The airspeed residual is mostly the speed model's error, which
   no resampling of it reproduces: the drag law refitted with the speed shifted by +/- the
   residual RMS adds its change in quadrature.

All quantities SI. Nothing here knows about ROS, messages, files or the command line.
"""
import math
from dataclasses import dataclass, field
from typing import Dict, Optional, Sequence

import numpy as np

from ..physics import model
from ..drop import DropParameters
from .fusion import MAD_TO_SIGMA, SpeedFusion, robust_inliers, uniform_lag_filter
from .identification import identify_inflation_end, smoothed_load

#: airspeed samples from this long before line stretch enter the speed fit, s
ANCHOR_BEFORE = 1.0
#: while the samples are fed, the speed is anchored every this long to the airspeed of the
#: last FEED_ANCHOR_WINDOW, s
FEED_ANCHOR_PERIOD, FEED_ANCHOR_WINDOW = 0.1, 1.0
#: data after t_f of the final fit of the drag law (the riser load's transition after t_f is
#: a straight line only near t_f), s
REFINE_POST = 0.03
#: t_f is searched within NEAR_SPAN s (or NEAR_PERIODS load periods) of the online one, in
#: steps of NEAR_STEP s (or half a load period)
NEAR_SPAN, NEAR_PERIODS, NEAR_STEP = 0.005, 3.0, 0.001
#: data after a candidate t_f needed to score it, s
MIN_POST = 0.012
#: load samples after t_f needed to score it
MIN_POST_SAMPLES = 3
#: bootstrap block lengths of the airspeed and load residuals, s
AIRSPEED_BLOCK, LOAD_BLOCK = 1.0, 0.02
#: bootstrap replicates by default
REPLICATES = 24
#: the fitted values that get a standard error
STD_KEYS = ('c_init', 'beta', 'v_i', 't_inflation_end', 'b0', 'b1', 'delta_i',
            'riser_compliance', 'airspeed_lag', 'load_scale')
#: most speed fits, each fed with the sensor lag of the one before, until the lag changes by at
#: most LAG_TOLERANCE s
LAG_PASSES, LAG_TOLERANCE = 4, 0.002


class RecordFitError(ValueError):
    """The record holds no fittable drop (no inflation, no airspeed): the message says why."""


@dataclass(frozen=True)
class RecordFit:
    """
    The whole-record fit of one drop (SI units).

    Attributes
    ----------
    c_init, v_i, v_i_payload, delta_i : float
        C_init, the canopy's and the payload's speed at t_f (m/s), Eq. 6's delta(t_i).
    beta : float or None
        Eq. 10's beta (None when V_i <= V_T: no solution).
    v_terminal : float
        V_T from C_D^steady (a parameter, not fitted), m/s.
    t_inflation_end : float
        t_f on the inputs' clock, s.
    b0, b1 : float
        Eq. 18's coefficients, m^2 and m^2/s^6 (tau from line stretch).
    riser_compliance : float
        Identified 1/k of the riser, m/N.
    airspeed_lag, load_scale : float
        The airspeed sensor's first-order lag (s) and the load scale s of the speed fit.
    rms : float
        RMS residual of the airspeed against the lagged fitted speed, m/s.
    area_rms : float
        RMS residual of the drag-area fit of the inflation history, m^2.
    std : dict
        :data:`STD_KEYS` -> 1-sigma standard error (same unit as the value).
    replicates : int
        Bootstrap replicates that gave a fit.

    """

    c_init: float
    v_i: float
    v_i_payload: float
    beta: Optional[float]
    delta_i: float
    v_terminal: float
    t_inflation_end: float
    b0: float
    b1: float
    riser_compliance: float
    airspeed_lag: float
    load_scale: float
    rms: float
    area_rms: float
    std: Dict[str, float] = field(default_factory=dict)
    replicates: int = 0


@dataclass(frozen=True)
class _Speed:
    """
    A fitted speed model.

    Load times t (s), payload speed v (m/s), flight-path angle theta (rad), sensor lag (s), load
    scale, airspeed residuals (m/s), the sensor model at the airspeed times (m/s) and the airspeed
    samples the fit kept (bool).
    """

    t: np.ndarray
    v: np.ndarray
    theta: np.ndarray
    lag: float
    scale: float
    residual: np.ndarray
    sensor: np.ndarray
    keep: np.ndarray


def fit_record(*, load_t: np.ndarray, load: np.ndarray, air_t: np.ndarray,
               air_speed: np.ndarray, air_theta: np.ndarray, t_line_stretch: float,
               t_inflation_end: float, drop: DropParameters,
               lags: Optional[Sequence[float]] = None,
               replicates: int = REPLICATES, seed: int = 0) -> RecordFit:
    """
    Fit the whole record of one drop (see the module docstring).

    Parameters
    ----------
    load_t, load : numpy.ndarray
        Total riser load samples: stamps (s, increasing) and load (N).
    air_t, air_speed, air_theta : numpy.ndarray
        Airspeed samples: stamps (s, increasing), |velocity| (m/s) and flight-path angle from
        the vertical (rad).
    t_line_stretch : float
        Line stretch, s.
    t_inflation_end : float
        The end of inflation found online, s: t_f is searched around it
        (:func:`identify_record`).
    drop : DropParameters
        The drop's constants.
        The drop's constants.
        The drop's constants.
    lags : sequence of float, optional
        Candidate sensor lags, s (one: the known lag); None: SpeedFusion's grid.
    replicates : int
        Bootstrap replicates for the standard errors (0: no standard errors).
    seed : int
        Seed of the bootstrap's random numbers.

    Returns
    -------
    RecordFit

    Raises
    ------
    RecordFitError
        No airspeed or loads around line stretch, or no inflation identified.

    """
    load_t, load = np.asarray(load_t, float), np.asarray(load, float)
    air_t, air_speed = np.asarray(air_t, float), np.asarray(air_speed, float)
    air_theta = np.asarray(air_theta, float)
    if not math.isfinite(t_line_stretch):
        raise RecordFitError('no line stretch in the record')
    if not (math.isfinite(t_inflation_end) and t_inflation_end > t_line_stretch):
        raise RecordFitError('no end of inflation found in the record')
    keep = load_t >= t_line_stretch - ANCHOR_BEFORE - 0.1
    load_t, load = load_t[keep], load[keep]
    keep = air_t >= t_line_stretch - ANCHOR_BEFORE
    air_t, air_speed, air_theta = air_t[keep], air_speed[keep], air_theta[keep]
    if len(load_t) < 20 or len(air_t) < 4:
        raise RecordFitError(f'too few samples around line stretch ({len(load_t)} riser loads, '
                             f'{len(air_t)} airspeed samples)')
    fit = _fit_once(load_t=load_t, load=load, air_t=air_t, air_speed=air_speed,
                    air_theta=air_theta, t_ls=t_line_stretch, drop=drop, lags=lags,
                    near=t_inflation_end)
    if fit is None:
        raise RecordFitError('no end of inflation identified in the record')
    values, speed = fit
    std, n = _bootstrap(speed=speed, load_t=load_t, load=load, air_t=air_t,
                        air_theta=air_theta, t_ls=t_line_stretch, drop=drop, lags=lags,
                        replicates=replicates, seed=seed, near=t_inflation_end)
    std = _with_speed_error(std=std, values=values, speed=speed, load=load,
                            t_ls=t_line_stretch, drop=drop)
    if 't_inflation_end' in std:
        # t_f is searched on a grid: its error is at least the grid's rounding error
        _, step = _search_grid(_load_period(load_t, t_line_stretch))
        std['t_inflation_end'] = max(std['t_inflation_end'], step / math.sqrt(12.0))
    return RecordFit(**values, std=std, replicates=n)


def _fit_once(*, load_t, load, air_t, air_speed, air_theta, t_ls, drop, lags, near):
    """
    Run steps 1-2 of the module docstring (t_f searched around ``near`` s).

    Returns (dict of RecordFit's values, the speed model), or None when no inflation end is
    identified.
    """
    speed = fit_speed(load_t=load_t, load=load, air_t=air_t, air_speed=air_speed,
                      air_theta=air_theta, t_line_stretch=t_ls, mass=drop.payload_mass,
                      lags=lags)
    if speed is None:
        return None
    found = identify_record(t=speed.t, load=load, payload_speed=speed.v, t_line_stretch=t_ls,
                            drop=drop, near=near)
    if found is None:
        return None
    values = _drag_law(found=found, speed=speed, drop=drop)
    values.update(airspeed_lag=speed.lag, load_scale=speed.scale,
                  rms=float(np.sqrt(np.mean(speed.residual[speed.keep] ** 2))))
    return values, speed


def fit_speed(*, load_t: np.ndarray, load: np.ndarray, air_t: np.ndarray,
              air_speed: np.ndarray, air_theta: np.ndarray, t_line_stretch: float,
              mass: float, lags: Optional[Sequence[float]] = None) -> Optional[_Speed]:
    """
    Return the payload speed fitted to all the airspeed samples through the sensor's lag.

    Parameters
    ----------
    load_t, load, air_t, air_speed, air_theta : numpy.ndarray
        See :func:`fit_record`.
    t_line_stretch : float
        Line stretch, s (the pack's drag acts before it).
    mass : float
        Suspended mass m, kg.
    lags : sequence of float, optional
        Candidate sensor lags, s.

    Returns
    -------
    _Speed or None
        None when the airspeed cannot anchor the speed.

    """
    keep = np.ones(len(air_t), bool)
    lag, fusion = 0.0, None
    for _ in range(LAG_PASSES):
        # the integrals follow the flight path, which follows the speed anchored with the lag:
        # fit again from the lag found, without the outlying airspeed samples
        fusion = _fed_fusion(load_t=load_t, load=load, air_t=air_t[keep],
                             air_speed=air_speed[keep], air_theta=air_theta[keep],
                             t_line_stretch=t_line_stretch, mass=mass, lags=lags,
                             lag_guess=lag)
        if fusion is None:
            return None
        keep = robust_inliers(air_speed - _sensor(fusion, t0=float(load_t[0]), air_t=air_t)[1])
        converged = abs(fusion.lag - lag) <= LAG_TOLERANCE
        lag = fusion.lag
        if converged:
            break
    if lags is None or len(lags) > 1:
        # the final fit at the lag found (the sensor model and the load scale refitted)
        fusion = _fed_fusion(load_t=load_t, load=load, air_t=air_t[keep],
                             air_speed=air_speed[keep], air_theta=air_theta[keep],
                             t_line_stretch=t_line_stretch, mass=mass, lags=(lag,))
        if fusion is None:
            return None
    (t, v, theta), sensor = _sensor(fusion, t0=float(load_t[0]), air_t=air_t)
    if len(t) != len(load_t) or not np.all(np.isfinite(v)):
        return None
    return _Speed(t=t, v=v, theta=theta, lag=float(fusion.lag), scale=float(fusion.scale),
                  residual=air_speed - sensor, sensor=sensor, keep=keep)


def _sensor(fusion: SpeedFusion, *, t0: float, air_t: np.ndarray):
    """
    Return a fitted speed model's motion since ``t0`` s and what its lagged sensor reads.

    The motion is (load times s, payload speed m/s, flight-path angle rad); the sensor reading
    is at ``air_t`` s, in m/s.
    """
    t, v, _, theta = fusion.arrays(t0)
    dt = float(t[-1] - t[0]) / max(len(t) - 1, 1)   # (the load samples' near-uniform grid)
    return (t, v, theta), np.interp(air_t, t, uniform_lag_filter(v, float(fusion.lag), dt))


def _fed_fusion(*, load_t, load, air_t, air_speed, air_theta, t_line_stretch, mass, lags,
                lag_guess=0.0):
    """
    Return a :class:`fusion.SpeedFusion` fed every sample in stamp order.

    It is anchored to the airspeed every :data:`FEED_ANCHOR_PERIOD` s on the way with the sensor
    lag ``lag_guess`` s (as the estimator does: the flight-path angle, and with it the gravity
    integral, follows the anchored speed), then fitted to every airspeed sample from
    :data:`ANCHOR_BEFORE` s before line stretch on (the lag among ``lags``, SpeedFusion's grid if
    None); None when that fit fails.
    """
    history = 8 * (len(load_t) + len(air_t)) + 64
    fusion = SpeedFusion(mass, history=history) if lags is None else \
        SpeedFusion(mass, history=history, lags=tuple(lags))
    if len(fusion.lags) > 1:
        fusion.lag = float(lag_guess)
    order = np.argsort(np.concatenate([load_t, air_t]), kind='stable')
    n_load = len(load_t)
    t_from = t_line_stretch - ANCHOR_BEFORE
    next_anchor = float(load_t[0]) + FEED_ANCHOR_PERIOD
    for i in order:
        if i < n_load:
            now = float(load_t[i])
            fusion.load(now, float(load[i]))
            if now >= next_anchor and fusion.ready:
                next_anchor = now + FEED_ANCHOR_PERIOD
                _anchor(fusion, t_from=max(t_from, now - FEED_ANCHOR_WINDOW), fit_lag=False,
                        fit_scale=False, t_knee=min(now, t_line_stretch), thorough=False)
        else:
            j = i - n_load
            fusion.airspeed(float(air_t[j]), float(air_speed[j]), float(air_theta[j]))
    rms = _anchor(fusion, t_from=t_from, fit_lag=len(fusion.lags) > 1, fit_scale=True,
                  t_knee=t_line_stretch, thorough=True)
    return None if rms is None else fusion


def _anchor(fusion: SpeedFusion, **fit) -> Optional[float]:
    """
    :meth:`fusion.SpeedFusion.anchor` with ``fit``'s arguments.

    Its airspeed RMS residual (m/s), or None when the window's airspeed samples cannot determine
    the sensor model.
    """
    t_from = fit.pop('t_from')
    try:
        return fusion.anchor(t_from, **fit)
    except np.linalg.LinAlgError:
        return None


def identify_record(*, t: np.ndarray, load: np.ndarray, payload_speed: np.ndarray,
                    t_line_stretch: float, drop: DropParameters, near: float):
    """
    Search t_f around ``near`` and fit the drag law at it.

    The fit is on the load history up to t_f + :data:`REFINE_POST` s; returns an
    :class:`identification.InflationEnd`, or None.

    The candidates are ``near`` +/- :data:`NEAR_SPAN` s (or :data:`NEAR_PERIODS` load
    periods) in steps of :data:`NEAR_STEP` s (or half a load period), each fitted by
    :func:`identification.identify_inflation_end` at that t_f on the same load history (up to
    the last candidate + :data:`REFINE_POST` s), the smallest drag-area residual wins.

    Parameters
    ----------
    t, load, payload_speed : numpy.ndarray
        Load stamps (s), total riser load (N), payload speed (m/s).
    t_line_stretch : float
        Line stretch, s.
    drop : DropParameters
        The drop's constants.
    near : float
        The end of inflation found so far (the online estimate's), s.

    """
    if (t >= t_line_stretch).sum() < 20:
        return None
    period = _load_period(t, t_line_stretch)
    post = _min_post(period)
    window = max(REFINE_POST, post)
    half, step = _search_grid(period)
    candidates = near + np.arange(-half, half + 0.5 * step, step)
    candidates = candidates[candidates > t_line_stretch]
    if not len(candidates):
        return None
    best = None
    for t_f in candidates:
        one = _identify(t=t, load=load, payload_speed=payload_speed, t_ls=t_line_stretch,
                        drop=drop, end=float(candidates[-1]) + window, post=post,
                        fixed_t_f=float(t_f))
        if one is not None and (best is None or one.rms < best.rms):
            best = one
    if best is None:
        return None
    return refit_at(t=t, load=load, payload_speed=payload_speed, t_line_stretch=t_line_stretch,
                    drop=drop, t_f=best.t_inflation_end)


def refit_at(*, t: np.ndarray, load: np.ndarray, payload_speed: np.ndarray,
             t_line_stretch: float, drop: DropParameters, t_f: float):
    """
    Return the drag law fitted at ``t_f`` s on the load history up to t_f + :data:`REFINE_POST` s.

    (an :class:`identification.InflationEnd`, or None); arguments as :func:`identify_record`'s.
    """
    post = _min_post(_load_period(t, t_line_stretch))
    return _identify(t=t, load=load, payload_speed=payload_speed, t_ls=t_line_stretch,
                     drop=drop, end=t_f + max(REFINE_POST, post), post=post, fixed_t_f=t_f)


def _load_period(t: np.ndarray, t_line_stretch: float) -> float:
    """Median load sample period after line stretch, s."""
    return float(np.median(np.diff(t[t >= t_line_stretch])))


def _min_post(period: float) -> float:
    """Return data after a candidate t_f needed to score it, s, for a load period s."""
    return max(MIN_POST, MIN_POST_SAMPLES * period)


def _search_grid(period: float):
    """(half width, step) of the t_f search around the online t_f, s, for a load period s."""
    return max(NEAR_SPAN, NEAR_PERIODS * period), max(NEAR_STEP, 0.5 * period)


def _identify(*, t, load, payload_speed, t_ls, drop, end, post, fixed_t_f=None):
    """:func:`identification.identify_inflation_end` on the samples up to ``end`` s."""
    n = int(np.searchsorted(t, end, side='right'))
    return identify_inflation_end(t=t[:n], load=load[:n], payload_speed=payload_speed[:n],
                                  t_line_stretch=t_ls, air_density=drop.air_density,
                                  canopy_area=drop.canopy_area, min_post=post,
                                  fixed_t_f=fixed_t_f)


def _drag_law(*, found, speed: _Speed, drop: DropParameters) -> dict:
    """
    Return the drag-law values of a RecordFit from an identification.

    Beta is None when Eq. 10 has no solution (V_i at or below V_T).
    """
    v_t = model.terminal_speed(drop.payload_mass, drop.air_density, drop.canopy_area,
                               drop.cd_steady)
    c_init, v_i = found.c_init, found.v_i
    try:
        beta = float(model.beta_exponent(c_init, drop.cd_steady, v_i, v_t))
    except ValueError:
        beta = None
    theta_f = float(np.interp(found.t_inflation_end, speed.t, speed.theta))
    load_f = 0.5 * drop.air_density * drop.canopy_area * c_init * v_i * v_i
    # Eq. 20 at t_i: (m + rho v_chute) a = W cos(theta) - 1/2 rho S C_init V_i^2
    a_i = (drop.weight * math.cos(theta_f) - load_f) / \
        (drop.payload_mass + drop.air_density * drop.chute_air_volume)
    return dict(c_init=float(c_init), v_i=float(v_i), v_i_payload=float(found.v_i_payload),
                beta=beta, v_terminal=float(v_t),
                delta_i=float(model.acceleration_modulus(drop.canopy_diameter, a_i, v_i)),
                t_inflation_end=float(found.t_inflation_end), b0=float(found.b0),
                b1=float(found.b1), riser_compliance=float(found.riser_compliance),
                area_rms=float(found.rms))


def _with_speed_error(*, std: dict, values: dict, speed: _Speed, load, t_ls, drop) -> dict:
    """
    ``std`` with the error that the speed's model error adds, in quadrature.

    The airspeed residual is mostly model error (correlated over the deceleration, not the
    sensor's noise), so the fitted speed at t_f is known to about that RMS whatever the
    bootstrap says: the drag law is refitted at the same t_f with the speed shifted by +/- the
    RMS, and half the difference of each value is its share.
    """
    rms = values['rms']
    shifted = []
    for sign in (1.0, -1.0):
        found = refit_at(t=speed.t, load=load, payload_speed=speed.v + sign * rms,
                         t_line_stretch=t_ls, drop=drop, t_f=values['t_inflation_end'])
        if found is None:
            return std
        shifted.append(_drag_law(found=found, speed=speed, drop=drop))
    out = dict(std)
    for key in STD_KEYS:
        up, down = shifted[0].get(key), shifted[1].get(key)
        if key in out and up is not None and down is not None:
            out[key] = math.hypot(out[key], 0.5 * (up - down))
    return out


def _blocks(residual: np.ndarray, block: int, rng: np.random.Generator) -> np.ndarray:
    """Return a moving-block bootstrap resample of ``residual`` (blocks of ``block`` samples)."""
    n = len(residual)
    block = int(min(max(block, 1), n))
    starts = rng.integers(0, n - block + 1, size=-(-n // block))
    index = (starts[:, None] + np.arange(block)[None, :]).ravel()[:n]
    return residual[index]


def _bootstrap(*, speed: _Speed, load_t, load, air_t, air_theta, t_ls, drop, lags,
               replicates: int, seed: int, near: float):
    """
    (:data:`STD_KEYS` -> bootstrap standard error, replicates that gave a fit); NaN-free.

    A value without two replicates gets no entry.
    """
    if replicates <= 0:
        return {}, 0
    rng = np.random.default_rng(seed)
    smooth = smoothed_load(load_t, load)
    load_residual = load - smooth
    load_block = max(int(round(LOAD_BLOCK / max(float(np.median(np.diff(load_t))), 1e-9))), 1)
    keep = speed.keep
    sensor, residual = speed.sensor[keep], speed.residual[keep]
    air_block = max(int(round(AIRSPEED_BLOCK / max(float(np.median(np.diff(air_t))), 1e-9))), 1)
    samples = {key: [] for key in STD_KEYS}
    for _ in range(replicates):
        fit = _fit_once(load_t=load_t, load=smooth + _blocks(load_residual, load_block, rng),
                        air_t=air_t[keep], air_speed=sensor + _blocks(residual, air_block, rng),
                        air_theta=air_theta[keep], t_ls=t_ls, drop=drop, lags=lags,
                        near=near)
        if fit is None:
            continue
        for key in STD_KEYS:
            if fit[0][key] is not None:
                samples[key].append(fit[0][key])
    n = len(samples['c_init'])
    std = {}
    for key, xs in samples.items():
        if len(xs) >= 2:
            xs = np.asarray(xs)
            spread = MAD_TO_SIGMA * float(np.median(np.abs(xs - np.median(xs))))
            std[key] = spread if spread > 0.0 else float(np.std(xs))
    return std, n
