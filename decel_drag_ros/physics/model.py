"""
The closed-form decelerating bluff-body drag model, Eqs. 1-16 of Potvin et al.

"New Model of Decelerating Bluff-Body Drag": after the end of parachute inflation the drag
function decays as a power of the speed, C(t) = C_init |V/V_i|^(beta-2) (Eq. 9), with the
exponent beta fixed by the initial and final drag coefficients and speeds (Eq. 10). This module
holds every closed-form relation of the paper plus its validity requirements; the ODEs live in
``inflation`` (Eqs. 17-19) and ``forecast`` (Eqs. 19-20).

All quantities are SI (m, s, kg, N, kg/m^3). Functions take scalars and return floats; where it
makes sense they also accept numpy arrays and then return arrays. Physically meaningless input
(non-positive mass, area, density or diameter, NaN, V_i <= V_T for beta, ...) raises
``ValueError`` naming the quantity and its value.
"""
import math
from typing import List, NamedTuple, Optional

import numpy as np

from ..drop import STANDARD_GRAVITY

#: Eqs. 11-12 break point and the upper end of Eq. 12's range (acceleration modulus)
DISK_DELTA_BREAK = 0.3
DISK_DELTA_MAX = 10.0
#: Eq. 11 base and exponent; Eq. 12 factor and exponent
EQ11_BASE, EQ11_EXPONENT = 4.67, 0.65
EQ12_FACTOR, EQ12_EXPONENT = 20.0, 0.46
#: Iversen & Balent disk's steady drag coefficient assumed by Eqs. 11-12
DISK_CD_STEADY = 1.1

#: requirement 4: V_i / V_f below this (Strickland & Macha, porous parachutes)
SPEED_RATIO_LIMIT = 4.0
#: V_i / V_T below this (and above 1) warns: Eq. 10 divides by ln(V_i / V_T) < 0.14, so 1 % of
#: error in V_i moves beta by more than 7 % of (beta - 2)
SPEED_RATIO_WARN = 1.15
#: requirement 5: delta(t_i) "should not exceed an upper bound approximating 10^0". Above
#: DELTA_WARN the check warns; above DELTA_ERROR ("far above") it fails. The paper's own drops
#: reach delta(t_i) = 3.17 (Table 3) and it still calls them "in the desired range", so the
#: error bound is set clearly above that.
DELTA_WARN = 1.0
DELTA_ERROR = 5.0

#: check levels, in increasing severity
LEVELS = ('ok', 'warn', 'error')


# --------------------------------------------------------------------------- validation helpers

def _is_scalar(value) -> bool:
    return np.ndim(value) == 0


def _finite(name: str, value):
    """Return ``value`` (float or float array) if finite everywhere, else raise ValueError."""
    if _is_scalar(value):
        try:
            x = float(value)
        except (TypeError, ValueError):
            raise ValueError(f'{name}={value!r} is not a number') from None
        if not math.isfinite(x):
            raise ValueError(f'{name}={value!r} is not a finite number')
        return x
    arr = np.asarray(value, dtype=float)
    bad = ~np.isfinite(arr)
    if bad.any():
        raise ValueError(f'{name}={float(arr[bad].flat[0])!r} is not a finite number')
    return arr


def _positive(name: str, value):
    """Return ``value`` if finite and > 0 everywhere, else raise ValueError naming it."""
    x = _finite(name, value)
    if _is_scalar(x):
        if not x > 0.0:
            raise ValueError(f'{name}={value!r} must be > 0')
        return x
    bad = ~(x > 0.0)
    if bad.any():
        raise ValueError(f'{name}={float(x[bad].flat[0])!r} must be > 0')
    return x


def _non_negative(name: str, value):
    """Return ``value`` if finite and >= 0 everywhere, else raise ValueError naming it."""
    x = _finite(name, value)
    bad = ~(np.asarray(x) >= 0.0)
    if bad.any():
        raise ValueError(f'{name}={float(np.asarray(x)[bad].flat[0])!r} must be >= 0')
    return x


def _out(result):
    """Return a 0-d result as a Python float, arrays unchanged."""
    return float(result) if np.ndim(result) == 0 else result


# --------------------------------------------------------------------------- Eqs. 1, 5, 6

