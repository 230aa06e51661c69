"""
Post-inflation forecast: Eqs. 19-20 integrated from "now" to terminal speed.

State along the ballistic trajectory: speed V, flight-path angle theta from the vertical,
altitude h and downrange x, with

    (m + rho v_chute) dV/dt = W cos(theta) - F_D(V)                     (Eq. 20)
    F_D = 1/2 rho S C_init (V/V_i)^(beta-2) V^2                         (Eqs. 1, 9)
    d(theta)/dt = -g sin(theta) / V                                     (Eq. 19)
    dh/dt = -V cos(theta),   dx/dt = V sin(theta)

and predicted total riser load F_r = W cos(theta) - m dV/dt (m = payload_mass, the suspended mass).

:func:`forecast` is the fast integrator the node calls many times a second: an adaptive
Dormand-Prince 5(4) with its 4th-order continuous extension evaluated on the ``output_dt``
grid. The step loop runs in the package's C extension ``_dopri`` (built with the package when a
C compiler is there) and otherwise in scalar Python (:func:`_steps_python`, the reference: the
same operations, so the same bits; numpy per step would be slower than either at this size).
:func:`forecast_reference` solves the same problem with scipy's ``solve_ivp`` (rtol 1e-9),
for tests and benchmarks.

Both stop at the first output point where the motion has settled: |V - V_eq| <= stop_fraction
V_eq and |dV/dt| <= stop_fraction g, with V_eq = V_i (W / F_D(V_i))^(1/beta) the speed where
the model drag F_D(V_i) (V/V_i)^beta equals the weight. V_eq is the paper's
V_T = sqrt(2 W / (rho S C_D^steady)) whenever beta comes from Eq. 10; for a constant-C baseline
(beta = 2, C = C_init != C_D^steady) it is that baseline's own terminal speed, so the baselines
end too.
"""
import functools
import math
import numbers
from array import array
from dataclasses import dataclass
from functools import partial
from typing import Optional

import numpy as np

from ..drop import STANDARD_GRAVITY, DropParameters
from ..events import FORECAST_COLUMNS

#: forecast length when ``horizon`` is None and terminal speed is never reached, s
MAX_HORIZON = 120.0
#: integrator tolerances (relative; V absolute scale V_eq, theta absolute 1e-9 rad)
RTOL = 1.0e-6
#: safety cap on accepted + rejected steps
MAX_STEPS = 20000

# Dormand-Prince 5(4) tableau (Dormand & Prince 1980), FSAL
_A21 = 1 / 5
_A31, _A32 = 3 / 40, 9 / 40
_A41, _A42, _A43 = 44 / 45, -56 / 15, 32 / 9
_A51, _A52, _A53, _A54 = 19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729
_A61, _A62, _A63, _A64, _A65 = 9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656
_B1, _B3, _B4, _B5, _B6 = 35 / 384, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84
_E1, _E3, _E4, _E5, _E6, _E7 = (71 / 57600, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525,
                                -1 / 40)
#: the tableau in the order :func:`forecast` binds it to locals
_TABLEAU = (_A21, _A31, _A32, _A41, _A42, _A43, _A51, _A52, _A53, _A54, _A61, _A62, _A63, _A64,
            _A65, _B1, _B3, _B4, _B5, _B6, _E1, _E3, _E4, _E5, _E6, _E7)
