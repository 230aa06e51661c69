"""
Parachute inflation, Eqs. 17-19: drag area S C = b1 tau^6 + b0 along a ballistic trajectory.

From line stretch (tau = 0) to the end of inflation (tau = t_fill):

    m dV/dt = -1/2 rho (b1 tau^6 + b0) V^2 + W cos(theta)      (Eqs. 17, 18)
    d(theta)/dt = -g sin(theta) / |V|                            (Eq. 19)
    dh/dt = -V cos(theta),  dx/dt = V sin(theta)

with b1 = (S C_f - b0) / t_fill^6, and the total riser load F_r = W cos(theta) - m dV/dt
= 1/2 rho (b1 tau^6 + b0) V^2 (the t^6 law already holds the co-accelerated air, so Eq. 17
has no added-mass term).

:func:`fit_inflation` recovers b0, S C_f, t_fill and V(0) (and theta(0) if not given) from a
measured riser-load series by least squares, as the paper did by repeated simulation.
"""
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy.optimize import least_squares

from ..drop import STANDARD_GRAVITY, DropParameters
from .inflation_law import (  # noqa: F401  (re-exported: Eqs. 17-19)
    STEPS_PER_FILL, InflationTrajectory, drag_area, integrate_inflation)
from .trajectory import paper_drop


@dataclass(frozen=True)
class InflationFit:
    """
    Least-squares fit of the Eq. 18 inflation to a measured riser load (SI units).

    Attributes
    ----------
    b0 : float
        Drag area at line stretch, m^2.
    b1 : float
        (S C_f - b0) / t_fill^6, m^2/s^6.
    t_fill : float
        Inflation time, s after line stretch.
    sc_f : float
        Drag area at the end of inflation S C_f, m^2.
    v0, theta0 : float
        Speed (m/s) and flight-path angle from the vertical (rad) at line stretch.
    v_fill, theta_fill : float
        Speed and angle at t_fill.
    rms : float
        Root-mean-square residual of the riser load, N.
    t_line_stretch : float
        The line-stretch time used, on the input's clock, s.
    success : bool
        ``scipy.optimize.least_squares`` convergence flag.

    """

    b0: float
    b1: float
    t_fill: float
    sc_f: float
    v0: float
    theta0: float
    v_fill: float
    theta_fill: float
    rms: float
    t_line_stretch: float
    success: bool


def model_riser_load(drop: DropParameters, b0: float, sc_f: float, t_fill: float, v0: float,
                     theta0: float, tau, gravity: float = STANDARD_GRAVITY) -> np.ndarray:
    """
    Riser load of the paper's chained model at times ``tau`` since line stretch, N.

    Eqs. 17-19 up to t_fill, then Eq. 20 with C_init, V_i, beta from the end of inflation
    (:func:`trajectory.paper_drop`). If V(t_fill) <= V_T (no post-inflation deceleration, beta
    undefined) the canopy is continued at the constant drag area S C_f instead.
    """
    tau = np.asarray(tau, dtype=float)
    if tau[-1] <= t_fill:
        return integrate_inflation(drop, b0, (sc_f - b0) / t_fill ** 6, t_fill, v0, theta0, tau,
                                   gravity).riser_load
    spacing = float(np.median(np.diff(tau))) if len(tau) > 1 else t_fill / 50
    dt = min(max(spacing, t_fill / 500), t_fill / 10)  # model grid; F_r interpolated onto tau
    try:
        drop_run = paper_drop(drop, b0, sc_f, t_fill, v0, theta0, t_end=float(tau[-1]), dt=dt,
                              gravity=gravity)
    except ValueError:
        return integrate_inflation(drop, b0, (sc_f - b0) / t_fill ** 6, t_fill, v0, theta0, tau,
                                   gravity).riser_load
    return np.interp(tau, drop_run.t, drop_run.riser_load)


def _initial_guesses(tau, load, drop, theta0, v0_guess, gravity):
    """
    Return starting points from the data.

    For candidate (V(0), t_fill), integrate V from the measured load (m dV/dt = W cos(theta0) -
    F_r) and solve the then linear fit of b0, b1.
    """
    m, rho = drop.payload_mass, drop.air_density
    dtau = np.diff(tau, prepend=tau[0])
    # cumulative speed loss from the measured load (trapezoid), theta held at theta0
    mid = np.concatenate([[0.0], 0.5 * (load[1:] + load[:-1])])
    dv = np.cumsum(dtau * (gravity * math.cos(theta0) - mid / m))
    peak = tau[int(np.argmax(load))]
    t_candidates = [f * max(peak, tau[1]) for f in (1.0, 1.1, 1.25, 1.45, 1.7, 2.0)]
    t_candidates = [t for t in t_candidates if t <= tau[-1]] or [tau[-1]]
    if v0_guess is None:
        v_candidates = np.geomspace(max(5.0, 1.05 * float(-dv.min())), 200.0, 40)
    else:
        v_candidates = v0_guess * np.linspace(0.7, 1.3, 13)
    scored = []
    for v0 in v_candidates:
        v = v0 + dv
        if v.min() <= 1.0:
            continue
        q = 0.5 * rho * v * v
        for t_fill in t_candidates:
            basis = np.column_stack([q, q * np.minimum(tau, t_fill) ** 6])
            (b0, b1), *_ = np.linalg.lstsq(basis, load, rcond=None)
            if b0 <= 0 or b1 <= 0:
                continue
            cost = float(np.sum((basis @ (b0, b1) - load) ** 2))
            scored.append((cost, b0, b0 + b1 * t_fill ** 6, t_fill, float(v0)))
    scored.sort()
    return [s[1:] for s in scored]