def drag_force(v, air_density, area, c):
    """
    Drag force from the drag function, Eq. 1: F_D = 1/2 C rho S V^2.

    Parameters
    ----------
    v : float or array
        Speed relative to the air V, m/s.
    air_density : float
        rho, kg/m^3.
    area : float
        Reference area S, m^2.
    c : float or array
        Drag function C(t) (dimensionless).

    Returns
    -------
    float or array
        F_D, N (same sign as C).

    """
    v = _finite('v', v)
    rho = _positive('air_density', air_density)
    s = _positive('area', area)
    c = _finite('c', c)
    return _out(0.5 * c * rho * s * np.square(v))


def drag_function_from_force(force, v, air_density, area):
    """
    Drag function from a measured drag force, Eq. 1 inverted: C = 2 F_D / (rho S V^2).

    Parameters
    ----------
    force : float or array
        Measured drag force F_D, N.
    v : float or array
        Speed relative to the air V, m/s; must be non-zero.
    air_density : float
        rho, kg/m^3.
    area : float
        Reference area S, m^2.

    Returns
    -------
    float or array
        C(t), dimensionless.

    """
    force = _finite('force', force)
    speed = np.abs(_finite('v', v))
    if not (speed > 0.0).all():
        raise ValueError(f'v={v!r} must be non-zero to define the drag function (Eq. 1)')
    rho = _positive('air_density', air_density)
    s = _positive('area', area)
    return _out(2.0 * force / (rho * s * speed * speed))


def galilean_speed(v, v_ref):
    """
    Speed seen from a frame moving at constant V_ref along the motion, Eq. 2: V' = V - V_ref.

    Speeds in m/s; returns V', m/s.
    """
    return _out(_finite('v', v) - _finite('v_ref', v_ref))


def galilean_drag_function(c, v, v_prime):
    """
    Drag function in another Galilean frame, Eq. 5: C' V'^2 = C V^2, so C' = C V^2 / V'^2.

    Parameters
    ----------
    c : float or array
        Drag function C in the frame where the body has speed V.
    v : float or array
        Speed of the body in that frame, m/s.
    v_prime : float or array
        Speed of the body in the other frame, V' = V - V_ref (Eq. 2), m/s; non-zero.

    Returns
    -------
    float or array
        C', dimensionless. With ``(c, v)`` in still air and ``v_prime`` in the wind frame this
        gives the wind drifter's drag function, and vice versa.

    """
    c = _finite('c', c)
    v = _finite('v', v)
    vp = _finite('v_prime', v_prime)
    if not (np.abs(vp) > 0.0).all():
        raise ValueError(f'v_prime={v_prime!r} must be non-zero (C\' diverges, Eq. 5)')
    return _out(c * np.square(v) / np.square(vp))


def acceleration_modulus(diameter, acceleration, v_rel):
    """
    Acceleration modulus, Eq. 6: delta = D |a| / V_rel^2 (a Galilean invariant).

    Parameters
    ----------
    diameter : float
        Characteristic diameter D, m.
    acceleration : float or array
        Acceleration or deceleration a, m/s^2 (sign ignored).
    v_rel : float or array
        Speed relative to the air, m/s; non-zero.

    Returns
    -------
    float or array
        delta, dimensionless.

    """
    d = _positive('diameter', diameter)
    a = _finite('acceleration', acceleration)
    v = np.abs(_finite('v_rel', v_rel))
    if not (v > 0.0).all():
        raise ValueError(f'v_rel={v_rel!r} must be non-zero (Eq. 6)')
    return _out(d * np.abs(a) / (v * v))


# --------------------------------------------------------------------------- Eqs. 7-10

def drag_function(v, c_init, v_i, beta):
    """
    Decelerating-body drag function, Eq. 9: C(V) = C_init |V / V_i|^(beta - 2).

    Parameters
    ----------
    v : float or array
        Speed relative to the air V, m/s.
    c_init : float
        C_init, the drag function at the start of the deceleration (V = V_i).
    v_i : float
        Speed at the start of the deceleration V_i, m/s (> 0).
    beta : float
        Exponent of Eq. 10 (beta = 2: constant C = C_init).

    Returns
    -------
    float or array
        C(V), dimensionless.

    """
    c_init = _finite('c_init', c_init)
    v_i = _positive('v_i', v_i)
    beta = _finite('beta', beta)
    v = _finite('v', v)
    if _is_scalar(v):
        ratio = abs(v) / v_i
        if ratio == 0.0 and beta < 2.0:
            raise ValueError(f'v=0 with beta={beta!r} < 2: C(V) diverges (Eq. 9)')
        return c_init * ratio ** (beta - 2.0)
    ratio = np.abs(v) / v_i
    if beta < 2.0 and (ratio == 0.0).any():
        raise ValueError(f'v=0 with beta={beta!r} < 2: C(V) diverges (Eq. 9)')
    return c_init * ratio ** (beta - 2.0)


