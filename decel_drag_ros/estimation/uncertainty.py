"""
Standard errors (1 sigma) of an estimate: the identification's own fit and the fused speed's.

Two least-squares fits make an estimate, and each one's covariance comes from its Jacobian and
its residual (the Gauss-Newton covariance sigma^2 (J^T J)^-1, sigma^2 the residual variance):

* the inflation history (:mod:`~decel_drag_ros.estimation.identification`): the measured drag
  area A = 2 s T / (rho V_c^2), V_c = V_p - c dT/dt (c the riser compliance), against
  b0 + b1 min(tau, tau_f)^6 + c1 max(tau - tau_f, 0) (Eq. 18, then a straight line after t_f),
  unknowns (b0, b1, c1, t_f, c): the location of t_f, the riser's elasticity and the load
  noise and ringing all enter here;
* the fused speed (:class:`~decel_drag_ros.estimation.fusion.SpeedFusion`): the airspeed samples
  against the lag-filtered V = V_off + I_g - s I_F, unknowns (V_off, s, tau) with the load
  scale's prior: the airspeed noise and lag and the cells' gain (through s) enter here.

Residuals of neighbouring samples are correlated (riser ringing, the smoothing of the load
rate, a sensor lag longer than the sample period): each fit's covariance is multiplied by the
integrated autocorrelation time of its residuals in samples, 1 + 2 sum rho_k (the number of
samples that carry one independent error), which makes the sigmas grow on soft risers, coarse
cells and long lags. t_f gets two more terms: the riser's response time (on an elastic riser the
load follows a change of the canopy's drag over 1/omega = sqrt(m_eff c), which smears the kink:
:data:`RISER_RESPONSE_SHARE` of it, propagated to C_init and V_i), and, for t_f alone, the
resolution of the load rate's smoothing window and of the load sample period (width^2 / 12 each).
C_init = A(t_f) / S and V_i = V_c(t_f) are propagated from both fits to first order (C_init
also through s and the speed: dC/C = ds/s - 2 dV/V), beta through Eq. 10
(:func:`~decel_drag_ros.physics.model.beta_exponent`) by central differences with the
covariance of (C_init, V_i). These are the standard errors of least-squares solutions of
locally linear problems; :data:`MODEL_ERROR_FACTOR` scales them for what neither linearisation
sees.

V_T = sqrt(2 W / (rho S C_D^steady)) (Eq. 4) comes from the drop's parameters, not from a fit:
its sigma is 0 (the parameters are taken as exact).

Cost: a few vector operations over the inflation history and the anchor window's airspeed
samples (5-10 ms), once per published or refined estimate. All quantities SI; nothing here
knows about ROS or the estimator's state.
"""
import math
from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from ..drop import DropParameters
from ..physics import forecast as forecast_module
from ..physics import model
from .fusion import (LOCAL_ANCHOR, LOCAL_SAMPLES, SCALE_PRIOR_WEIGHT, SpeedFusion, robust_inliers,
                     tail_array, uniform_lag_filter)
from .identification import PRE_FIT_START, SMOOTHING_WIDTH, causal_load_rate, smoothed_load

#: factor on every fitted standard error: the linearised fits do not see their grid searches
#: (t_f on a candidate grid, the compliance on :data:`identification.STRETCH_FRACTIONS`, the lag
#: on a 5 ms grid) nor the models' structural error (Eq. 18's t^6 law near the peak, the lagged
#: speed model). It is the smallest factor (in steps of 0.5) for which C_init, beta and t_f,
#: first published and final, of a 60-drop development campaign (seed 90210) lie within
#: 2 sigma of the truth on at least 85 % of the drops (V_i: :data:`V_I_ERROR_FACTOR`)
MODEL_ERROR_FACTOR = 2.0
#: further factor on V_i's standard error (its row and column of the (C_init, V_i) covariance):
#: V_i = V_c(t_f) also carries what the speed fit's covariance does not see, the sensor lag and
#: the load scale trading along a valley of the airspeed fit and the stretch-rate correction's
#: model error. The smallest factor (in steps of 0.5) for which V_i, first published and final,
#: lies within 2 sigma on at least 85 % of the drops of the development campaigns 90210,
#: 271828 and 1234
V_I_ERROR_FACTOR = 1.5
#: share of the riser's response time (:func:`riser_response_time`) that t_f is uncertain by
RISER_RESPONSE_SHARE = 0.5
#: residual variance the load scale's prior in the speed fit is stated against, (m/s)^2
#: (:data:`fusion.SCALE_PRIOR_WEIGHT` = this / prior variance)
PRIOR_RESIDUAL_VARIANCE = 0.2 ** 2
#: most lags of the residuals' autocorrelation summed (a fraction of the samples)
MAX_CORRELATION_SHARE = 0.25
#: relative step of the central differences of Eq. 10
BETA_STEP = 1e-4
#: the standard errors an :class:`~decel_drag_ros.events.Estimate` carries
STD_FIELDS = ('c_init_std', 'beta_std', 'v_i_std', 't_inflation_end_std', 'v_terminal_std')
#: z of the 5 % and 95 % quantiles of a normal distribution
Z_90 = 1.6448536269514722


