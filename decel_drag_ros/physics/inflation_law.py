"""
Parachute inflation, Eqs. 17-19.

Drag area S C = b1 tau^6 + b0 along a ballistic trajectory, integrated from line stretch
(:func:`integrate_inflation`).

The equations are in :mod:`decel_drag_ros.physics.inflation`, which re-exports these names and
holds the inflation fit (it builds on :mod:`decel_drag_ros.physics.trajectory`, which builds on
this module).
"""
import math
from dataclasses import dataclass

import numpy as np

from ..drop import STANDARD_GRAVITY, DropParameters

#: fixed RK4 steps per fill time (Eqs. 17-19). S C changes on a t_fill/6 scale near the end of
#: inflation, so the relative error is ~ (6 / STEPS_PER_FILL)^4 ~ 1e-8; a fixed step makes the
#: solution a smooth function of the parameters, as the finite-difference fit needs.
STEPS_PER_FILL = 400


@dataclass(frozen=True)
class InflationTrajectory:
    """
    Eqs. 17-19 evaluated at the requested times (SI units).

    Attributes
    ----------
    t : numpy.ndarray
        Time since line stretch tau, s.
    speed, theta, altitude, downrange : numpy.ndarray
        V (m/s), flight-path angle from the vertical (rad), altitude and horizontal distance
        relative to line stretch (m).
    drag_area : numpy.ndarray
        S C = b1 tau^6 + b0 (Eq. 18), held at S C_f after t_fill, m^2.
    riser_load : numpy.ndarray
        F_r = W cos(theta) - m dV/dt = 1/2 rho S C V^2, N.
    acceleration : numpy.ndarray
        dV/dt, m/s^2.

    """

    t: np.ndarray
    speed: np.ndarray
    theta: np.ndarray
    altitude: np.ndarray
    downrange: np.ndarray
    drag_area: np.ndarray
    riser_load: np.ndarray
    acceleration: np.ndarray


def _check_positive(name, value):
    if not (isinstance(value, (int, float, np.floating)) and math.isfinite(value) and value > 0):
        raise ValueError(f'{name}={value!r} must be a finite number > 0')
    return float(value)


def drag_area(tau, b0, b1, t_fill):
    """Eq. 18: S C = b1 tau^6 + b0 for 0 <= tau <= t_fill, S C_f = b1 t_fill^6 + b0 after, m^2."""
    tau = np.minimum(np.asarray(tau, dtype=float), t_fill)
    return b1 * tau ** 6 + b0


def _rk4_hermite(half_rho_over_m, b0, b1, t_fill, v0, theta0, t, gravity):
    """
    Fixed-step RK4 of Eqs. 17-19 (state V, theta, h, x), cubic Hermite output at ``t``.

    Returns the (4, len(t)) states. Steps are t_fill / STEPS_PER_FILL, so one lands on t_fill.
    """
    sin, cos = math.sin, math.cos

    def rhs(tau, v, th):
        if not v > 0.0:
            raise ValueError(f'the speed fell to {v!r} m/s during inflation (Eq. 19 needs V > 0)')
        sc = b1 * min(tau, t_fill) ** 6 + b0
        c, s = cos(th), sin(th)
        return gravity * c - half_rho_over_m * sc * v * v, -gravity * s / v, -v * c, v * s

    h = t_fill / STEPS_PER_FILL
    n = max(1, math.ceil(float(t[-1]) / h - 1e-9))
    nodes = np.empty((n + 1, 4))
    slopes = np.empty((n + 1, 4))
    v, th, alt, x = v0, theta0, 0.0, 0.0
    f = rhs(0.0, v, th)
    nodes[0] = (v, th, alt, x)
    slopes[0] = f
    for i in range(n):
        tau = i * h
        k2 = rhs(tau + 0.5 * h, v + 0.5 * h * f[0], th + 0.5 * h * f[1])
        k3 = rhs(tau + 0.5 * h, v + 0.5 * h * k2[0], th + 0.5 * h * k2[1])
        k4 = rhs(tau + h, v + h * k3[0], th + h * k3[1])
        v += h / 6 * (f[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        th += h / 6 * (f[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        alt += h / 6 * (f[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        x += h / 6 * (f[3] + 2 * k2[3] + 2 * k3[3] + k4[3])
        f = rhs(tau + h, v, th)
        nodes[i + 1] = (v, th, alt, x)
        slopes[i + 1] = f
    # cubic Hermite between nodes (the kink of S C at t_fill falls on a node)
    idx = np.minimum((t / h).astype(int), n - 1)
    u = (t / h - idx)[:, None]
    h00, h10 = (1 + 2 * u) * (1 - u) ** 2, u * (1 - u) ** 2 * h
    h01, h11 = u * u * (3 - 2 * u), u * u * (u - 1) * h
    return (h00 * nodes[idx] + h10 * slopes[idx] + h01 * nodes[idx + 1]
            + h11 * slopes[idx + 1]).T


def integrate_inflation(drop: DropParameters, b0: float, b1: float, t_fill: float, v0: float,
                        theta0: float, t,
                        gravity: float = STANDARD_GRAVITY) -> InflationTrajectory:
    """
    Integrate Eqs. 17-19 from line stretch and evaluate at times ``t``.

    Parameters
    ----------
    drop : DropParameters
        m (payload_mass) and rho (air_density) are used.
    b0 : float
        Drag area at line stretch S(0) C(0), m^2 (> 0).
    b1 : float
        (S C_f - b0) / t_fill^6, m^2/s^6 (>= 0).
    t_fill : float
        Inflation time t_f, s (> 0); beyond it the drag area stays S C_f (a fully open canopy
        at constant C; :func:`trajectory.paper_drop` continues with Eq. 20 instead).
    v0 : float
        Speed at line stretch V(0), m/s (> 0).
    theta0 : float
        Flight-path angle from the vertical at line stretch, rad, in [0, pi).
    t : array_like
        Times since line stretch, s, non-decreasing, >= 0.
    gravity : float, optional
        g, m/s^2.

    Returns
    -------
    InflationTrajectory

    """
    b0 = _check_positive('b0', b0)
    if not (isinstance(b1, (int, float, np.floating)) and math.isfinite(b1) and b1 >= 0):
        raise ValueError(f'b1={b1!r} must be a finite number >= 0')
    t_fill = _check_positive('t_fill', t_fill)
    v0 = _check_positive('v0', v0)
    if not (isinstance(theta0, (int, float, np.floating)) and 0.0 <= theta0 < math.pi):
        raise ValueError(f'theta0={theta0!r} must be in [0, pi) rad')
    t = np.asarray(t, dtype=float)
    if (t.ndim != 1 or len(t) == 0 or not np.isfinite(t).all() or t[0] < 0
            or np.any(np.diff(t) < 0)):
        raise ValueError('t must be a non-empty, non-decreasing array of times >= 0 s')
    m, rho = drop.payload_mass, drop.air_density
    w = m * gravity
    y = _rk4_hermite(0.5 * rho / m, b0, b1, t_fill, v0, theta0, t, gravity)
    speed, theta = y[0], y[1]
    area = drag_area(t, b0, b1, t_fill)
    riser = 0.5 * rho * area * speed * np.abs(speed)
    accel = (w * np.cos(theta) - riser) / m
    return InflationTrajectory(t=t, speed=speed, theta=theta, altitude=y[2], downrange=y[3],
                               drag_area=area, riser_load=riser, acceleration=accel)