def model_drag_force(v, air_density, area, c_init, v_i, beta):
    """
    Decelerating-body drag force, Eqs. 1 + 9: F_D = 1/2 rho S C_init (V/V_i)^(beta-2) V^2.

    F_D grows as V^beta.

    Parameters are those of :func:`drag_function` and :func:`drag_force`; returns F_D in N.
    """
    return drag_force(v, air_density, area, drag_function(v, c_init, v_i, beta))


def beta_exponent(c_init, cd_steady, v_i, v_terminal):
    """
    Drag-force exponent, Eq. 10: beta = 2 + ln(C_init / C_D^steady) / ln(V_i / V_T).

    Parameters
    ----------
    c_init : float or array
        Drag function at the start of the deceleration C_init (> 0).
    cd_steady : float
        Steady drag coefficient C_D^steady (> 0).
    v_i : float or array
        Initial speed V_i, m/s; must exceed ``v_terminal`` (a deceleration).
    v_terminal : float
        Terminal (final) speed V_T, m/s (> 0).

    Returns
    -------
    float or array
        beta, dimensionless; F_D ∝ V^beta.

    """
    c_init = _positive('c_init', c_init)
    cd = _positive('cd_steady', cd_steady)
    v_i = _positive('v_i', v_i)
    v_t = _positive('v_terminal', v_terminal)
    if not (np.asarray(v_i) > v_t).all():
        raise ValueError(f'v_i={v_i!r} must exceed v_terminal={v_t!r} for beta (Eq. 10)')
    return _out(2.0 + np.log(np.asarray(c_init) / cd) / np.log(np.asarray(v_i) / v_t))


def terminal_speed(mass, air_density, area, cd_steady, gravity=STANDARD_GRAVITY):
    """
    Terminal speed, drag balancing the weight (Eq. 4, a = 0): V_T = sqrt(2 m g / rho S C_D).

    Parameters
    ----------
    mass : float
        Suspended mass m, kg.
    air_density : float or array
        rho, kg/m^3.
    area : float
        Reference area S, m^2.
    cd_steady : float
        C_D^steady.
    gravity : float, optional
        g, m/s^2.

    Returns
    -------
    float or array
        V_T, m/s.

    """
    m = _positive('mass', mass)
    rho = _positive('air_density', air_density)
    s = _positive('area', area)
    cd = _positive('cd_steady', cd_steady)
    g = _positive('gravity', gravity)
    return _out(np.sqrt(2.0 * m * g / (rho * s * cd)))


# ------------------------------------------------------------------------ Eqs. 11-13, Tables 1-2

def disk_drag_coefficient(delta, cd_steady=DISK_CD_STEADY):
    """
    Accelerating-disk drag function from the acceleration modulus, Eqs. 11-12.

    C_disk = C_D^steady 4.67^(delta^0.65) for 0 <= delta < 0.3 (Eq. 11) and
    C_disk = (20 delta)^0.46 for 0.3 <= delta <= 10 (Eq. 12). The two meet near delta = 0.3
    (2.23 vs 2.28 with C_D^steady = 1.1). For delta >> 10 use :func:`disk_drag_coefficient_eq13`.

    Parameters
    ----------
    delta : float or array
        Acceleration modulus (Eq. 6), 0 <= delta <= 10.
    cd_steady : float, optional
        C_D^steady of the disk (Iversen & Balent: about 1.1).

    Returns
    -------
    float or array
        C_disk, dimensionless.

    """
    d = _non_negative('delta', delta)
    cd = _positive('cd_steady', cd_steady)
    if (np.asarray(d) > DISK_DELTA_MAX).any():
        raise ValueError(f'delta={float(np.max(d))!r} is above {DISK_DELTA_MAX:g}, outside '
                         f'Eqs. 11-12; use Eq. 13 (disk_drag_coefficient_eq13) for delta >> 10')
    if _is_scalar(d):
        if d < DISK_DELTA_BREAK:
            return cd * EQ11_BASE ** (d ** EQ11_EXPONENT)
        return (EQ12_FACTOR * d) ** EQ12_EXPONENT
    low = cd * EQ11_BASE ** (d ** EQ11_EXPONENT)
    high = (EQ12_FACTOR * d) ** EQ12_EXPONENT
    return np.where(d < DISK_DELTA_BREAK, low, high)


