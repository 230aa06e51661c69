"""End of inflation, C_init and V_i from the whole inflation history, on elastic risers.

The riser load T carries the canopy's drag, but the payload's speed V_p (what the fused airspeed
and load integral give) is not the canopy's speed V_c: on an elastic riser of stiffness k they
differ by the riser's stretch rate, V_c = V_p - ds/dt with s = T/k (quasi-static stretch; the
canopy is light next to the payload). During a fast opening dT/dt / k reaches tens of per cent of
V, so the drag area measured with the payload's speed is distorted around the load peak and at
t_f (riser ringing adds to that). This module fits the paper's inflation history to the measured
drag area A(t) = 2 T / (rho V_c^2) for a grid of riser compliances 1/k:

* up to t_f (Eq. 18): A = b0 + b1 tau^6, tau the time since line stretch;
* after t_f (Eqs. 9, 20): A = kappa A_f (V_c / V_c(t_f))^(beta - 2), with A_f = b0 + b1 t_fill^6
  the drag area at full inflation (continuous), kappa = m / (m + rho v_chute) the share of the
  drag the riser still carries once the added air mass moves with the canopy (Eq. 20), and beta
  from Eq. 10 with the post-t_f level;

and picks the compliance and t_f with the smallest residual. The right compliance makes the
measured drag area follow the t^6 law through the load peak; the wrong one bends it. For each
compliance every candidate t_f is scored at once from cumulative sums (the model is linear in
b0 and b1 for a given t_f), so one identification costs a few milliseconds.

All quantities SI. Nothing here knows about ROS, messages or the estimator's state.
"""
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy.signal import savgol_filter

#: stretch-rate scales searched: max |dT/dt| / k as a fraction of the payload speed at the peak
STRETCH_FRACTIONS = np.linspace(0.0, 0.9, 46)
#: smoothing width of the load and its derivative, s (riser ringing above ~50 Hz averages out)
SMOOTHING_WIDTH = 0.02
#: the t^6 fit starts this fraction of the way from line stretch to the load peak (the snatch
#: at line stretch and the pack's drag area before it are not part of Eq. 18)
PRE_FIT_START = 0.15
#: b0 is measured where tau <= this share of the fill time (the t^6 term below 5 % of A_f)
EARLY_SHARE = 0.6
#: most candidate end-of-inflation times scored per identification
MAX_CANDIDATES = 120
#: the drag area must grow at least this many times from the start of the t^6 fit to t_f
#: (b0 is 1-8 % of S and C_init is near or above C_D^steady, so a real opening grows ~10x)
MIN_AREA_GROWTH = 3.0
#: physical range of C_init outside which an identification is rejected
MIN_C_INIT, MAX_C_INIT = 0.1, 10.0


