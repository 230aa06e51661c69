"""
End of inflation, C_init and V_i from the whole inflation history, on elastic risers.

The riser load T carries the canopy's drag, but the payload's speed V_p (what the fused airspeed
and load integral give) is not the canopy's speed V_c: on an elastic riser of stiffness k they
differ by the riser's stretch rate, V_c = V_p - ds/dt with s = T/k (quasi-static stretch; the
canopy is light next to the payload). During a fast opening dT/dt / k reaches tens of per cent of
V, so the drag area measured with the payload's speed is distorted around the load peak and at
t_f (riser ringing adds to that). This module fits the paper's inflation history to the measured
drag area A(t) = 2 T / (rho V_c^2) for a grid of riser compliances 1/k:

* up to t_f (Eq. 18): A = b0 + b1 tau^6, tau the time since line stretch;
* after t_f: A = A_f + c1 (t - t_f), continuous at t_f, A_f = b0 + b1 t_fill^6.
  Once inflated, the canopy's drag area follows Eq. 9, but the riser load does not follow it at
  once: the added air mass rho v_chute that joins the canopy (Eq. 20) takes a share of the drag
  over a riser period or so (the heavier canopy rings at a lower frequency). A free slope
  absorbs the start of that transition; the kink where the t^6 growth stops is t_f;

and picks the compliance and t_f with the smallest residual. The right compliance makes the
measured drag area follow the t^6 law through the load peak; the wrong one bends it. The
stretch rate is taken from a one-sided (causal) derivative of the load, so that the fall of the
load after t_f does not leak into the drag area before it. For each compliance every candidate
t_f is scored at once from cumulative sums (the model is linear in b0, b1, c1 for a given t_f),
so one identification costs a few milliseconds. C_init = A_f / S is the drag area at the
kink, V_i the canopy's speed there.

All quantities SI. Nothing here knows about ROS, messages or the estimator's state.
"""
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy.signal import savgol_coeffs, savgol_filter

#: stretch-rate scales searched: max |dT/dt| / k as a fraction of the payload speed at the peak
STRETCH_FRACTIONS = np.linspace(0.0, 0.9, 46)
#: smoothing width of the load and its derivative, s (riser ringing above ~50 Hz averages out)
SMOOTHING_WIDTH = 0.02
#: the t^6 fit starts this fraction of the way from line stretch to the load peak (the snatch
#: at line stretch and the pack's drag area before it are not part of Eq. 18)
PRE_FIT_START = 0.15
#: b0 is measured where tau <= this share of the fill time (the t^6 term below 5 % of A_f)
EARLY_SHARE = 0.6
#: free terms of the post-t_f curve: 1 a slope (2 would add a curvature, which a few samples
#: after t_f cannot pin down)
POST_TERMS = 1
#: most candidate end-of-inflation times scored per identification
MAX_CANDIDATES = 60
#: the drag area must grow at least this many times from the start of the t^6 fit to t_f
#: (b0 is 1-8 % of S and C_init is near or above C_D^steady, so a real opening grows ~10x)
MIN_AREA_GROWTH = 3.0
#: physical range of C_init outside which an identification is rejected
MIN_C_INIT, MAX_C_INIT = 0.1, 10.0


@dataclass(frozen=True)
class InflationEnd:
    """
    The identified end of inflation (SI units).

    Attributes
    ----------
    t_inflation_end : float
        t_f on the inputs' clock, s.
    c_init : float
        Drag area at t_f over S (Eq. 18 at t_fill; Eq. 9's C_init).
    v_i : float
        The canopy's speed at t_f, m/s: the payload's less the riser's stretch rate.
    v_i_payload : float
        The payload's (fused) speed at t_f, m/s.
    b0, b1 : float
        Eq. 18's coefficients, m^2 and m^2/s^6 (tau from line stretch).
    riser_compliance : float
        Identified 1/k of the riser, m/N (0: a rigid riser fits best).
    rms : float
        Root-mean-square residual of the drag-area fit, m^2.
    post_samples : int
        Load samples after t_f that the fit used.

    """

    t_inflation_end: float
    c_init: float
    v_i: float
    v_i_payload: float
    b0: float
    b1: float
    riser_compliance: float
    rms: float
    post_samples: int