def disk_drag_coefficient_eq13(delta, k, v_disk, area, diameter, cd_steady=DISK_CD_STEADY):
    """
    Accelerating-disk drag function at large modulus, Eq. 13.

    C_disk = C_D^steady + 2 K (v_disk / S D) delta.

    Parameters
    ----------
    delta : float or array
        Acceleration modulus (Eq. 6), delta >> 10.
    k : float
        Added-mass constant K of Eq. 13 (> 0).
    v_disk : float
        Volume of the sphere with the disk's diameter, m^3 (pi D^3 / 6 for a disk of diameter D).
    area : float
        Reference area S, m^2.
    diameter : float
        Diameter D, m.
    cd_steady : float, optional
        C_D^steady.

    Returns
    -------
    float or array
        C_disk, dimensionless.

    """
    d = _non_negative('delta', delta)
    k = _positive('k', k)
    v_disk = _positive('v_disk', v_disk)
    s = _positive('area', area)
    dia = _positive('diameter', diameter)
    cd = _positive('cd_steady', cd_steady)
    return _out(cd + 2.0 * k * (v_disk / (s * dia)) * d)


def towed_c_init(delta_before, cd_steady=DISK_CD_STEADY, k=None, v_disk=None, area=None,
                 diameter=None):
    """
    C_init after a constant-thrust acceleration with a disk in tow, Table 2.

    C_init = C_disk(delta(t_i - eps)): Eq. 11 for delta <= 0.3, Eq. 12 for 0.3 < delta <= 10,
    Eq. 13 above 10 (then ``k``, ``v_disk``, ``area`` and ``diameter`` are required). Table 2's
    third row prints 2 K v_disk delta / S D, the delta >> 10 limit of Eq. 13; Eq. 13 itself (with
    the C_D^steady term, as in Table 1's third row) is used here.

    Parameters
    ----------
    delta_before : float
        Acceleration modulus just before the deceleration, delta(t_i - eps) (Eq. 6).
    cd_steady : float, optional
        C_D^steady.
    k, v_disk, area, diameter : float, optional
        Eq. 13's K, v_disk (m^3), S (m^2), D (m); needed only above delta = 10.

    Returns
    -------
    float
        C_init, dimensionless.

    """
    d = _non_negative('delta_before', delta_before)
    if np.max(d) <= DISK_DELTA_MAX:
        return disk_drag_coefficient(d, cd_steady)
    missing = [n for n, v in (('k', k), ('v_disk', v_disk), ('area', area), ('diameter', diameter))
               if v is None]
    if missing:
        raise ValueError(f'delta_before={float(np.max(d))!r} > {DISK_DELTA_MAX:g} needs Eq. 13: '
                         f'give {", ".join(missing)}')
    return disk_drag_coefficient_eq13(d, k, v_disk, area, diameter, cd_steady)


def towed_beta_minus_2(delta_before, v_i, v_terminal, cd_steady=DISK_CD_STEADY, k=None,
                       v_disk=None, area=None, diameter=None):
    """
    Return beta - 2 after a constant-thrust acceleration with a disk in tow, Table 1.

    beta - 2 = ln(C_init / C_D^steady) / ln(V_i / V_T) with C_init from Table 2
    (:func:`towed_c_init`), i.e. Eq. 10.

    Parameters
    ----------
    delta_before : float
        delta(t_i - eps), the acceleration modulus just before the deceleration.
    v_i, v_terminal : float or array
        V_i > V_T, m/s.
    cd_steady, k, v_disk, area, diameter :
        As :func:`towed_c_init`.

    Returns
    -------
    float or array
        beta - 2, dimensionless.

    """
    c_init = towed_c_init(delta_before, cd_steady, k, v_disk, area, diameter)
    return _out(beta_exponent(c_init, cd_steady, v_i, v_terminal) - 2.0)


# --------------------------------------------------------------------------- Eqs. 14-16

def free_deceleration_speed(t, v_i, air_density, area, c_init, mass):
    """
    Speed of a freely decelerating body (F_ext -> 0, beta = 2), Eq. 15.

    V(t) = V_i [1 + V_i rho S C_init t / (2 m)]^-1, the solution of Eq. 14
    m a = -1/2 C_init S rho V^2.

    Parameters
    ----------
    t : float or array
        Time since the start of the deceleration, s (>= 0).
    v_i : float
        V_i, m/s (> 0).
    air_density : float
        rho, kg/m^3.
    area : float
        S, m^2.
    c_init : float
        C_init (> 0).
    mass : float
        m, kg.

    Returns
    -------
    float or array
        V(t), m/s.

    """
    t = _non_negative('t', t)
    return _out(v_i / (1.0 + t / deceleration_timescale(v_i, air_density, area, c_init, mass)))