@dataclass(frozen=True)
class EstimateUncertainty:
    """
    1-sigma standard errors of an estimate (SI units, the values' own).

    Attributes
    ----------
    c_init_std, beta_std, v_i_std, t_inflation_end_std, v_terminal_std : float
        Standard errors of C_init, beta, V_i (m/s), t_f (s) and V_T (m/s).
    c_init_v_i_covariance : float
        Covariance of C_init and V_i, m/s (the forecast's bands perturb both together).
    speed_std : float
        Standard error of the fused speed at the last load sample, m/s.
    load_noise : float
        Relative scatter of the measured total load about its smoothed curve after t_f (cell
        noise, flutter, riser ringing: what no forecast predicts).
    load_scale : float
        The fused load scale s = m / m_payload: the cells carry 1/s of the suspended mass's
        riser load W cos(theta) - m a.

    """

    c_init_std: float
    beta_std: float
    v_i_std: float
    t_inflation_end_std: float
    v_terminal_std: float
    c_init_v_i_covariance: float
    speed_std: float
    load_noise: float
    load_scale: float


def riser_response_time(*, compliance: float, mass: float, load_scale: float,
                        air_mass: float) -> float:
    """
    1 / omega of the inflated canopy on its riser, sqrt(m_eff c), s.

    ``compliance`` c (m/N) as identified, m_eff the canopy's mass m (1 - 1/s) (``load_scale`` s
    = m / m_payload) plus its enclosed air mass rho v_chute (kg): the riser's load follows a
    change of the canopy's drag over this time, which smears the kink at t_f.
    """
    canopy = mass * (1.0 - 1.0 / max(load_scale, 1.0))
    return math.sqrt(max(compliance, 0.0) * (canopy + max(air_mass, 0.0)))


def correlation_samples(residual: np.ndarray) -> float:
    """
    Integrated autocorrelation time of ``residual`` in samples, 1 + 2 sum_k rho_k (>= 1).

    The sum runs over the lags up to the first non-positive autocorrelation (at most
    :data:`MAX_CORRELATION_SHARE` of the samples).
    """
    r = np.asarray(residual, float) - float(np.mean(residual))
    n = len(r)
    var = float(np.dot(r, r))
    if n < 4 or not var > 0.0:
        return 1.0
    size = 1 << (2 * n - 1).bit_length()
    spectrum = np.fft.rfft(r, size)
    lags = max(int(MAX_CORRELATION_SHARE * n), 2)
    acf = np.fft.irfft(spectrum * np.conj(spectrum), size)[:lags] / var
    negative = np.flatnonzero(acf[1:] <= 0.0)
    end = int(negative[0]) + 1 if len(negative) else len(acf)
    return max(1.0 + 2.0 * float(np.sum(acf[1:end])), 1.0)