@dataclass(frozen=True)
class InflationEnd:
    """The identified end of inflation (SI units).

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
    load_f : float
        Riser load of the fitted model just before t_f, N.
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
    load_f: float
    rms: float
    post_samples: int


def smoothed_load(t: np.ndarray, load: np.ndarray, width: float = SMOOTHING_WIDTH):
    """Savitzky-Golay smoothed load and its time derivative (N, N/s) on a near-uniform grid.

    Parameters
    ----------
    t : numpy.ndarray
        Sample times, s (increasing).
    load : numpy.ndarray
        Total riser load, N.
    width : float
        Window length, s (at least 5 samples, odd).
    """
    n = len(t)
    dt = float(t[-1] - t[0]) / max(n - 1, 1)
    window = max(int(round(width / max(dt, 1e-9))) | 1, 5)
    if window > n:
        window = n if n % 2 else n - 1
    if window < 3:
        return load.copy(), np.gradient(load, t) if n > 1 else np.zeros(n)
    order = min(2, window - 1)
    return (savgol_filter(load, window, order),
            savgol_filter(load, window, order, deriv=1, delta=max(dt, 1e-9)))


def identify_inflation_end(*, t: np.ndarray, load: np.ndarray, payload_speed: np.ndarray,
                           t_line_stretch: float, air_density: float, canopy_area: float,
                           mass: float, chute_air_volume: float, cd_steady: float,
                           v_terminal: float, min_post: float,
                           fixed_t_f: Optional[float] = None) -> Optional[InflationEnd]:
    """Fit the inflation history and locate t_f (see the module docstring).

    Parameters
    ----------
    t, load, payload_speed : numpy.ndarray
        Load sample times (s), total riser load (N) and the payload's fused speed (m/s), from
        before line stretch to now.
    t_line_stretch : float
        Line stretch, s.
    air_density, canopy_area, mass, chute_air_volume, cd_steady, v_terminal : float
        rho (kg/m^3), S (m^2), m (kg), v_chute (m^3), C_D^steady, V_T (m/s).
    min_post : float
        Data after a candidate t_f needed to score it, s.
    fixed_t_f : float, optional
        Score only this t_f (a refinement with a refitted speed); None searches from before the
        load peak to ``min_post`` before the last sample.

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
    smooth, slope = smoothed_load(t, load)
    tau = t - t_line_stretch
    i_peak = int(np.argmax(smooth))
    tau_peak = max(float(tau[i_peak]), 1e-3)
    if fixed_t_f is None:
        lo, hi = t_line_stretch + 0.7 * tau_peak, float(t[-1]) - min_post
        if hi <= lo:
            return None
        cand = np.linspace(lo, hi, min(MAX_CANDIDATES, max(int((hi - lo) / 2e-4), 2)))
    else:
        cand = np.array([float(fixed_t_f)])
    pre_from = int(np.searchsorted(tau, PRE_FIT_START * tau_peak))
    slope_max = float(np.max(np.abs(slope[pre_from:]))) if n > pre_from else 0.0
    v_peak = float(v_p[i_peak])
    history = dict(t=t, load=load, v_p=v_p, slope=slope, tau6=tau ** 6, pre_from=pre_from,
                   t_line_stretch=t_line_stretch,
                   air_density=air_density, kappa=mass / (mass + air_density * chute_air_volume),
                   canopy_area=canopy_area, cd_steady=cd_steady, v_terminal=v_terminal)
    best = None
    for fraction in STRETCH_FRACTIONS:
        compliance = fraction * v_peak / slope_max if slope_max > 0.0 else 0.0
        if fraction > 0.0 and compliance == 0.0:
            break
        scored = _best_candidate(history, compliance=compliance, cand=cand)
        if scored is not None and (best is None or scored[0] < best[1]):
            best = (compliance,) + scored
    if best is None:
        return None
    if len(cand) > 1:
        # refine t_f around the best candidate at a tenth of the grid (and of the samples)
        step = float(cand[1] - cand[0])
        fine = np.linspace(best[4] - step, best[4] + step, 21)
        fine = fine[(fine >= cand[0]) & (fine <= cand[-1])]
        scored = _best_candidate(history, compliance=best[0], cand=fine)
        if scored is not None and scored[0] <= best[1]:
            best = (best[0],) + scored
    compliance, sse, b0, b1, t_f = best
    tau_f = t_f - t_line_stretch
    area_f = b0 + b1 * tau_f ** 6
    v_c = v_p - slope * compliance
    area_start = 2.0 * float(smooth[pre_from]) / (air_density * float(v_c[pre_from]) ** 2)
    if not (math.isfinite(area_f) and area_f >= MIN_AREA_GROWTH * max(b0, area_start, 0.0)
            and MIN_C_INIT <= area_f / canopy_area <= MAX_C_INIT):
        return None   # no inflation in the data yet (e.g. the snatch at line stretch)
    # b0 from the early opening alone (there the t^6 term is small and the fit's intercept,
    # weighted by the large areas near t_f, is least certain); b1 keeps A_f
    area = 2.0 * load / (air_density * v_c * v_c)
    early = (tau >= PRE_FIT_START * tau_peak) & (tau <= EARLY_SHARE * tau_f)
    if early.sum() >= 5:
        b0 = float(np.median(area[early] - b1 * tau[early] ** 6))
        b1 = (area_f - b0) / tau_f ** 6
    v_i_payload = float(np.interp(t_f, t, v_p))
    # the stretch rate just before t_f (one-sided: the load turns at t_f)
    left = (t <= t_f) & (t > t_f - SMOOTHING_WIDTH)
    if left.sum() >= 3:
        rate = float(np.polyfit(t[left] - t_f, load[left], 1)[0])
    else:
        rate = float(np.interp(t_f, t, slope))
    v_i = v_i_payload - rate * compliance
    if not v_i > 0.0:
        return None
    return InflationEnd(t_inflation_end=float(t_f), c_init=area_f / canopy_area, v_i=v_i,
                        v_i_payload=v_i_payload, b0=float(b0), b1=float(b1),
                        riser_compliance=float(compliance),
                        load_f=0.5 * air_density * area_f * v_i * v_i,
                        rms=math.sqrt(max(sse, 0.0)),
                        post_samples=int(n - np.searchsorted(t, t_f, side='right')))