def deceleration_timescale(v_i, air_density, area, c_init, mass):
    """Free-deceleration timescale, after Eq. 15: T_decel = 2 m / (V_i rho S C_init), s."""
    v_i = _positive('v_i', v_i)
    rho = _positive('air_density', air_density)
    s = _positive('area', area)
    c_init = _positive('c_init', c_init)
    m = _positive('mass', mass)
    return _out(2.0 * m / (v_i * rho * s * c_init))


def free_deceleration_modulus(c_init, diameter, area, air_density, mass):
    """
    Constant acceleration modulus of a free deceleration, Eq. 16: delta_i = C_init D S rho / 2m.

    Parameters
    ----------
    c_init : float or array
        C_init (> 0).
    diameter : float
        D, m.
    area : float
        S, m^2.
    air_density : float
        rho, kg/m^3.
    mass : float
        m, kg.

    Returns
    -------
    float or array
        delta_i, dimensionless.

    """
    c_init = _positive('c_init', c_init)
    d = _positive('diameter', diameter)
    s = _positive('area', area)
    rho = _positive('air_density', air_density)
    m = _positive('mass', mass)
    return _out(c_init * d * s * rho / (2.0 * m))


# --------------------------------------------------------------------------- atmosphere

#: ISA sea-level density (kg/m^3), temperature (K), troposphere lapse rate (K/m), tropopause (m)
ISA_RHO0, ISA_T0, ISA_LAPSE, ISA_TROPOPAUSE = 1.225, 288.15, 0.0065, 11000.0
#: specific gas constant of dry air, J/(kg K); effective Earth radius for geopotential height, m
R_AIR = 287.05287
EARTH_RADIUS = 6356766.0
#: altitude range accepted by :func:`isa_density`, m
ISA_ALTITUDE_RANGE = (-610.0, 20000.0)


def isa_density(altitude):
    """
    Air density of the International Standard Atmosphere, kg/m^3.

    The geometric altitude z is converted to geopotential height H = r0 z / (r0 + z). Troposphere:
    rho = rho0 (T/T0)^(g/(R L) - 1) with T = T0 - L H; above 11 km (isothermal lower
    stratosphere) an exponential decay at T = 216.65 K.

    Parameters
    ----------
    altitude : float or array
        Geometric altitude z above mean sea level, m, in [-610, 20000].

    Returns
    -------
    float or array
        rho, kg/m^3 (1.225 at sea level; 1.1861 at 335 m, the paper's drop altitude).

    """
    h = _finite('altitude', altitude)
    lo, hi = ISA_ALTITUDE_RANGE
    if not ((np.asarray(h) >= lo) & (np.asarray(h) <= hi)).all():
        raise ValueError(f'altitude={altitude!r} is outside the ISA range {lo:g}..{hi:g} m')
    h = EARTH_RADIUS * h / (EARTH_RADIUS + h)
    exponent = STANDARD_GRAVITY / (R_AIR * ISA_LAPSE)
    t_trop = ISA_T0 - ISA_LAPSE * ISA_TROPOPAUSE
    rho_trop = ISA_RHO0 * (t_trop / ISA_T0) ** (exponent - 1.0)
    h_low = np.minimum(h, ISA_TROPOPAUSE)
    rho = ISA_RHO0 * ((ISA_T0 - ISA_LAPSE * h_low) / ISA_T0) ** (exponent - 1.0)
    above = np.asarray(h) > ISA_TROPOPAUSE
    if above.any():
        rho = np.where(above, rho_trop * np.exp(-STANDARD_GRAVITY * (h - ISA_TROPOPAUSE)
                                                / (R_AIR * t_trop)), rho)
    return _out(rho)


# --------------------------------------------------------------------------- validity requirements

class Check(NamedTuple):
    """
    One of the paper's validity requirements, evaluated.

    Attributes
    ----------
    name : str
        Stable identifier: ``v_i_above_v_terminal``, ``c_init_positive``, ``speed_ratio_below_4``,
        ``delta_i_below_1``.
    level : str
        ``"ok"``, ``"warn"`` or ``"error"``.
    message : str
        Human-readable statement with the values.

    """

    name: str
    level: str
    message: str