def _window(t: np.ndarray, width: float) -> int:
    """
    Odd Savitzky-Golay window of about ``width`` s on the grid of ``t``.

    (5 samples or more, at most the data).
    """
    n = len(t)
    dt = float(t[-1] - t[0]) / max(n - 1, 1)
    window = max(int(round(width / max(dt, 1e-9))) | 1, 5)
    return min(window, n if n % 2 else n - 1)


def smoothed_load(t: np.ndarray, load: np.ndarray,
                  width: float = SMOOTHING_WIDTH) -> np.ndarray:
    """
    Savitzky-Golay smoothed load (quadratic, about ``width`` s), N, on a near-uniform grid.

    Parameters
    ----------
    t : numpy.ndarray
        Sample times, s (increasing).
    load : numpy.ndarray
        Total riser load, N.
    width : float
        Window length, s (at least 5 samples, odd).

    """
    window = _window(t, width)
    if window < 3:
        return load.copy()
    return savgol_filter(load, window, min(2, window - 1))


def causal_load_rate(t: np.ndarray, load: np.ndarray, width: float = SMOOTHING_WIDTH):
    """
    dT/dt from a quadratic fitted to the ``width`` s up to each sample.

    (no later sample is used, so the fall of the load after a kink does not reach back before it),
    N/s.
    """
    window = _window(t, width)
    if window < 3:
        return np.gradient(load, t) if len(t) > 1 else np.zeros(len(t))
    dt = max(float(t[-1] - t[0]) / (len(t) - 1), 1e-9)
    coeffs = savgol_coeffs(window, min(2, window - 1), deriv=1, delta=dt, pos=window - 1,
                           use='dot')
    rate = np.empty(len(load))
    rate[window - 1:] = np.correlate(load, coeffs, mode='valid')
    rate[:window - 1] = rate[window - 1]
    return rate


def identify_inflation_end(*, t: np.ndarray, load: np.ndarray, payload_speed: np.ndarray,
                           t_line_stretch: float, air_density: float, canopy_area: float,
                           min_post: float, v_terminal: Optional[float] = None,
                           fixed_t_f: Optional[float] = None) -> Optional[InflationEnd]:
    """
    Fit the inflation history and locate t_f (see the module docstring).

    Parameters
    ----------
    t, load, payload_speed : numpy.ndarray
        Load sample times (s), total riser load (N) and the payload's fused speed (m/s), from
        before line stretch to now.
    t_line_stretch : float
        Line stretch, s.
    air_density, canopy_area : float
        rho (kg/m^3) and S (m^2).
    min_post : float
        Data after a candidate t_f needed to score it, s.
    fixed_t_f : float, optional
        Score only this t_f (a refinement with a refitted speed); None searches from before the
        load peak to ``min_post`` before the last sample.
    v_terminal : float, optional
        V_T, m/s: the search ends where the payload speed first falls below it (a deceleration
        by Eq. 9 starts above V_T); None searches to the end.

    Returns
    -------
    InflationEnd or None
        None when there is not yet enough data (or no physical speed) to fit.

    """
    sel = t >= t_line_stretch
    t, load, v_p = t[sel], load[sel], payload_speed[sel]
    n = len(t)
    if n < 20 or not np.all(np.isfinite(v_p)) or not np.all(np.isfinite(load)):
        return None
    smooth = smoothed_load(t, load)
    rate = causal_load_rate(t, load)
    tau = t - t_line_stretch
    i_peak = int(np.argmax(smooth))
    tau_peak = max(float(tau[i_peak]), 1e-3)
    if fixed_t_f is None:
        lo, hi = t_line_stretch + 0.7 * tau_peak, float(t[-1]) - min_post
        below = np.flatnonzero(v_p < v_terminal) if v_terminal is not None else []
        if len(below):
            hi = min(hi, float(t[below[0]]))
        if hi <= lo:
            return None
        cand = np.linspace(lo, hi, min(MAX_CANDIDATES, max(int((hi - lo) / 2e-4), 2)))
    else:
        cand = np.array([float(fixed_t_f)])
    pre_from = int(np.searchsorted(tau, PRE_FIT_START * tau_peak))
    rate_max = float(np.max(np.abs(rate[pre_from:]))) if n > pre_from else 0.0
    v_peak = float(v_p[i_peak])
    history = dict(t=t, load=load, v_p=v_p, rate=rate, pre_from=pre_from,
                   air_density=air_density, sums=_time_sums(tau[pre_from:]))
    scale = v_peak / rate_max if rate_max > 0.0 else 0.0
    best = _best_fit(history, compliances=STRETCH_FRACTIONS * scale, cand=cand)
    if best is None:
        return None
    if len(cand) > 1:
        # refine t_f around the best candidate at a tenth of the grid
        step = float(cand[1] - cand[0])
        fine = np.linspace(best[4] - step, best[4] + step, 21)
        fine = fine[(fine >= cand[0]) & (fine <= cand[-1])]
        refined = _best_fit(history, compliances=np.array([best[0]]), cand=fine)
        if refined is not None and refined[1] <= best[1]:
            best = refined
    compliance, sse, b0, b1, t_f = best
    tau_f = t_f - t_line_stretch
    area_f = b0 + b1 * tau_f ** 6
    v_c = v_p - rate * compliance
    area = 2.0 * load / (air_density * v_c * v_c)
    area_start = 2.0 * float(smooth[pre_from]) / (air_density * float(v_c[pre_from]) ** 2)
    if not (math.isfinite(area_f) and area_f >= MIN_AREA_GROWTH * max(b0, area_start, 0.0)
            and MIN_C_INIT <= area_f / canopy_area <= MAX_C_INIT):
        return None   # no inflation in the data yet (e.g. the snatch at line stretch)
    # b0 from the early opening alone (there the t^6 term is small and the fit's intercept,
    # weighted by the large areas near t_f, is least certain); b1 keeps A_f
    early = (tau >= PRE_FIT_START * tau_peak) & (tau <= EARLY_SHARE * tau_f)
    if early.sum() >= 5:
        b0 = float(np.median(area[early] - b1 * tau[early] ** 6))
        b1 = (area_f - b0) / tau_f ** 6
    v_i = float(np.interp(t_f, t, v_c))
    if not v_i > 0.0:
        return None
    return InflationEnd(t_inflation_end=float(t_f), c_init=area_f / canopy_area, v_i=v_i,
                        v_i_payload=float(np.interp(t_f, t, v_p)), b0=float(b0),
                        b1=float(b1), riser_compliance=float(compliance),
                        rms=math.sqrt(max(sse, 0.0)),
                        post_samples=int(n - np.searchsorted(t, t_f, side='right')))


