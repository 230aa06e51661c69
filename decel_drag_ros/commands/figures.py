"""
The report's per-recording figures, after the paper's Figs. 3-6 and 8-11 (matplotlib, headless).

From one :class:`~decel_drag_ros.commands.replay.ReplayResult`:

* ``riser_force``: total riser force per unit payload weight F_r / W vs time (Figs. 3-6): the
  measurement, the fitted inflation phase (Eqs. 17-19 with the estimate's b0, b1, t_f), the
  first post-inflation forecast (Eqs. 19-20) with its 5-95 % band and the two constant-C
  baselines, line stretch and the end of inflation t_f marked;
* ``speed``: speed vs time: the airspeed sensor (if any), the fused estimate, the fitted
  inflation, the forecast with its 5-95 % band and the terminal speed V_T;
* ``drag_function``: C(t) = C_init (V/V_i)^(beta - 2) (Eq. 9) along the forecast speed after
  inflation (Figs. 8-11);
* ``forecast_error``: predicted minus measured riser force vs time for the forecast and the
  baselines, the scoring window of ``replay`` shaded.

Times are relative to line stretch (s), or to the first riser-load sample if none was detected.
Figures are drawn on :class:`matplotlib.figure.Figure` with the Agg canvas, never through
``pyplot``, so no display and no global state is involved and worker processes can render in
parallel. Missing pieces (no line stretch detected, no post-inflation estimate) leave their curves
out and say so on the figure.
"""
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..events import FORECAST_COLUMNS
from ..physics import model
from ..recording.bag import AIRSPEED_TOPIC, Recording
from ..recording.cdr import CdrError, decode_stamped6
from ..physics.inflation import integrate_inflation
from .replay import SCORE_WINDOW, ReplayResult

FOOT = 0.3048
#: figure name -> file suffix, in report order
FIGURES = ('riser_force', 'speed', 'drag_function', 'forecast_error')
#: the paper's names of the parachutes of the bundled drops (Table 3 header), by preset name
PARACHUTE_NAMES = {
    'half_scale_cross': 'half-scale cross (cruciform)',
    'half_scale_c9': 'half-scale C-9 (flat circular)',
    'full_scale_cross': 'full-scale cross (cruciform)',
    'full_scale_navy': 'full-scale U.S. Navy (flat circular)',
    'control_beta2': 'beta = 2 control (flat circular)',
    'fault_injection': 'full-scale cross with sensor faults',
    'imu_gnss_200hz': 'full-scale cross with a payload IMU and a GNSS',
}
#: baseline name -> legend label
BASELINE_LABELS = {'steady': r'constant $C_D^{steady}$ ($\beta$ = 2)',
                   'cinit': r'constant $C^{init}$ ($\beta$ = 2)'}
_STYLE = {'measured': dict(color='0.45', lw=0.7),
          'sensor': dict(color='0.45', ls='none', marker='.', ms=3),
          'fused': dict(color='tab:green', lw=1.2), 'inflation': dict(color='tab:blue', lw=2.0),
          'forecast': dict(color='tab:red', lw=2.0),
          'steady': dict(color='tab:purple', lw=1.3, ls='--'),
          'cinit': dict(color='tab:orange', lw=1.3, ls=':')}
DPI = 110
SIZE = (7.5, 4.6)


def parachute_title(name: str, canopy_diameter: float) -> str:
    """Return ``<name>: <parachute>, D = x ft (y m)`` for the recording ``name`` (file stem)."""
    chute = PARACHUTE_NAMES.get(name, name.replace('_', ' '))
    return f'{name}: {chute}, D = {canopy_diameter / FOOT:.1f} ft ({canopy_diameter:.2f} m)'


