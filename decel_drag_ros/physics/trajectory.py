"""
The paper's ideal drop: inflation (Eqs. 17-19) chained into the deceleration of Eq. 20.

Inflation runs from line stretch to t_fill with S C = b1 tau^6 + b0. Its end fixes, with no
further tuning (as in the paper), the post-inflation drag law of Eqs. 9-10:
C_init = S C_f / S, V_i = V(t_fill), V_T from C_D^steady, beta by Eq. 10. Eqs. 19-20 (with the
added air mass rho v_chute) then run to terminal speed. :func:`paper_drop` returns the whole
time series and the drop's Table-3 row.
"""
from dataclasses import dataclass
from typing import List, NamedTuple, Optional

import numpy as np

from . import model
from ..drop import STANDARD_GRAVITY, DropParameters
from .forecast import forecast
from .inflation_law import integrate_inflation


class Table3Row(NamedTuple):
    """
    One column of the paper's Table 3.

    C_init/C_D^steady, V_i/V_f (V_f = V_T), beta, delta(t_i).
    """

    c_init_ratio: float
    speed_ratio: float
    beta: float
    delta_i: float


@dataclass(frozen=True)
class DropTrajectory:
    """
    Time series of a chained drop (SI units), time since line stretch.

    ``t`` holds t_fill twice (end of inflation, start of Eq. 20): the riser load is
    discontinuous there, as the added air mass of Eq. 20 starts to act.

    Attributes
    ----------
    t, speed, theta, altitude, downrange : numpy.ndarray
        s, m/s, rad from the vertical, m relative to line stretch, m.
    drag : numpy.ndarray
        F_D, N: 1/2 rho S C V^2 with the Eq. 18 drag area, then the Eq. 9 law.
    riser_load : numpy.ndarray
        F_r = W cos(theta) - m dV/dt, N.
    drag_function : numpy.ndarray
        C(t) = F_D / (1/2 rho S V^2) (Eq. 1): S C(t) / S during inflation, Eq. 9 after.
    inflated : numpy.ndarray
        bool, True from the start of the post-inflation phase on.
    b0, b1, t_fill, c_init, v_i, v_terminal, beta, delta_i : float
        Inflation parameters (m^2, m^2/s^6, s) and the post-inflation model (Eqs. 9-10, 6).
    table3 : Table3Row
    checks : list of model.Check
        The paper's validity requirements for this drop.

    """

    t: np.ndarray
    speed: np.ndarray
    theta: np.ndarray
    altitude: np.ndarray
    downrange: np.ndarray
    drag: np.ndarray
    riser_load: np.ndarray
    drag_function: np.ndarray
    inflated: np.ndarray
    b0: float
    b1: float
    t_fill: float
    c_init: float
    v_i: float
    v_terminal: float
    beta: float
    delta_i: float
    table3: Table3Row
    checks: List[model.Check]


def paper_drop(drop: DropParameters, b0: float, sc_f: float, t_fill: float, v0: float,
               theta0: float, t_end: Optional[float] = None, dt: float = 0.002,
               gravity: float = STANDARD_GRAVITY) -> DropTrajectory:
    """
    Simulate the ideal drop of the paper from line stretch.

    Parameters
    ----------
    drop : DropParameters
        m, S, D, v_chute, C_D^steady, rho.
    b0 : float
        Drag area at line stretch, m^2 (> 0).
    sc_f : float
        Drag area at the end of inflation S C_f, m^2 (> b0); b1 = (S C_f - b0) / t_fill^6.
    t_fill : float
        End of inflation, s after line stretch.
    v0 : float
        Speed at line stretch V(0), m/s.
    theta0 : float
        Flight-path angle from the vertical at line stretch, rad.
    t_end : float, optional
        End of the simulation, s after line stretch (> t_fill); default: when the deceleration
        has settled within 1 % of V_T.
    dt : float, optional
        Output spacing, s.
    gravity : float, optional
        g, m/s^2.

    Returns
    -------
    DropTrajectory

    Raises
    ------
    ValueError
        Non-physical parameters, or V(t_fill) <= V_T (no deceleration: beta undefined, Eq. 10).

    """
    if not (np.isfinite(sc_f) and np.isfinite(b0) and sc_f > b0 > 0):
        raise ValueError(f'sc_f={sc_f!r} must exceed b0={b0!r} > 0 m^2')
    if not (np.isfinite(t_fill) and t_fill > 0):
        raise ValueError(f't_fill={t_fill!r} must be a finite number > 0 s')
    if t_end is not None and not (np.isfinite(t_end) and t_end > t_fill):
        raise ValueError(f't_end={t_end!r} must exceed t_fill={t_fill!r} s')
    if not (np.isfinite(dt) and 0 < dt < t_fill):
        raise ValueError(f'dt={dt!r} must be in (0, t_fill) s')
    b1 = (sc_f - b0) / t_fill ** 6
    tau = np.append(np.arange(0.0, t_fill, dt), t_fill)
    infl = integrate_inflation(drop, b0, b1, t_fill, v0, theta0, tau, gravity=gravity)

    s, rho = drop.canopy_area, drop.air_density
    c_init = sc_f / s
    v_i, theta_i = float(infl.speed[-1]), float(infl.theta[-1])
    v_t = model.terminal_speed(drop.payload_mass, rho, s, drop.cd_steady, gravity)
    beta = model.beta_exponent(c_init, drop.cd_steady, v_i, v_t)
    post = forecast(drop, c_init, v_i, beta, t_fill, v_i, theta_i,
                    horizon=None if t_end is None else t_end - t_fill, output_dt=dt,
                    stop_fraction=0.01 if t_end is None else None, gravity=gravity)
    # Eq. 20 at t_fill+: a = (W cos(theta) - F_D) / (m + rho v_chute); Eq. 6 for delta(t_i)
    a_i = ((drop.payload_mass * gravity * np.cos(theta_i) - post.drag[0])
           / (drop.payload_mass + rho * drop.chute_air_volume))
    delta_i = model.acceleration_modulus(drop.canopy_diameter, a_i, v_i)

    speed = np.concatenate([infl.speed, post.speed])
    drag = np.concatenate([infl.riser_load, post.drag])
    return DropTrajectory(
        t=np.concatenate([tau, post.t]), speed=speed,
        theta=np.concatenate([infl.theta, post.theta]),
        altitude=np.concatenate([infl.altitude, infl.altitude[-1] + post.altitude]),
        downrange=np.concatenate([infl.downrange, infl.downrange[-1] + post.downrange]),
        drag=drag, riser_load=np.concatenate([infl.riser_load, post.riser_load]),
        drag_function=drag / (0.5 * rho * s * speed * speed),
        inflated=np.concatenate([np.zeros(len(tau), bool), np.ones(len(post.t), bool)]),
        b0=float(b0), b1=float(b1), t_fill=float(t_fill), c_init=float(c_init), v_i=v_i,
        v_terminal=float(v_t), beta=float(beta), delta_i=float(delta_i),
        table3=Table3Row(c_init / drop.cd_steady, v_i / v_t, float(beta), float(delta_i)),
        checks=model.validity_checks(c_init, v_i, v_t, delta_i))