def _terminal_speed_check(v_i: float, v_f: float) -> Check:
    """Return ``v_i_above_v_terminal`` for finite V_i and V_T (m/s)."""
    if v_i <= v_f:
        return Check('v_i_above_v_terminal', 'error', f'V_i={v_i:.4g} m/s <= V_T={v_f:.4g} m/s')
    if 0.0 < v_f and v_i < SPEED_RATIO_WARN * v_f:
        return Check('v_i_above_v_terminal', 'warn',
                     f'V_i={v_i:.4g} m/s > V_T={v_f:.4g} m/s but V_i/V_T={v_i / v_f:.4g} < '
                     f'{SPEED_RATIO_WARN:g}: beta by Eq. 10 is ill-conditioned')
    return Check('v_i_above_v_terminal', 'ok', f'V_i={v_i:.4g} m/s > V_T={v_f:.4g} m/s')


def validity_checks(c_init: float, v_i: float, v_f: float,
                    delta_i: Optional[float] = None) -> List[Check]:
    """
    Return the paper's requirements on a deceleration, as structured checks.

    - ``v_i_above_v_terminal``: V_i > V_T, a deceleration (after Eq. 10); error otherwise,
      warn below :data:`SPEED_RATIO_WARN` V_T (beta by Eq. 10 ill-conditioned).
    - ``c_init_positive``: C_init > 0, no drag reversal (after Eq. 10); error otherwise.
    - ``speed_ratio_below_4``: V_i/V_f < 4, no wake recontact / drag reversal (requirement 4);
      error otherwise.
    - ``delta_i_below_1``: delta(t_i) <~ 1 (requirement 5): ok up to 1, warn up to
      :data:`DELTA_ERROR` (= 5; the paper's drops reach 3.17), error above. Omitted when
      ``delta_i`` is None.

    A non-finite input makes the checks that use it "error" (never an exception), so the
    result can go straight into diagnostics.

    Parameters
    ----------
    c_init : float
        C_init.
    v_i : float
        V_i, m/s.
    v_f : float
        Final (terminal) speed V_f = V_T, m/s.
    delta_i : float, optional
        delta(t_i) (Eq. 6 at the start of the deceleration).

    Returns
    -------
    list of Check

    """
    def finite(x):
        return isinstance(x, (int, float, np.floating, np.integer)) and math.isfinite(x)

    checks = []
    if finite(v_i) and finite(v_f):
        checks.append(_terminal_speed_check(v_i, v_f))
    else:
        checks.append(Check('v_i_above_v_terminal', 'error',
                            f'V_i={v_i!r} or V_T={v_f!r} is not a finite number'))
    if finite(c_init):
        ok = c_init > 0.0
        checks.append(Check('c_init_positive', 'ok' if ok else 'error',
                            f'C_init={c_init:.4g} {">" if ok else "<="} 0'))
    else:
        checks.append(Check('c_init_positive', 'error',
                            f'C_init={c_init!r} is not a finite number'))
    if finite(v_i) and finite(v_f) and v_f > 0.0:
        ratio = v_i / v_f
        ok = ratio < SPEED_RATIO_LIMIT
        checks.append(Check('speed_ratio_below_4', 'ok' if ok else 'error',
                            f'V_i/V_f={ratio:.4g} {"<" if ok else ">="} {SPEED_RATIO_LIMIT:g}'))
    else:
        checks.append(Check('speed_ratio_below_4', 'error',
                            f'V_i/V_f undefined (V_i={v_i!r}, V_f={v_f!r})'))
    if delta_i is not None:
        if not finite(delta_i):
            checks.append(Check('delta_i_below_1', 'error',
                                f'delta_i={delta_i!r} is not a finite number'))
        elif delta_i <= DELTA_WARN:
            checks.append(Check('delta_i_below_1', 'ok',
                                f'delta_i={delta_i:.3g} <= {DELTA_WARN:g}'))
        elif delta_i <= DELTA_ERROR:
            checks.append(Check('delta_i_below_1', 'warn', f'delta_i={delta_i:.3g} > '
                                f'{DELTA_WARN:g}: C(t) may depend on a(t)'))
        else:
            checks.append(Check('delta_i_below_1', 'error',
                                f'delta_i={delta_i:.3g} > {DELTA_ERROR:g}: far outside the model'))
    return checks


def worst_level(checks: List[Check]) -> str:
    """Return the most severe level among ``checks`` (``"ok"`` if empty)."""
    return max((c.level for c in checks), key=LEVELS.index, default='ok')