def _covariance(jacobian: np.ndarray, residual: np.ndarray,
                prior: Optional[np.ndarray] = None) -> np.ndarray:
    """
    (J^T J / (sigma^2 n_c) + P)^-1 of a least-squares fit (pseudo-inverse on scaled columns).

    sigma^2 is the residual variance, n_c the residuals' :func:`correlation_samples`;
    ``prior`` P the diagonal of the priors' information (1 / prior variance; 0: none).
    """
    n, m = jacobian.shape
    sigma2 = float(np.dot(residual, residual)) / max(n - m, 1)
    info = jacobian.T @ jacobian / max(sigma2 * correlation_samples(residual), 1e-300)
    if prior is not None:
        info = info + np.diag(prior)
    scale = np.sqrt(np.maximum(np.diag(info), 1e-300))
    return np.linalg.pinv(info / np.outer(scale, scale)) / np.outer(scale, scale)


def _identification_part(*, t, load, payload_speed, t_line_stretch, t_f, compliance,
                         air_density, post):
    """
    Return the inflation fit's covariance and the gradients of A_f and V_c(t_f) on its unknowns.

    Returns ``(covariance (5, 5), grad A_f, grad V_i, A_f, V_c(t_f), load noise)`` over the
    unknowns (b0, b1, c1, t_f, c), or None when too few samples are fitted.
    """
    sel = t >= t_line_stretch
    t, load, v_p = t[sel], load[sel], payload_speed[sel]
    if len(t) < 20:
        return None
    smooth = smoothed_load(t, load)
    rate = causal_load_rate(t, load)
    tau = t - t_line_stretch
    tau_peak = max(float(tau[int(np.argmax(smooth))]), 1e-3)
    lo = int(np.searchsorted(tau, PRE_FIT_START * tau_peak))
    hi = int(np.searchsorted(t, t_f + post, side='right'))
    tau_f = t_f - t_line_stretch
    v_c = v_p - rate * compliance
    x, f, r, v = tau[lo:hi], load[lo:hi], rate[lo:hi], v_c[lo:hi]
    if len(x) < 10 or not np.all(v > 0.0):
        return None
    area = 2.0 * f / (air_density * v * v)
    after = x > tau_f
    pre6 = np.minimum(x, tau_f) ** 6
    ramp = np.where(after, x - tau_f, 0.0)
    basis = np.column_stack([np.ones_like(x), pre6, ramp])
    (b0, b1, c1), *_ = np.linalg.lstsq(basis, area, rcond=None)
    residual = area - basis @ np.array([b0, b1, c1])
    d_tf = np.where(after, 6.0 * b1 * tau_f ** 5 - c1, 0.0)
    d_c = 4.0 * f * r / (air_density * v ** 3)
    jacobian = np.column_stack([basis, d_tf, d_c])     # d(model - area) signs cancel in J^T J
    cov = _covariance(jacobian, residual)
    area_f = b0 + b1 * tau_f ** 6
    grad_area = np.array([1.0, tau_f ** 6, 0.0, 6.0 * b1 * tau_f ** 5, 0.0])
    # V_c(t_f): its slope over the smoothing width (the stretch rate is noisy sample to sample)
    width = max(0.01, 2.0 * float(np.median(np.diff(t))))
    v_lo, v_f, v_hi = np.interp([t_f - width, t_f, t_f + width], t, v_c)
    rate_f = float(np.interp(t_f, t, rate))
    grad_v = np.array([0.0, 0.0, 0.0, (v_hi - v_lo) / (2.0 * width), -rate_f])
    # the load's own scatter: about the fitted drag area over the inflation (flutter, slow
    # ringing) or about the smoothed load just after t_f (cell noise, fast ringing)
    noise = float(np.linalg.norm(residual) / max(np.linalg.norm(area - residual), 1e-300))
    post_sel = (t > t_f) & (t <= t_f + max(post, 0.1))
    if post_sel.sum() >= 5:
        noise = max(noise, float(np.std(load[post_sel] - smooth[post_sel]) /
                                 max(float(np.mean(smooth[post_sel])), 1e-9)))
    return cov, grad_area, grad_v, float(area_f), float(v_f), noise