@dataclass
class Curves:
    """
    Everything the figures draw, on a time axis relative to line stretch (s, SI units).

    Attributes
    ----------
    t0 : float
        The time origin on the recording's clock: line stretch, else the first riser-load sum, s.
    line_stretch : bool
        Whether t0 is line stretch.
    weight : float
        Payload weight W, N.
    t_fill : float or None
        End of inflation t_f relative to t0, s.
    inflation : tuple of numpy.ndarray or None
        (t, speed, riser_load) of Eqs. 17-19 with the fitted b0, b1, t_f.
    forecast : tuple of numpy.ndarray or None
        (t, speed, riser_load) of the first post-inflation forecast.
    forecast_band : tuple of numpy.ndarray or None
        (t, riser_load_p05, riser_load_p95, speed_p05, speed_p95) of the same forecast: its
        5-95 % bands.
    baselines : dict
        Baseline name -> (t, speed, riser_load).
    drag_function : tuple of numpy.ndarray or None
        (t, C) along the forecast speed (Eq. 9).
    notes : list of str
        What could not be drawn, and why.

    """

    t0: float
    weight: float
    line_stretch: bool = True
    t_fill: Optional[float] = None
    inflation: Optional[Tuple[np.ndarray, np.ndarray, np.ndarray]] = None
    forecast: Optional[Tuple[np.ndarray, np.ndarray, np.ndarray]] = None
    forecast_band: Optional[Tuple[np.ndarray, ...]] = None
    baselines: Dict[str, Tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)
    drag_function: Optional[Tuple[np.ndarray, np.ndarray]] = None
    notes: List[str] = field(default_factory=list)


def line_stretch_angle(path, t_line_stretch: float) -> Optional[float]:
    """
    Flight-path angle from the vertical at line stretch, rad, from the airspeed sensor.

    theta = atan2(|v_horizontal|, -v_z) of the ``/drop/airspeed`` sample nearest
    ``t_line_stretch`` (the estimator's convention); None if the recording has none.
    """
    best = None
    for message in Recording(path).messages(topics=[AIRSPEED_TOPIC]):
        try:
            stamp, _, vx, vy, vz, _, _, _ = decode_stamped6(message.data)
        except CdrError:
            continue
        gap = abs(stamp - t_line_stretch)
        if math.isfinite(gap) and (best is None or gap < best[0]):
            best = (gap, math.atan2(math.hypot(vx, vy), -vz))
        elif best is not None and stamp > t_line_stretch:
            break
    return None if best is None else min(max(best[1], 0.0), math.pi - 1e-6)


def _speed_at(result: ReplayResult, t: float) -> Optional[float]:
    """V at absolute time t: the fused estimate where known, else the airspeed sensor, m/s."""
    for stamps, speeds in ((result.measured_t, result.fused_speed),
                           (result.airspeed_t, result.airspeed)):
        known = np.isfinite(speeds)
        if known.any() and stamps[known][0] <= t <= stamps[known][-1]:
            return float(np.interp(t, stamps[known], speeds[known]))
    return None


def curves(result: ReplayResult) -> Curves:
    """Return the curves of :data:`FIGURES` for one replayed recording."""
    est, drop = result.estimate, result.drop
    t_ls = est.t_line_stretch
    if t_ls is None:
        t0 = float(result.measured_t[0]) if len(result.measured_t) else 0.0
    else:
        t0 = float(t_ls)
    out = Curves(t0=t0, weight=drop.weight, line_stretch=t_ls is not None)
    if t_ls is None:
        out.notes.append('no line stretch detected: time from the first riser-load sample')
    if est.t_inflation_end is not None and t_ls is not None:
        out.t_fill = float(est.t_inflation_end) - t0
    if None in (est.b0, est.b1, est.fill_time, t_ls):
        out.notes.append('no inflation fit')
    else:
        v0 = _speed_at(result, t0)
        theta0 = line_stretch_angle(result.path, t0)
        try:
            if v0 is None:
                raise ValueError('no speed at line stretch')
            if theta0 is None:
                raise ValueError(f'no flight-path angle at line stretch (no {AIRSPEED_TOPIC})')
            tau = np.linspace(0.0, float(est.fill_time), 240)
            run = integrate_inflation(drop, est.b0, est.b1, float(est.fill_time), v0, theta0, tau)
            out.inflation = (run.t, run.speed, run.riser_load)
        except ValueError as exc:
            out.notes.append(f'inflation phase not drawn: {exc}')
    first = result.first_forecast
    if first is None or not len(first.points):
        out.notes.append(f'no post-inflation forecast (estimator phase: {est.phase})')
        return out
    p = first.points
    out.forecast = (p[:, 0] - t0, p[:, 1], p[:, 2])
    out.forecast_band = (p[:, 0] - t0, *(p[:, FORECAST_COLUMNS.index(name)] for name in (
        'riser_load_p05', 'riser_load_p95', 'speed_p05', 'speed_p95')))
    out.baselines = {name: (b.t - t0, b.speed, b.riser_load)
                     for name, b in result.baselines.items()}
    try:
        out.drag_function = (p[:, 0] - t0, np.asarray(
            model.drag_function(p[:, 1], est.c_init, est.v_i, est.beta)))
    except (TypeError, ValueError) as exc:
        out.notes.append(f'C(t) not drawn: {exc}')
    return out