def fit_inflation(t, riser_load, drop: DropParameters, theta0: Optional[float] = None,
                  v0_guess: Optional[float] = None, t_line_stretch: Optional[float] = None,
                  gravity: float = STANDARD_GRAVITY, starts: int = 3) -> InflationFit:
    """
    Fit b0, S C_f, t_fill and V(0) (and theta(0) if not given) to a measured riser load.

    The model is the paper's: Eqs. 17-19 up to t_fill, Eq. 20 after (:func:`model_riser_load`),
    so the series should run from line stretch to a little after the end of inflation. Starting
    points come from a linear scan (:func:`_initial_guesses`); the best ``starts`` of them are
    refined with ``scipy.optimize.least_squares`` (bounded trust region, soft-L1 loss for
    robustness to spikes) and the lowest-cost result returned.

    Parameters
    ----------
    t : array_like
        Sample times, s (any clock), increasing.
    riser_load : array_like
        Total riser load at ``t``, N.
    drop : DropParameters
        m, S, D, v_chute, C_D^steady, rho.
    theta0 : float, optional
        Flight-path angle from the vertical at line stretch, rad; fitted when None.
    v0_guess : float, optional
        A guess of V(0), m/s (e.g. the airspeed at line stretch); scanned over 5-200 m/s if None.
    t_line_stretch : float, optional
        Line-stretch time on the clock of ``t``; default ``t[0]``. Earlier samples are ignored.
    gravity : float, optional
        g, m/s^2.
    starts : int, optional
        Number of starting points refined.

    Returns
    -------
    InflationFit

    Raises
    ------
    ValueError
        Too few samples, non-finite data, or no usable starting point.

    """
    t = np.asarray(t, dtype=float)
    load = np.asarray(riser_load, dtype=float)
    if t.shape != load.shape or t.ndim != 1:
        raise ValueError(f't and riser_load must be 1-d arrays of one length '
                         f'(got shapes {t.shape} and {load.shape})')
    if not (np.isfinite(t).all() and np.isfinite(load).all()):
        raise ValueError('t and riser_load must be finite')
    t_ls = float(t[0]) if t_line_stretch is None else float(t_line_stretch)
    keep = t >= t_ls
    tau, load = t[keep] - t_ls, load[keep]
    if len(tau) < 10 or np.any(np.diff(tau) <= 0):
        raise ValueError(f'need at least 10 increasing samples after line stretch '
                         f'(got {len(tau)})')
    fit_theta = theta0 is None
    theta_guess = 1.0 if fit_theta else float(theta0)
    if not 0.0 <= theta_guess < math.pi:
        raise ValueError(f'theta0={theta0!r} must be in [0, pi) rad')
    guesses = _initial_guesses(tau, load, drop, theta_guess, v0_guess, gravity)
    if not guesses:
        raise ValueError('no inflation starting point fits the riser load '
                         '(does it start at line stretch?)')

    def unpack(x):
        b0, dsc, t_fill, v0 = x[:4]
        return b0, b0 + dsc, t_fill, v0, (x[4] if fit_theta else theta_guess)

    penalty = np.full(len(load), 10.0 * float(np.max(np.abs(load))))

    def residual(x):
        b0, sc_f, t_fill, v0, th0 = unpack(x)
        try:
            return model_riser_load(drop, b0, sc_f, t_fill, v0, th0, tau, gravity) - load
        except ValueError:  # a trial far outside the physical region (V fell to 0)
            return penalty

    lower = [1e-6, 1e-6, 3 * float(np.median(np.diff(tau))), 1.0] + ([0.0] if fit_theta else [])
    upper = [np.inf, np.inf, float(tau[-1]), 400.0] + ([math.pi - 1e-3] if fit_theta else [])
    f_scale = max(float(np.std(load)) * 0.02, 1e-6)
    best = None
    for b0, sc_f, t_fill, v0 in guesses[:starts]:
        x0 = [b0, sc_f - b0, min(max(t_fill, lower[2]), upper[2]), v0] + (
            [theta_guess] if fit_theta else [])
        x0 = np.clip(x0, np.array(lower) * (1 + 1e-9), upper)
        sol = least_squares(residual, x0, bounds=(lower, upper), x_scale=np.abs(x0),
                            diff_step=1e-5, loss='soft_l1', f_scale=f_scale, max_nfev=60)
        if best is None or sol.cost < best.cost:
            best = sol
    b0, sc_f, t_fill, v0, th0 = unpack(best.x)
    b1 = (sc_f - b0) / t_fill ** 6
    end = integrate_inflation(drop, b0, b1, t_fill, v0, th0, [0.0, t_fill], gravity)
    return InflationFit(b0=float(b0), b1=float(b1), t_fill=float(t_fill), sc_f=float(sc_f),
                        v0=float(v0), theta0=float(th0), v_fill=float(end.speed[-1]),
                        theta_fill=float(end.theta[-1]),
                        rms=float(np.sqrt(np.mean(best.fun ** 2))), t_line_stretch=t_ls,
                        success=bool(best.success))