def _speed_part(fusion: SpeedFusion, *, t_from: float, t_f: float, local_anchor: bool):
    """
    Return the speed fit's covariance and the gradients of V(t_f) and V(now) on its unknowns.

    The unknowns are (V_off, s, tau) of the fit over the window from ``t_from``; with
    ``local_anchor`` (a thorough anchoring: :data:`fusion.LOCAL_ANCHOR`) V_off is instead
    the mean residual of the airspeed samples of the last LOCAL_ANCHOR s, which pins the speed
    there: the unknowns are then (that mean, s, tau), a change of s or tau moving the speed
    at t_f only by the load integral since (or the lagged model's change at) those samples.
    Returns ``(covariance (3, 3), grad V(t_f), grad V(now))`` or None (too few airspeed
    samples in the window).
    """
    if len(fusion.t) < 4 or len(fusion.at) < 4:
        return None
    lt, i_f = tail_array(fusion.t, None), tail_array(fusion.if_, None)
    t_model, v_model, _, _ = fusion.arrays(float(lt[0]))
    at, av = tail_array(fusion.at, None), tail_array(fusion.av, None)
    use = (at >= t_from) & (at <= lt[-1]) & (at >= lt[0])
    at, av = at[use], av[use]
    if len(at) < 6:
        return None
    dt = (lt[-1] - lt[0]) / (len(lt) - 1)
    lag = max(float(fusion.lag), 0.0)
    step = max(0.25 * lag, 2.0 * dt, 1e-3)
    lagged = [np.interp(at, lt, uniform_lag_filter(v_model, tau, dt))
              for tau in (lag, max(lag - step, 0.0), lag + step)]
    residual = av - lagged[0]
    keep = robust_inliers(residual)
    d_tau = (lagged[2] - lagged[1]) / (lag + step - max(lag - step, 0.0))
    lagged_if = np.interp(at, lt, uniform_lag_filter(i_f, lag, dt))
    jacobian = np.column_stack([np.ones(len(at)), -lagged_if, d_tau])[keep]
    prior = np.array([0.0, SCALE_PRIOR_WEIGHT / PRIOR_RESIDUAL_VARIANCE, 0.0])
    cov = _covariance(jacobian, residual[keep], prior=prior)
    if_f = float(np.interp(t_f, lt, i_f))
    if_now = float(i_f[-1])
    recent = keep & (at >= at[-1] - LOCAL_ANCHOR)
    if not (local_anchor and recent.sum() >= LOCAL_SAMPLES):
        return cov, np.array([1.0, -if_f, 0.0]), np.array([1.0, -if_now, 0.0])
    r = residual[keep]
    variance = float(np.dot(r, r)) / max(len(r) - 3, 1) * correlation_samples(r)
    local = cov.copy()
    local[0, :], local[:, 0] = 0.0, 0.0
    local[0, 0] = variance / float(recent.sum())
    if_a, tau_a = float(np.mean(lagged_if[recent])), float(np.mean(d_tau[recent]))
    return (local, np.array([1.0, if_a - if_f, -tau_a]),
            np.array([1.0, if_a - if_now, -tau_a]))