def _best_candidate(history: dict, *, compliance: float, cand: np.ndarray):
    """The best of the candidate times ``cand`` for one riser compliance:
    ``(mean squared residual, b0, b1, t_f)``, or None (no physical speed, no valid fit)."""
    h = history
    v_c = h['v_p'] - h['slope'] * compliance
    if np.any(v_c[h['pre_from']:] < 1.0):
        return None
    area = 2.0 * h['load'] / (h['air_density'] * v_c * v_c)
    scored = _score_candidates(area=area, t=h['t'], tau6=h['tau6'], v_c=v_c, cand=cand,
                               t_line_stretch=h['t_line_stretch'],
                               pre_from=h['pre_from'], kappa=h['kappa'],
                               canopy_area=h['canopy_area'], cd_steady=h['cd_steady'],
                               v_terminal=h['v_terminal'])
    if scored is None:
        return None
    k, sse, b0, b1 = scored
    return sse, b0, b1, float(cand[k])


def _score_candidates(*, area, t, tau6, v_c, cand, t_line_stretch, pre_from, kappa,
                      canopy_area, cd_steady, v_terminal):
    """Best candidate of one compliance: ``(index into cand, mean squared residual, b0, b1)``.

    For a candidate time t_f the residual is that of the two-parameter least squares
    A[i] ~ b0 + b1 tau6[i] (samples from pre_from up to t_f) and
    A[i] ~ kappa (b0 + b1 tau_f^6) g_i (samples after t_f),
    g_i = 1 + (beta - 2) (V_c[i] / V_c(t_f) - 1) (Eq. 9 linearised about V_i), all candidates at
    once from cumulative sums.
    """
    a, x = area[pre_from:], tau6[pre_from:]
    v = v_c[pre_from:]
    jj = np.searchsorted(t, cand, side='right') - 1 - pre_from   # last sample up to t_f
    ok = (jj >= 5) & (jj < len(a) - 2)
    if not ok.any():
        return None
    jj = jj[ok]
    cand_idx = np.flatnonzero(ok)
    t_f = cand[ok]

    def csum(values):
        return np.concatenate([[0.0], np.cumsum(values)])

    c1, cx, cxx, ca, cax, caa = (csum(q) for q in (np.ones_like(a), x, x * x, a, a * x, a * a))
    cv, cvv, cav = csum(v), csum(v * v), csum(a * v)
    total = len(a)
    e = jj + 1                                   # pre samples: [0, e)
    pre = (c1[e], cx[e], cxx[e], ca[e], cax[e], caa[e])
    # post samples [e, total): sums of 1, v, v^2, a, a v, a^2
    n_post = total - e
    s_v, s_vv = cv[-1] - cv[e], cvv[-1] - cvv[e]
    s_a, s_av, s_aa = ca[-1] - ca[e], cav[-1] - cav[e], caa[-1] - caa[e]
    has_post = n_post >= 2
    v_f = np.interp(t_f, t, v_c)
    x_f = (t_f - t_line_stretch) ** 6
    # beta from the post-t_f level of the drag area (Eq. 10), clipped to a physical range
    level = np.where(has_post, s_a / np.maximum(n_post, 1), a[jj]) / kappa
    ratio = np.maximum(level / canopy_area / cd_steady, 1e-3)
    speed_ratio = np.maximum(v_f / v_terminal, 1.05)
    beta = np.clip(2.0 + np.log(ratio) / np.log(speed_ratio), 0.0, 12.0)
    # g_i = 1 + (beta - 2)(v_i / v_f - 1) = p + q v_i
    q = (beta - 2.0) / v_f
    p = 1.0 - (beta - 2.0)
    s_gg = p * p * n_post + 2 * p * q * s_v + q * q * s_vv
    s_ag = p * s_a + q * s_av
    k2 = kappa * kappa
    # normal equations in (b0, b1): post columns kappa g and kappa g x_f
    g00 = pre[0] + k2 * s_gg
    g01 = pre[1] + k2 * s_gg * x_f
    g11 = pre[2] + k2 * s_gg * x_f * x_f
    r0 = pre[3] + kappa * s_ag
    r1 = pre[4] + kappa * s_ag * x_f
    det = g00 * g11 - g01 * g01
    good = has_post & (np.abs(det) > 1e-300 * np.maximum(g00 * g11, 1e-300))
    if not good.any():
        return None
    with np.errstate(divide='ignore', invalid='ignore'):
        b0 = (g11 * r0 - g01 * r1) / det
        b1 = (g00 * r1 - g01 * r0) / det
        sse = (pre[5] + s_aa - 2 * (b0 * r0 + b1 * r1)
               + b0 * b0 * g00 + 2 * b0 * b1 * g01 + b1 * b1 * g11) / total
    good &= (b1 > 0.0) & np.isfinite(sse) & (b0 + b1 * x_f > 0.0)
    if not good.any():
        return None
    sse = np.where(good, sse, np.inf)
    k = int(np.argmin(sse))
    return int(cand_idx[k]), float(sse[k]), float(b0[k]), float(b1[k])