def _best_fit(history: dict, *, compliances: np.ndarray, cand: np.ndarray):
    """
    Return the best riser compliance and candidate time.

    ``(compliance, mean squared residual, b0, b1, t_f)``, or None (no physical speed, no valid
    fit).
    """
    h = history
    v_c = h['v_p'][None, :] - h['rate'][None, :] * compliances[:, None]
    physical = np.all(v_c[:, h['pre_from']:] >= 1.0, axis=1)
    if not physical.any():
        return None
    compliances, v_c = compliances[physical], v_c[physical]
    area = 2.0 * h['load'][None, :] / (h['air_density'] * v_c * v_c)
    scored = _score_candidates(area=area, t=h['t'], sums=h['sums'], cand=cand,
                               pre_from=h['pre_from'])
    if scored is None:
        return None
    i, k, sse, b0, b1 = scored
    return float(compliances[i]), sse, b0, b1, float(cand[k])


def _csum(values):
    """Cumulative sums with a leading 0: sum of values[:i] at i."""
    return np.concatenate([[0.0], np.cumsum(values)])


def _time_sums(x: np.ndarray) -> dict:
    """
    Return what :func:`_score_candidates` needs of the sample times x = tau alone.

    X, x^6 and the cumulative sums of 1, x^6, x^12 and of x^k, k <= 4.
    """
    x6 = x ** 6
    return dict(x=x, x6=x6, c6=_csum(x6), c12=_csum(x6 * x6),
                px=[_csum(x ** k) for k in range(5)])