def estimate_uncertainty(*, fusion: SpeedFusion, drop: DropParameters, t_line_stretch: float,
                         t_inflation_end: float, c_init: float, v_i: float, beta: float,
                         v_terminal: float, riser_compliance: float, load_period: float,
                         anchor_from: float, post: float,
                         local_anchor: bool) -> Optional[EstimateUncertainty]:
    """
    Return the standard errors of an estimate (see the module docstring), or None.

    Parameters
    ----------
    fusion : SpeedFusion
        The fused speed the estimate was identified from (its history and fitted lag, scale).
    drop : DropParameters
        The drop's constants (rho, S, C_D^steady).
    t_line_stretch, t_inflation_end : float
        Line stretch and t_f, s.
    c_init, v_i, beta, v_terminal : float
        The estimate (V_i and V_T in m/s).
    riser_compliance : float
        The identified riser compliance 1/k, m/N.
    load_period : float
        Riser-load sample period, s.
    anchor_from : float
        Start of the speed fit's airspeed window, s.
    post : float
        Load history after t_f the inflation fit uses, s.
    local_anchor : bool
        The speed was anchored thoroughly (the first estimate): its offset pinned by the
        latest airspeed samples.

    Returns
    -------
    EstimateUncertainty or None
        None when a fit has too few samples (the values are then published without sigmas).

    """
    t, v, f, _ = fusion.arrays(t_line_stretch - 0.05)
    ident = _identification_part(
        t=t, load=f * fusion.scale, payload_speed=v, t_line_stretch=t_line_stretch,
        t_f=t_inflation_end, compliance=riser_compliance, air_density=drop.air_density,
        post=max(post, 3.0 * load_period))
    speed = _speed_part(fusion, t_from=anchor_from, t_f=t_inflation_end,
                        local_anchor=local_anchor)
    if ident is None or speed is None:
        return None
    cov_i, g_area, g_vi, area_f, v_f, noise = ident
    cov_s, g_vf, g_vnow = speed
    s = float(fusion.scale)
    response = riser_response_time(compliance=riser_compliance, mass=drop.payload_mass,
                                   load_scale=s, air_mass=drop.air_density * drop.chute_air_volume)
    cov_i[3, 3] += (RISER_RESPONSE_SHARE * response) ** 2
    # (C_init, V_i) on the inflation fit's unknowns, then on the speed fit's
    j_i = np.vstack([g_area / area_f * c_init, g_vi])
    dv = g_vf                                   # dV(t_f) / d(V_off, s, tau)
    dc = c_init * (np.array([0.0, 1.0 / s, 0.0]) - 2.0 * dv / max(v_f, 1e-9))
    j_s = np.vstack([dc, dv])
    cov = j_i @ cov_i @ j_i.T + j_s @ cov_s @ j_s.T
    cov *= MODEL_ERROR_FACTOR ** 2
    cov[1, :] *= V_I_ERROR_FACTOR
    cov[:, 1] *= V_I_ERROR_FACTOR
    var_tf = MODEL_ERROR_FACTOR ** 2 * float(cov_i[3, 3]) + (load_period ** 2
                                                             + SMOOTHING_WIDTH ** 2) / 12.0
    grad_beta = _beta_gradient(c_init=c_init, v_i=v_i, cd_steady=drop.cd_steady,
                               v_terminal=v_terminal, beta=beta)
    var_beta = float(grad_beta @ cov @ grad_beta)
    speed_std = MODEL_ERROR_FACTOR * math.sqrt(max(float(g_vnow @ cov_s @ g_vnow), 0.0))
    values = (math.sqrt(max(cov[0, 0], 0.0)), math.sqrt(max(var_beta, 0.0)),
              math.sqrt(max(cov[1, 1], 0.0)), math.sqrt(max(var_tf, 0.0)))
    if not all(math.isfinite(x) for x in values + (speed_std, noise, float(cov[0, 1]))):
        return None
    return EstimateUncertainty(c_init_std=values[0], beta_std=values[1], v_i_std=values[2],
                               t_inflation_end_std=values[3], v_terminal_std=0.0,
                               c_init_v_i_covariance=float(cov[0, 1]), speed_std=speed_std,
                               load_noise=noise, load_scale=s)


def _beta_gradient(*, c_init, v_i, cd_steady, v_terminal, beta) -> np.ndarray:
    """Return d beta / d(C_init, V_i) of Eq. 10 by central (or one-sided) differences."""
    grad = np.zeros(2)
    for k, (name, value) in enumerate((('c_init', c_init), ('v_i', v_i))):
        h = BETA_STEP * abs(value)
        sides = []
        for x in (value + h, value - h):
            args = dict(c_init=c_init, cd_steady=cd_steady, v_i=v_i, v_terminal=v_terminal)
            args[name] = x
            try:
                sides.append(model.beta_exponent(**args))
            except ValueError:
                sides.append(None)
        if sides[0] is not None and sides[1] is not None:
            grad[k] = (sides[0] - sides[1]) / (2.0 * h)
        elif sides[0] is not None:
            grad[k] = (sides[0] - beta) / h
        elif sides[1] is not None:
            grad[k] = (beta - sides[1]) / h
    return grad


def annotate(estimate, uncertainty: Optional[EstimateUncertainty]) -> None:
    """Set the ``*_std`` fields of an :class:`~decel_drag_ros.events.Estimate` (None: unknown)."""
    for name in STD_FIELDS:
        setattr(estimate, name, None if uncertainty is None else getattr(uncertainty, name))