def forecast_residual(t, predicted, measured_t, measured, t_start: float, t_end: float):
    """
    Predicted minus measured at the measurement stamps in [t_start, t_end].

    (as ``replay`` scores: linear interpolation, the prediction held at its last value after its
    end).
    """
    inside = (measured_t >= t_start) & (measured_t <= t_end) & np.isfinite(measured)
    return measured_t[inside], np.interp(measured_t[inside], t, predicted) - measured[inside]


def _time_label(c: Curves) -> str:
    return ('time since line stretch (s)' if c.line_stretch
            else 'time since the first riser-load sample (s)')


def _new_figure(title: str, xlabel: str, ylabel: str):
    fig = Figure(figsize=SIZE, dpi=DPI)
    FigureCanvasAgg(fig)
    # fixed: a layout engine doubles the cost
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.11, top=0.88)
    ax = fig.add_subplot()
    ax.set_title(title, fontsize=10)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, lw=0.4, alpha=0.5)
    return fig, ax


def _mark_times(ax, c: Curves) -> None:
    """Vertical lines at line stretch and t_f, labelled along them near the bottom."""
    marks = [(0.0, 'line stretch', '-.')] if c.line_stretch else []
    if c.t_fill is not None:
        marks.append((c.t_fill, f'$t_f$ = {c.t_fill:#.3g} s', '--'))
    for t, label, style in marks:
        ax.axvline(t, color='k', lw=0.8, ls=style)
        ax.annotate(label, (t, 0.03), xycoords=('data', 'axes fraction'), xytext=(-3, 0),
                    textcoords='offset points', fontsize=8, rotation=90, ha='right', va='bottom')


def _notes(ax, c: Curves, extra: str = '') -> None:
    text = '\n'.join(c.notes + ([extra] if extra else []))
    if text:
        ax.text(0.99, 0.02, text, transform=ax.transAxes, ha='right', va='bottom', fontsize=7,
                color='tab:red', wrap=True)


def _parameter_box(ax, result: ReplayResult) -> None:
    """Draw the box of the figure's inputs (SI units), as the paper's figures list theirs."""
    est, d = result.estimate, result.drop

    def g(x, fmt='.4g'):
        return '-' if x is None else format(float(x), fmt)

    lines = [f'm = {d.payload_mass:.4g} kg, S = {d.canopy_area:.4g} m$^2$, '
             f'$\\rho$ = {d.air_density:.4g} kg/m$^3$',
             f'$b_0$ = {g(est.b0)} m$^2$, $b_1$ = {g(est.b1)} m$^2$/s$^6$, '
             f'$t_f$ = {g(est.fill_time)} s',
             f'$C^{{init}}$ = {g(est.c_init)}, $C_D^{{steady}}$ = {g(est.cd_steady)}, '
             f'$V_i$ = {g(est.v_i)} m/s, $\\beta$ = {g(est.beta, ".3g")}']
    ax.text(0.99, 0.98, '\n'.join(lines), transform=ax.transAxes, ha='right', va='top', fontsize=7,
            bbox=dict(boxstyle='round', fc='white', ec='0.7', alpha=0.85))