def _score_candidates(*, area, t, sums, cand, pre_from):
    """
    Best compliance and candidate.

    ``(row of area, index into cand, mean squared residual, b0, b1)``; ``area`` holds one drag-area
    series per compliance (rows).

    For a candidate time t_f (tau_f after line stretch) the residual is that of the least
    squares A[i] ~ b0 + b1 tau[i]^6 (samples from pre_from up to t_f) and
    A[i] ~ b0 + b1 tau_f^6 + c1 u (+ c2 u^2), u = tau[i] - tau_f (samples after t_f), for every
    compliance and candidate at once: the normal equations come from cumulative sums.
    """
    a, x = area[:, pre_from:], sums['x']
    jj = np.searchsorted(t, cand, side='right') - 1 - pre_from   # last sample up to t_f
    ok = (jj >= 5) & (jj < a.shape[1] - 3)
    if not ok.any():
        return None
    jj = jj[ok]
    cand_idx = np.flatnonzero(ok)
    f = cand[ok] - t[pre_from] + x[0]            # tau_f
    x6 = sums['x6']
    px = sums['px']
    e = jj + 1                                   # pre samples [0, e), post [e, len)

    def csum(values):
        return np.concatenate([np.zeros((values.shape[0], 1)), np.cumsum(values, axis=1)],
                              axis=1)

    pre_1, pre_x6, pre_x12 = px[0][e], sums['c6'][e], sums['c12'][e]     # (K,)
    pre_a, pre_ax6 = csum(a)[:, e], csum(a * x6)[:, e]                   # (C, K)
    # post sums of x^k (k <= 4) and a x^k (k <= 2), to expand u = x - tau_f
    sx = [p[-1] - p[e] for p in px]
    pa = [csum(a), csum(a * x), csum(a * x * x)]
    sa = [p[:, -1:] - p[:, e] for p in pa]
    su = [sx[0],
          sx[1] - f * sx[0],
          sx[2] - 2 * f * sx[1] + f * f * sx[0],
          sx[3] - 3 * f * sx[2] + 3 * f * f * sx[1] - f ** 3 * sx[0],
          sx[4] - 4 * f * sx[3] + 6 * f * f * sx[2] - 4 * f ** 3 * sx[1] + f ** 4 * sx[0]]
    sau = [sa[0], sa[1] - f * sa[0], sa[2] - 2 * f * sa[1] + f * f * sa[0]]
    f6 = f ** 6
    # unknowns (b0, b1, c1, c2); pre columns (1, x^6, 0, 0), post columns (1, f^6, u, u^2);
    # the Gram matrix depends on the candidate only, the right-hand side on both
    g = np.empty((len(f), 4, 4))
    g[:, 0, 0] = pre_1 + su[0]
    g[:, 0, 1] = pre_x6 + f6 * su[0]
    g[:, 1, 1] = pre_x12 + f6 * f6 * su[0]
    g[:, 0, 2] = su[1]
    g[:, 0, 3] = su[2]
    g[:, 1, 2] = f6 * su[1]
    g[:, 1, 3] = f6 * su[2]
    g[:, 2, 2] = su[2]
    g[:, 2, 3] = su[3]
    g[:, 3, 3] = su[4]
    for i, j in ((1, 0), (2, 0), (3, 0), (2, 1), (3, 1), (3, 2)):
        g[:, i, j] = g[:, j, i]
    r = np.stack([pre_a + sau[0], pre_ax6 + f6 * sau[0], sau[1], sau[2]], axis=2)  # (C, K, 4)
    m = 2 + POST_TERMS
    g, r = g[:, :m, :m], r[:, :, :m]
    scale = np.sqrt(np.maximum(np.diagonal(g, axis1=1, axis2=2), 1e-300))      # (K, m)
    gs = g / (scale[:, :, None] * scale[:, None, :]) + 1e-12 * np.eye(m)
    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
        try:
            inverse = np.linalg.inv(gs)                                        # (K, m, m)
        except np.linalg.LinAlgError:
            return None
        coef = np.einsum('kij,ckj->cki', inverse, r / scale[None]) / scale[None]
        aa = np.einsum('ci,ci->c', a, a)[:, None]
        sse = (aa - np.einsum('cki,cki->ck', coef, r)) / a.shape[1]
    b0, b1 = coef[..., 0], coef[..., 1]
    good = (b1 > 0.0) & np.isfinite(sse) & (b0 + b1 * f6 > 0.0)
    if not good.any():
        return None
    sse = np.where(good, sse, np.inf)
    i, k = np.unravel_index(int(np.argmin(sse)), sse.shape)
    return int(i), int(cand_idx[k]), float(sse[i, k]), float(b0[i, k]), float(b1[i, k])