def forecast_band(center: forecast_module.Forecast, *, drop: DropParameters, c_init: float,
                  v_i: float, v_terminal: float, uncertainty: EstimateUncertainty, t0: float,
                  v0: float, theta0: float, horizon: Optional[float],
                  output_dt: float) -> forecast_module.Forecast:
    """
    Return ``center`` with the 5-95 % bands of its riser load and speed.

    Sigma-point forecasts (:func:`~decel_drag_ros.physics.forecast.forecast` from the same
    state) at +1 sigma along each principal axis of the covariance of (C_init, V_i) (beta from
    each pair by Eq. 10) and of the start speed v0 give the forecast's standard deviation to
    first order, sigma_F(t) = sqrt(sum_j (F_j(t) - F(t))^2) (three forecasts more than the
    forecast itself); the riser load's band adds the measured
    load's own scatter (``uncertainty.load_noise`` times the load: cell noise, flutter, riser
    ringing) in quadrature; each band is the forecast +- :data:`Z_90` sigma, the load's
    widened to reach the cells' share of it, the forecast over the load scale s (the forecast
    is of the whole suspended mass; the canopy's own weight and inertia are carried by its
    drag, not by the riser: the cells measure about 1/s of it). A sigma point
    without a drag law (Eq. 10 unsolvable) or whose integration fails is replaced by its mirror
    point (-1 sigma), or left out.

    Parameters
    ----------
    center : Forecast
        The forecast of the estimate itself.
    drop : DropParameters
        The drop's constants.
    c_init, v_i, v_terminal : float
        The estimate (m/s).
    uncertainty : EstimateUncertainty
        Its standard errors.
    t0, v0, theta0, horizon, output_dt
        As :func:`~decel_drag_ros.physics.forecast.forecast` (s, m/s, rad, s, s).

    """
    cov = np.array([[uncertainty.c_init_std ** 2, uncertainty.c_init_v_i_covariance],
                    [uncertainty.c_init_v_i_covariance, uncertainty.v_i_std ** 2]])
    values, vectors = np.linalg.eigh(cov)
    steps = [(np.sqrt(max(value, 0.0)) * vectors[:, k], 0.0) for k, value in enumerate(values)]
    steps.append((np.zeros(2), uncertainty.speed_std))
    t = center.t
    var_load, var_speed = np.zeros(len(t)), np.zeros(len(t))
    for step, dv0 in steps:
        for sign in (1.0, -1.0):     # the mirror point only when this one has no forecast
            point = _sigma_point(drop=drop, c_init=c_init + sign * step[0],
                                 v_i=v_i + sign * step[1], v_terminal=v_terminal, t0=t0,
                                 v0=v0 + sign * dv0, theta0=theta0, horizon=horizon,
                                 output_dt=output_dt, t=t)
            if point is not None:
                var_load += (point[0] - center.riser_load) ** 2
                var_speed += (point[1] - center.speed) ** 2
                break
    load = center.riser_load
    half_load = Z_90 * np.sqrt(var_load + (uncertainty.load_noise * load) ** 2)
    half_speed = Z_90 * np.sqrt(var_speed)
    cells = load / uncertainty.load_scale
    return replace(center, riser_load_p05=np.minimum(load, cells) - half_load,
                   riser_load_p95=np.maximum(load, cells) + half_load,
                   speed_p05=center.speed - half_speed, speed_p95=center.speed + half_speed)


def _sigma_point(*, drop, c_init, v_i, v_terminal, t0, v0, theta0, horizon, output_dt, t):
    """(riser load, speed) of one sigma point on the times ``t`` (held after its end), or None."""
    try:
        beta = model.beta_exponent(c_init=c_init, cd_steady=drop.cd_steady, v_i=v_i,
                                   v_terminal=v_terminal)
        fc = forecast_module.forecast(drop, c_init=c_init, v_i=v_i, beta=beta, t0=t0, v0=v0,
                                      theta0=theta0, horizon=horizon, output_dt=output_dt,
                                      stop_fraction=0.01)
    except ValueError:
        return None
    if not len(fc.t):
        return None
    out = np.interp(t, fc.t, fc.riser_load), np.interp(t, fc.t, fc.speed)
    return out if np.isfinite(out[0]).all() and np.isfinite(out[1]).all() else None