def _x_limits(ax, result: ReplayResult, c: Curves) -> None:
    if len(result.measured_t):
        ax.set_xlim(min(-0.3, float(result.measured_t[0]) - c.t0),
                    float(result.measured_t[-1]) - c.t0)


def riser_force_figure(result: ReplayResult, c: Curves, title: str) -> Figure:
    """Total riser force per unit payload weight vs time since line stretch (paper Figs. 3-6)."""
    fig, ax = _new_figure(f'{title}\nriser force per unit payload weight',
                          _time_label(c), 'total riser force / W (-)')
    w = c.weight
    ax.plot(result.measured_t - c.t0, result.measured_load / w, label='measured (sum of cells)',
            **_STYLE['measured'])
    if c.inflation is not None:
        ax.plot(c.inflation[0], c.inflation[2] / w,
                label='fitted inflation (Eqs. 17-19)', **_STYLE['inflation'])
    for name, (t, _, load) in c.baselines.items():
        ax.plot(t, load / w, label=BASELINE_LABELS.get(name, name), **_STYLE.get(name, {}))
    if c.forecast is not None:
        ax.plot(c.forecast[0], c.forecast[2] / w,
                label='first forecast (Eqs. 19-20)', **_STYLE['forecast'])
        _band(ax, c.forecast_band[0], c.forecast_band[1] / w, c.forecast_band[2] / w)
    _mark_times(ax, c)
    _x_limits(ax, result, c)
    bottom, top = ax.get_ylim()
    ax.set_ylim(min(0.0, bottom), top + 0.3 * (top - min(0.0, bottom)))  # room for the parameters
    _parameter_box(ax, result)
    ax.legend(loc='center right', fontsize=8)
    _notes(ax, c)
    return fig


def _band(ax, t, low, high) -> None:
    """Shade the first forecast's 5-95 % band between ``low`` and ``high`` at ``t``."""
    ax.fill_between(t, low, high, color=_STYLE['forecast']['color'], alpha=0.2, lw=0.0,
                    label='first forecast, 5-95 % band')


def speed_figure(result: ReplayResult, c: Curves, title: str) -> Figure:
    """Speed vs time: sensor, fused estimate, fitted inflation, forecast, terminal speed V_T."""
    fig, ax = _new_figure(f'{title}\nspeed relative to the air', _time_label(c), 'speed V (m/s)')
    if len(result.airspeed):
        ax.plot(result.airspeed_t - c.t0, result.airspeed, label='airspeed sensor',
                **_STYLE['sensor'])
    ax.plot(result.measured_t - c.t0, result.fused_speed,
            label='fused estimate', **_STYLE['fused'])
    if c.inflation is not None:
        ax.plot(c.inflation[0], c.inflation[1],
                label='fitted inflation (Eqs. 17-19)', **_STYLE['inflation'])
    for name, (t, speed, _) in c.baselines.items():
        ax.plot(t, speed, label=BASELINE_LABELS.get(name, name), **_STYLE.get(name, {}))
    if c.forecast is not None:
        ax.plot(c.forecast[0], c.forecast[1],
                label='first forecast (Eqs. 19-20)', **_STYLE['forecast'])
        _band(ax, c.forecast_band[0], c.forecast_band[3], c.forecast_band[4])
    v_t = result.summary.get('v_terminal')
    if v_t is not None:
        ax.axhline(v_t, color='k', lw=0.9, ls=':', label=f'$V_T$ = {v_t:.3g} m/s')
    _mark_times(ax, c)
    _x_limits(ax, result, c)
    ax.set_ylim(bottom=0.0)
    ax.legend(loc='upper right', fontsize=8)
    _notes(ax, c)
    return fig