#: its 4th-order continuous extension (Shampine 1986; as in scipy's RK45): rows are the 7
#: stages, columns the powers u, u^2, u^3, u^4 of the fraction u of the step
_DENSE_P = np.array([
    [1, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
    [0, 0, 0, 0],
    [0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799],
    [0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072],
    [0, 127303824393 / 49829197408, -318862633887 / 49829197408, 701980252875 / 199316789632],
    [0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
    [0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423]])


@dataclass(frozen=True)
class Forecast:
    """
    Predicted motion on an output grid (SI units).

    Attributes
    ----------
    t : numpy.ndarray
        Absolute time, s; ``t[0] = t0``.
    speed : numpy.ndarray
        V, m/s.
    riser_load : numpy.ndarray
        Total riser load F_r = W cos(theta) - m dV/dt, N.
    drag : numpy.ndarray
        Model drag F_D(V) (Eq. 9 law), N.
    theta : numpy.ndarray
        Flight-path angle from the vertical, rad.
    altitude : numpy.ndarray
        Altitude relative to the first point, m (<= 0 while descending).
    downrange : numpy.ndarray
        Horizontal distance from the first point, m.
    v_terminal : float
        V_eq, the speed where the model drag equals the weight, m/s (0 without gravity).
    reached_terminal : bool
        True if the forecast ended because the motion settled, False if at the horizon.
    riser_load_p05, riser_load_p95, speed_p05, speed_p95 : numpy.ndarray or None
        The 5 % and 95 % quantiles of the riser load (N) and the speed (m/s) from the drag
        law's uncertainty (:func:`decel_drag_ros.estimation.uncertainty.forecast_band`); None
        (the default) is a forecast without uncertainty: the quantiles are the values.

    """

    t: np.ndarray
    speed: np.ndarray
    riser_load: np.ndarray
    drag: np.ndarray
    theta: np.ndarray
    altitude: np.ndarray
    downrange: np.ndarray
    v_terminal: float
    reached_terminal: bool
    riser_load_p05: Optional[np.ndarray] = None
    riser_load_p95: Optional[np.ndarray] = None
    speed_p05: Optional[np.ndarray] = None
    speed_p95: Optional[np.ndarray] = None

    def column(self, name: str) -> np.ndarray:
        """One of :data:`events.FORECAST_COLUMNS`; a quantile without a band is the value."""
        value = getattr(self, name)
        return getattr(self, name.rsplit('_', 1)[0]) if value is None else value

    def points(self) -> np.ndarray:
        """Shape (N, 10) array in :data:`events.FORECAST_COLUMNS` order."""
        return np.column_stack([self.column(c) for c in FORECAST_COLUMNS])


class _Problem:
    """
    Validated constants of one forecast: F_D = f_i (V/V_i)^beta, effective mass, weight.

    The drag law is kept as f_i (V/V_i)^beta, f_i = 1/2 rho S C_init V_i^2 (Eqs. 1, 9), rather
    than k V^beta: with a large beta (V_i close to V_T) V_i^-beta would underflow.
    """

    __slots__ = ('f_i', 'inv_v_i', 'beta', 'weight', 'mass', 'inv_total_mass', 'gravity', 'v_eq',
                 'stop_fraction', 'stops', 'output_dt', 'horizon', 't0', 'v0', 'theta0')

    def __init__(self, drop, c_init, v_i, beta, t0, v0, theta0, horizon, output_dt,
                 stop_fraction, gravity):
        if not isinstance(drop, DropParameters):
            raise ValueError(f'drop={drop!r} must be a DropParameters')
        for name, value in (('c_init', c_init), ('v_i', v_i), ('beta', beta), ('v0', v0),
                            ('output_dt', output_dt)):
            if not (isinstance(value, numbers.Real) and math.isfinite(value) and value > 0.0):
                why = ' (drag must grow with speed, Eq. 10)' if name == 'beta' else ''
                raise ValueError(f'{name}={value!r} must be a finite number > 0{why}')
        if not (isinstance(t0, numbers.Real) and math.isfinite(t0)):
            raise ValueError(f't0={t0!r} is not a finite number')
        if not (isinstance(theta0, numbers.Real) and 0.0 <= theta0 < math.pi):
            raise ValueError(f'theta0={theta0!r} must be in [0, pi) rad (angle from the vertical '
                             f'down; pi, straight up, is singular in Eq. 19)')
        if horizon is None:
            horizon = MAX_HORIZON
        elif not (isinstance(horizon, numbers.Real) and math.isfinite(horizon) and horizon > 0.0):
            raise ValueError(f'horizon={horizon!r} must be a finite number > 0 s (or None)')
        if stop_fraction is not None and not (isinstance(stop_fraction, numbers.Real)
                                              and 0.0 < stop_fraction < 1.0):
            raise ValueError(f'stop_fraction={stop_fraction!r} must be in (0, 1) (or None)')
        if not (isinstance(gravity, numbers.Real) and math.isfinite(gravity) and gravity >= 0.0):
            raise ValueError(f'gravity={gravity!r} must be a finite number >= 0 m/s^2')
        rho = drop.air_density
        self.beta = float(beta)
        self.f_i = 0.5 * rho * drop.canopy_area * c_init * v_i * v_i
        self.inv_v_i = 1.0 / v_i
        self.mass = drop.payload_mass
        self.inv_total_mass = 1.0 / (drop.payload_mass + rho * drop.chute_air_volume)
        self.gravity = float(gravity)
        self.weight = drop.payload_mass * self.gravity
        self.v_eq = v_i * (self.weight / self.f_i) ** (1.0 / self.beta)
        self.stops = stop_fraction is not None and self.weight > 0.0
        self.stop_fraction = float(stop_fraction) if self.stops else 0.0
        self.output_dt = float(output_dt)
        self.horizon = float(horizon)
        self.t0 = float(t0)
        self.v0 = float(v0)
        self.theta0 = float(theta0)

    def grid(self):
        """Output times relative to t0: multiples of output_dt to the horizon, and the horizon."""
        n = int(math.floor(self.horizon / self.output_dt + 1e-9)) + 1
        rel = np.arange(n) * self.output_dt
        if self.horizon - rel[-1] > 1e-9 * self.output_dt:
            rel = np.append(rel, self.horizon)
        return rel

    def settled(self, v, a):
        """Stop criterion (scalar or array): near V_eq in speed and near zero acceleration."""
        tol = self.stop_fraction
        return (abs(v - self.v_eq) <= tol * self.v_eq) & (abs(a) <= tol * self.gravity)

    def finish(self, rel, speed, theta, altitude, downrange):
        """Derive the outputs on the grid, truncated at the first settled point."""
        drag = self.f_i * (speed * self.inv_v_i) ** self.beta
        w_cos = self.weight * np.cos(theta)
        accel = (w_cos - drag) * self.inv_total_mass
        riser = w_cos - self.mass * accel
        settled = self.settled(speed, accel) if self.stops else np.zeros(len(rel), bool)
        reached = bool(settled.any())
        n = int(np.argmax(settled)) + 1 if reached else len(rel)
        return Forecast(t=self.t0 + rel[:n], speed=speed[:n], riser_load=riser[:n], drag=drag[:n],
                        theta=theta[:n], altitude=altitude[:n], downrange=downrange[:n],
                        v_terminal=self.v_eq, reached_terminal=reached)


def _next_grid_time(t, output_dt):
    """Return the first output time (multiple of ``output_dt``) at or after ``t``, s."""
    return output_dt * math.ceil(t / output_dt - 1e-9)


class _StepFailed(Exception):
    """A trial stage left the physical domain (V <= 0)."""


def _without_float_warnings(function):
    """
    Run ``function`` with NumPy's overflow and invalid-value warnings off.

    A drag law that overflows (F_D ~ (V/V_i)^beta at a large beta) gives a non-finite forecast,
    which its callers withhold and diagnose, not a warning on stderr.
    """
    @functools.wraps(function)
    def quiet(*args, **kwargs):
        with np.errstate(over='ignore', invalid='ignore'):
            return function(*args, **kwargs)
    return quiet


@_without_float_warnings
def forecast(drop: DropParameters, c_init: float, v_i: float, beta: float, t0: float, v0: float,
             theta0: float, horizon=None, output_dt: float = 0.02, stop_fraction: float = 0.01,
             gravity: float = STANDARD_GRAVITY) -> Forecast:
    """
    Integrate Eqs. 19-20 from (t0, v0, theta0) until the motion settles or ``horizon`` s.

    Parameters
    ----------
    drop : DropParameters
        m (payload_mass), S (canopy_area), v_chute (chute_air_volume), rho (air_density).
    c_init : float
        C_init of Eq. 9 (> 0).
    v_i : float
        V_i of Eq. 9, m/s (> 0).
    beta : float
        Exponent of Eq. 10 (> 0); beta = 2 gives a constant drag coefficient C_init (the
        constant-C baselines: C_init = C_D^steady, or the estimated C_init).
    t0 : float
        Absolute start time, s.
    v0 : float
        Speed at t0, m/s (> 0); may be below V_T (the body then accelerates to it).
    theta0 : float
        Flight-path angle from the downward vertical at t0, rad, in [0, pi) (above pi/2 the
        body is still climbing).
    horizon : float, optional
        Maximum forecast length, s (default :data:`MAX_HORIZON`).
    output_dt : float, optional
        Output grid spacing, s.
    stop_fraction : float or None, optional
        Settling tolerance (see the module docstring); None integrates to the horizon.
    gravity : float, optional
        g, m/s^2 (0 gives the force-free Eq. 14 motion when theta0 = 0).

    Returns
    -------
    Forecast

    Raises
    ------
    ValueError
        Naming the first non-physical argument.

    """
    p = _Problem(drop, c_init, v_i, beta, t0, v0, theta0, horizon, output_dt, stop_fraction,
                 gravity)
    f_i, inv_v_i, b, w, g, inv_m = p.f_i, p.inv_v_i, p.beta, p.weight, p.gravity, p.inv_total_mass
    try:
        f1 = _rhs(f_i, inv_v_i, b, w, g, inv_m, p.v0, p.theta0)
    except (_StepFailed, OverflowError):
        raise ValueError(f'drag overflows at v0={v0!r} with beta={beta!r}, v_i={v_i!r} '
                         f'(F_D ~ (V/V_i)^beta)') from None
    # initial step: a small fraction of the local time scales V/|a| and 1/|dtheta/dt|
    rate = abs(f1[0]) / p.v0 + abs(f1[1]) + 1e-12
    end = p.horizon
    dt = min(0.05 / rate, p.output_dt, end)
    settling = p.stops and not p.settled(p.v0, f1[0])
    if p.stops and not settling:
        end = 0.0
    v_tol, a_tol = (p.stop_fraction * p.v_eq, p.stop_fraction * p.gravity) if p.stops else \
        (0.0, 0.0)
    t, t_olds, dts, y_olds, stages = _STEPS(
        f_i, inv_v_i, b, w, g, inv_m, p.v0, p.theta0, f1, end, dt, p.output_dt,
        max(p.v_eq, p.v0) * RTOL, RTOL, RTOL, settling, p.v_eq, v_tol, a_tol, MAX_STEPS)
    rel = p.grid()
    rel = rel[rel <= t + 1e-9 * p.output_dt]
    if not dts:
        y = np.repeat(np.array([[p.v0], [p.theta0], [0.0], [0.0]]), len(rel), axis=1)
    else:
        y = _dense_output(np.frombuffer(t_olds), np.frombuffer(dts),
                          np.frombuffer(y_olds).reshape(-1, 4), np.frombuffer(stages), rel)
    return p.finish(rel, y[0], y[1], y[2], y[3])


def _rhs(f_i, inv_v_i, b, w, g, inv_m, v, th):
    """
    Eqs. 19-20 and the altitude / downrange rates at (V, theta).

    Returns (dV/dt, dtheta/dt, dh/dt, dx/dt); raises _StepFailed when V <= 0 (OverflowError
    when the drag overflows).
    """
    if v <= 0.0:
        raise _StepFailed
    s = math.sin(th)
    c = math.cos(th)
    return (w * c - f_i * (v * inv_v_i) ** b) * inv_m, -g * s / v, -v * c, v * s


def _steps_python(f_i, inv_v_i, b, w, g, inv_m, v, th, f1, end, dt, output_dt, v_scale,
                  th_scale, rtol, settling, v_eq, v_tol, a_tol, max_steps):
    """
    Return the adaptive Dormand-Prince 5(4) steps of :func:`forecast`.

    From (V, theta) = (v, th) with derivatives ``f1``, first step ``dt``, until ``end`` s (or
    the first output time after the motion settles, when ``settling``); the reference of the
    compiled ``_dopri.steps``, which does the same operations in C.

    Returns
    -------
    tuple
        ``(t_end, t_olds, dts, y_olds, stages)``: the time reached and, per accepted step, its
        start, length, state (V, theta, h, x) and seven stage derivatives, flat float64 buffers.

    """
    # the tableau as locals (a local is read faster than a module global in the step loop)
    (A21, A31, A32, A41, A42, A43, A51, A52, A53, A54, A61, A62, A63, A64, A65,
     B1, B3, B4, B5, B6, E1, E3, E4, E5, E6, E7) = _TABLEAU
    rhs = partial(_rhs, f_i, inv_v_i, b, w, g, inv_m)
    h = x = t = 0.0
    steps = 0
    # accepted steps, flat (array('d') converts to numpy far faster than lists of tuples)
    t_olds, dts, y_olds, stages = array('d'), array('d'), array('d'), array('d')
    while t < end and steps < max_steps:
        steps += 1
        if t + dt > end:
            dt = end - t
        try:
            k1v, k1t, k1h, k1x = f1
            k2v, k2t, k2h, k2x = rhs(v + dt * A21 * k1v, th + dt * A21 * k1t)
            k3v, k3t, k3h, k3x = rhs(v + dt * (A31 * k1v + A32 * k2v),
                                     th + dt * (A31 * k1t + A32 * k2t))
            k4v, k4t, k4h, k4x = rhs(v + dt * (A41 * k1v + A42 * k2v + A43 * k3v),
                                     th + dt * (A41 * k1t + A42 * k2t + A43 * k3t))
            k5v, k5t, k5h, k5x = rhs(v + dt * (A51 * k1v + A52 * k2v + A53 * k3v + A54 * k4v),
                                     th + dt * (A51 * k1t + A52 * k2t + A53 * k3t + A54 * k4t))
            k6v, k6t, k6h, k6x = rhs(
                v + dt * (A61 * k1v + A62 * k2v + A63 * k3v + A64 * k4v + A65 * k5v),
                th + dt * (A61 * k1t + A62 * k2t + A63 * k3t + A64 * k4t + A65 * k5t))
            v_new = v + dt * (B1 * k1v + B3 * k3v + B4 * k4v + B5 * k5v + B6 * k6v)
            th_new = th + dt * (B1 * k1t + B3 * k3t + B4 * k4t + B5 * k5t + B6 * k6t)
            f7 = rhs(v_new, th_new)
        except (_StepFailed, OverflowError):  # a trial stage left the domain: smaller step
            dt *= 0.25
            continue
        k7v, k7t = f7[0], f7[1]
        err_v = dt * (E1 * k1v + E3 * k3v + E4 * k4v + E5 * k5v + E6 * k6v + E7 * k7v)
        err_t = dt * (E1 * k1t + E3 * k3t + E4 * k4t + E5 * k5t + E6 * k6t + E7 * k7t)
        err = max(abs(err_v) / (v_scale + rtol * abs(v_new)),
                  abs(err_t) / (th_scale + rtol * abs(th_new)))
        if err > 1.0:
            dt *= max(0.2, 0.9 * err ** -0.2)
            continue
        t_olds.append(t)
        dts.append(dt)
        y_olds.extend((v, th, h, x))
        stages.extend((k1v, k1t, k1h, k1x, k2v, k2t, k2h, k2x, k3v, k3t, k3h, k3x,
                       k4v, k4t, k4h, k4x, k5v, k5t, k5h, k5x, k6v, k6t, k6h, k6x))
        stages.extend(f7)
        h += dt * (B1 * k1h + B3 * k3h + B4 * k4h + B5 * k5h + B6 * k6h)
        x += dt * (B1 * k1x + B3 * k3x + B4 * k4x + B5 * k5x + B6 * k6x)
        t += dt
        v, th, f1 = v_new, th_new, f7
        if settling and abs(v - v_eq) <= v_tol and abs(f7[0]) <= a_tol:   # (p.settled)
            # settled inside this step: finish at the next output point (finish() then cuts
            # the output at the first settled grid point)
            settling = False
            end = min(end, _next_grid_time(t, output_dt))
        dt *= min(5.0, 0.9 * err ** -0.2) if err > 0.0 else 5.0

    return t, t_olds, dts, y_olds, stages


try:
    from ._dopri import steps as _STEPS
except ImportError:   # the C extension was not built (no compiler): the same steps in Python
    _STEPS = _steps_python


def _dense_output(t_old, dt, y_old, stages, rel):
    """
    Dormand-Prince 4th-order continuous extension evaluated at times ``rel``.

    ``t_old``, ``dt``: step starts and lengths (n,); ``y_old``: states at the step starts
    (n, 4); ``stages``: the seven stage derivatives of each step, flat (n * 28).
    Returns (4, len(rel)).
    """
    idx = np.searchsorted(t_old, rel, side='right') - 1  # in [0, n-1]: 0 <= rel <= t_end
    q = stages.reshape(-1, 7, 4).transpose(0, 2, 1) @ _DENSE_P  # (n, 4 vars, 4 powers)
    u = (rel - t_old[idx]) / dt[idx]
    u2 = u * u
    powers = np.stack([u, u2, u2 * u, u2 * u2], axis=1)[:, :, None]
    return (y_old[idx] + dt[idx, None] * (q[idx] @ powers)[:, :, 0]).T


def forecast_reference(drop: DropParameters, c_init: float, v_i: float, beta: float, t0: float,
                       v0: float, theta0: float, horizon=None, output_dt: float = 0.02,
                       stop_fraction: float = 0.01, gravity: float = STANDARD_GRAVITY,
                       rtol: float = 1e-9, method: str = 'RK45') -> Forecast:
    """
    :func:`forecast` computed by scipy's ``solve_ivp`` (``method``, ``rtol``) on its grid.

    The default is solve_ivp's own default method (RK45) at rtol 1e-9, the reference the tests and
    benchmarks compare with; ``method='DOP853'`` is the stronger 8th-order alternative.

    Same parameters, criterion and output as :func:`forecast`; slow, for tests and benchmarks.
    """
    from scipy.integrate import solve_ivp

    p = _Problem(drop, c_init, v_i, beta, t0, v0, theta0, horizon, output_dt, stop_fraction,
                 gravity)
    f_i, inv_v_i, b, w, g, inv_m = p.f_i, p.inv_v_i, p.beta, p.weight, p.gravity, p.inv_total_mass

    def rhs(_t, y):
        v, th = y[0], y[1]
        drag = f_i * (max(v, 1e-300) * inv_v_i) ** b
        return [(w * math.cos(th) - drag) * inv_m, -g * math.sin(th) / v,
                -v * math.cos(th), v * math.sin(th)]

    def settle_event(_t, y):
        v, th = y[0], y[1]
        a = (w * math.cos(th) - f_i * (v * inv_v_i) ** b) * inv_m
        return max(abs(v - p.v_eq) - p.stop_fraction * p.v_eq, abs(a) - p.stop_fraction * g)

    settle_event.terminal = True
    settle_event.direction = -1
    atol = [rtol * max(p.v_eq, p.v0), 1e-12, 1e-9, 1e-9]
    events = settle_event if p.stops else None
    end = 0.0 if p.stops and settle_event(0.0, [p.v0, p.theta0]) <= 0 else p.horizon
    rel = p.grid()
    pieces = []
    if end > 0.0:
        sol = solve_ivp(rhs, (0.0, end), [p.v0, p.theta0, 0.0, 0.0], method=method,
                        rtol=rtol, atol=atol, dense_output=True, events=events)
        pieces.append((sol.t[-1], sol.sol))
        if sol.status == 1:  # settled: continue to the next output point
            t_next = min(p.horizon, _next_grid_time(sol.t[-1], p.output_dt))
            if t_next > sol.t[-1]:
                tail = solve_ivp(rhs, (sol.t[-1], t_next), sol.y[:, -1], method=method,
                                 rtol=rtol, atol=atol, dense_output=True)
                pieces.append((t_next, tail.sol))
        end = pieces[-1][0]
    rel = rel[rel <= end + 1e-9 * p.output_dt]
    y = np.empty((4, len(rel)))
    y[:, 0] = [p.v0, p.theta0, 0.0, 0.0]
    start = 0.0
    for piece_end, dense in pieces:
        sel = (rel > start) & (rel <= piece_end + 1e-9 * p.output_dt)
        y[:, sel] = dense(np.minimum(rel[sel], piece_end))
        start = piece_end
    return p.finish(rel, y[0], y[1], y[2], y[3])