def drag_function_figure(result: ReplayResult, c: Curves, title: str) -> Figure:
    """C(t) after inflation along the forecast speed, Eq. 9 (paper Figs. 8-11)."""
    fig, ax = _new_figure(f'{title}\ndrag function after inflation', _time_label(c),
                          'drag function C(t) (-)')
    est = result.estimate
    if c.drag_function is not None:
        ax.plot(*c.drag_function, label=r'$C^{init} (V/V_i)^{\beta-2}$ along the forecast (Eq. 9)',
                **_STYLE['forecast'])
    cd = result.summary.get('cd_steady')
    if cd is not None:
        ax.axhline(cd, color='tab:purple', lw=1.0, ls='--', label=f'$C_D^{{steady}}$ = {cd:.3g}')
    if est.c_init is not None:
        ax.axhline(est.c_init, color='tab:orange', lw=1.0, ls=':',
                   label=f'$C^{{init}}$ = {est.c_init:.3g}')
    if c.t_fill is not None:
        ax.axvline(c.t_fill, color='k', lw=0.8, ls='--')
    if c.drag_function is not None:
        ax.set_xlim(c.drag_function[0][0], c.drag_function[0][-1])
    ax.set_ylim(bottom=0.0, top=max(ax.get_ylim()[1], 1.0))
    ax.legend(loc='upper right', fontsize=8)
    _notes(ax, c)
    return fig


def forecast_error_figure(result: ReplayResult, c: Curves, title: str) -> Figure:
    """Predicted minus measured riser force vs time, from the first post-inflation forecast on."""
    fig, ax = _new_figure(f'{title}\nforecast error (predicted - measured)', _time_label(c),
                          'riser force error (N)')
    s = result.summary
    rms = {'forecast': s.get('forecast_rms_error'), 'steady': s.get('baseline_steady_rms_error'),
           'cinit': s.get('baseline_cinit_rms_error')}
    if c.forecast is not None and len(result.measured_t):
        t_start, t_end = c.forecast[0][0], float(result.measured_t[-1]) - c.t0
        measured_t = result.measured_t - c.t0
        series = dict(c.baselines, forecast=c.forecast)
        labels = dict(BASELINE_LABELS, forecast='first forecast (Eqs. 19-20)')
        for name in ('steady', 'cinit', 'forecast'):
            if name in series:
                t, _, load = series[name]
                et, err = forecast_residual(
                    t, load, measured_t, result.measured_load, t_start, t_end)
                label = labels[name] + ('' if rms[name] is None else f', RMS {rms[name]:.3g} N')
                ax.plot(et, err, label=label, **dict(_STYLE[name], lw=0.9))
        ax.axvspan(t_start, t_start + SCORE_WINDOW, color='0.9', zorder=0,
                   label=f'scored window ({SCORE_WINDOW:g} s)')
        ax.axhline(0.0, color='k', lw=0.6)
        ax.set_xlim(t_start, t_end)
        ax.legend(loc='upper right', fontsize=8)
    _notes(ax, c)
    return fig


_RENDERERS = {'riser_force': riser_force_figure, 'speed': speed_figure,
              'drag_function': drag_function_figure, 'forecast_error': forecast_error_figure}


def render_figures(result: ReplayResult, out_dir, stem: str,
                   name: Optional[str] = None) -> Tuple[Dict[str, Path], List[str]]:
    """
    Write the :data:`FIGURES` of one recording as ``<out_dir>/<stem>_<figure>.png``.

    Parameters
    ----------
    result : ReplayResult
        The replayed recording.
    out_dir : str or Path
        Existing folder.
    stem : str
        File-name prefix (unique per recording in a report).
    name : str, optional
        Recording name for the title (default ``stem``; a preset name gets the paper's parachute
        name).

    Returns
    -------
    (dict, list of str)
        Figure name -> PNG path, and the notes on what could not be drawn.

    """
    c = curves(result)
    title = parachute_title(name or stem, result.drop.canopy_diameter)
    paths = {}
    for key in FIGURES:
        fig = _RENDERERS[key](result, c, title)
        paths[key] = Path(out_dir) / f'{stem}_{key}.png'
        fig.savefig(paths[key])
    return paths, list(c.notes)
