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
  baselines, the scoring window of ``replay`` shaded;
* ``opening``: the opening load predicted during the inflation (``/decel_drag/opening``) at
  each prediction's stamp, with its 5-95 % band, against the measured peak; below, the
  predicted peak time and end of inflation against the measured peak time and the estimated
  t_f; the judging point of ``opening_score`` (:data:`~.opening_score.FILL_SHARE` of the
  fill) and ``riser_limit_load`` marked.

Times are relative to line stretch (s), or to the first riser-load sample if none was detected.
Figures are drawn on :class:`matplotlib.figure.Figure` with the Agg canvas, never through
``pyplot``, so no display and no global state is involved and worker processes can render in
parallel. Missing pieces (no line stretch detected, no post-inflation estimate, no opening
prediction) leave their curves out and say so on the figure.
"""
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..estimation.opening import ALARM_Z, OPENING_STATUS
from ..events import FORECAST_COLUMNS
from ..physics import model
from ..recording.bag import AIRSPEED_TOPIC, Recording
from ..recording.cdr import CdrError, decode_stamped6
from ..physics.inflation import integrate_inflation
from .opening_score import FILL_SHARE, PEAK_TOLERANCE
from .replay import OPENING_COLUMNS, SCORE_WINDOW, ReplayResult

FOOT = 0.3048
#: figure name -> file suffix, in report order
FIGURES = ('riser_force', 'speed', 'drag_function', 'forecast_error', 'opening')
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
#: size of the two-panel opening figure, in
OPENING_SIZE = (7.5, 6.4)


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
    opening : OpeningCurves or None
        The opening predictions against the measured peak (:func:`opening_curves`).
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
    opening: Optional['OpeningCurves'] = None
    notes: List[str] = field(default_factory=list)


@dataclass
class OpeningCurves:
    """
    What the ``opening`` figure draws: the first drop's opening predictions and its measured peak.

    Times relative to line stretch (s), loads in N.

    Attributes
    ----------
    t : numpy.ndarray
        Stamp of each prediction (its last load sample), s.
    peak, low, high : numpy.ndarray
        Predicted peak total riser load and its 5-95 % band, mean -/+ 1.645 sigma
        (:data:`~decel_drag_ros.estimation.opening.ALARM_Z`: the high edge is the alarm's
        bound), N.
    peak_time, t_fill : numpy.ndarray
        Predicted time of the peak and end of inflation, s.
    measured_peak, measured_peak_time : float or None
        Largest measured total riser load from line stretch to the estimated t_f (N), and its
        time (s); None without an estimated t_f.
    t_judge : float or None
        :data:`~.opening_score.FILL_SHARE` of the estimated fill time, s.
    judged : int or None
        Index of the prediction judged: the latest at or before ``t_judge``.
    alarm : int or None
        Index of the first prediction whose 95 % bound exceeds ``limit``.
    limit : float or None
        ``riser_limit_load``, N.
    notes : list of str
        What could not be drawn, and why.

    """

    t: np.ndarray
    peak: np.ndarray
    low: np.ndarray
    high: np.ndarray
    peak_time: np.ndarray
    t_fill: np.ndarray
    measured_peak: Optional[float] = None
    measured_peak_time: Optional[float] = None
    t_judge: Optional[float] = None
    judged: Optional[int] = None
    alarm: Optional[int] = None
    limit: Optional[float] = None
    notes: List[str] = field(default_factory=list)


def opening_curves(result: ReplayResult, t0: float) -> OpeningCurves:
    """
    Return the first drop's opening predictions and measured peak, times relative to ``t0`` (s).

    The first drop's predictions are those stamped from its line stretch to the next drop's
    (``result.openings``); its measured peak is the largest of ``result.measured_load`` from
    line stretch to the estimated end of inflation t_f.
    """
    est = result.estimate
    t_ls, t_end = est.t_line_stretch, est.t_inflation_end
    rows = result.openings
    if t_ls is None:
        rows = rows[:0]
    else:
        later = [d['t_line_stretch'] for d in result.summary.get('drops', [])[1:]
                 if d['t_line_stretch'] is not None and d['t_line_stretch'] > t_ls]
        stamps = rows[:, 0]
        rows = rows[(stamps >= t_ls) & (stamps < min(later, default=math.inf))]
    column = {name: rows[:, i] for i, name in enumerate(OPENING_COLUMNS)}
    peak, sigma = column['peak_riser_load'], column['peak_riser_load_std']
    limit = result.riser_limit_load
    out = OpeningCurves(t=column['stamp'] - t0, peak=peak, low=peak - ALARM_Z * sigma,
                        high=peak + ALARM_Z * sigma, peak_time=column['peak_time'] - t0,
                        t_fill=column['t_inflation_end'] - t0, limit=limit)
    if not len(rows):
        out.notes.append('no opening prediction' + (
            ' (no line stretch detected)' if t_ls is None else
            f' (the opening status: {_opening_status(result)})'))
    if limit is not None:
        raised = np.flatnonzero(out.high > limit)
        out.alarm = int(raised[0]) if len(raised) else None
    if t_ls is None or t_end is None:
        if t_ls is not None:
            out.notes.append('no end of inflation estimated: no measured peak')
        return out
    t, load = result.measured_t, result.measured_load
    inside = np.flatnonzero((t >= t_ls) & (t <= t_end) & np.isfinite(load))
    if len(inside):
        top = inside[np.argmax(load[inside])]
        out.measured_peak, out.measured_peak_time = float(load[top]), float(t[top]) - t0
    out.t_judge = t_ls + FILL_SHARE * (t_end - t_ls) - t0
    judged = np.flatnonzero(out.t <= out.t_judge)
    out.judged = int(judged[-1]) if len(judged) else None
    return out


def _opening_status(result: ReplayResult) -> str:
    """Return the message of the last ``decel_drag: opening`` status, or '-'."""
    statuses = result.diagnostics.statuses if result.diagnostics is not None else []
    return next((s.message for s in statuses if s.name == OPENING_STATUS), '-')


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
    out = Curves(t0=t0, weight=drop.weight, line_stretch=t_ls is not None,
                 opening=opening_curves(result, t0))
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


def _mark_times(ax, c: Curves, extra=(), labels: bool = True) -> None:
    """
    Vertical lines at line stretch, t_f and the ``extra`` (time, label, line style) marks.

    Labelled along them near the bottom unless not ``labels``.
    """
    marks = [(0.0, 'line stretch', '-.')] if c.line_stretch else []
    if c.t_fill is not None:
        marks.append((c.t_fill, f'$t_f$ = {c.t_fill:#.3g} s', '--'))
    for t, label, style in marks + list(extra):
        ax.axvline(t, color='k', lw=0.8, ls=style)
        if labels:
            ax.annotate(label, (t, 0.03), xycoords=('data', 'axes fraction'), xytext=(-3, 0),
                        textcoords='offset points', fontsize=8, rotation=90, ha='right',
                        va='bottom')


def _notes(ax, notes: List[str]) -> None:
    """Write ``notes`` (what could not be drawn) in the axes' lower right corner."""
    text = '\n'.join(notes)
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
    _notes(ax, c.notes)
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
    _notes(ax, c.notes)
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
    _notes(ax, c.notes)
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
    _notes(ax, c.notes)
    return fig


def _opening_x_limits(result: ReplayResult, c: Curves, o: OpeningCurves) -> Tuple[float, float]:
    """Line stretch (a little before) to past the end of inflation and the last prediction."""
    ends = [t for t in (c.t_fill, o.measured_peak_time) if t is not None] + list(o.t[-1:])
    if not ends and len(result.measured_t):   # (no line stretch: the whole recording)
        ends = [float(result.measured_t[-1]) - c.t0]
    right = max(ends + [1e-3])
    return -0.04 * right, 1.12 * right


def opening_figure(result: ReplayResult, c: Curves, title: str) -> Figure:
    """
    Draw the opening prediction during the inflation against the measured peak.

    Top: each prediction's peak total riser load per unit payload weight with its 5-95 % band
    at the prediction's stamp, the measured peak and load, ``riser_limit_load``; bottom: the
    predicted peak time and end of inflation against the measured peak time and the estimated
    t_f. Line stretch, t_f and the judging point (:data:`~.opening_score.FILL_SHARE` of the
    fill) are marked on both.
    """
    o, w = c.opening, c.weight
    fig = Figure(figsize=OPENING_SIZE, dpi=DPI)
    FigureCanvasAgg(fig)
    fig.subplots_adjust(left=0.11, right=0.89, bottom=0.08, top=0.91, hspace=0.08)
    grid = fig.add_gridspec(2, 1, height_ratios=(2.1, 1.0))
    ax = fig.add_subplot(grid[0])
    low_ax = fig.add_subplot(grid[1], sharex=ax)
    ax.set_title(f'{title}\nopening load predicted during the inflation', fontsize=10)
    ax.set_ylabel('total riser force / W (-)')
    low_ax.set_ylabel('time since\nline stretch (s)' if c.line_stretch else 'time (s)')
    low_ax.set_xlabel(('prediction stamp, ' if c.line_stretch else '') + _time_label(c))
    ax.tick_params(labelbottom=False)
    for axes in (ax, low_ax):
        axes.grid(True, lw=0.4, alpha=0.5)
    x_lo, x_hi = _opening_x_limits(result, c, o)
    shown = (result.measured_t - c.t0 >= x_lo) & (result.measured_t - c.t0 <= x_hi) & \
        np.isfinite(result.measured_load)
    ax.plot(result.measured_t[shown] - c.t0, result.measured_load[shown] / w, color='0.6',
            lw=0.6, alpha=0.7, label='measured (sum of cells)')
    red = _STYLE['forecast']['color']
    if len(o.t):
        ax.fill_between(o.t, o.low / w, o.high / w, color=red, alpha=0.2, lw=0.0,
                        step='post', label='5-95 % band (mean $\\pm$ 1.645 $\\sigma$)')
        ax.plot(o.t, o.peak / w, color=red, lw=1.4, marker='.', ms=3, drawstyle='steps-post',
                label=f'predicted peak ({len(o.t)} predictions)')
        low_ax.plot(o.t, o.t_fill, color='tab:blue', lw=1.6, marker='.', ms=3,
                    drawstyle='steps-post', label='predicted end of inflation')
        low_ax.plot(o.t, o.peak_time, color=red, lw=1.0, marker='.', ms=3,
                    drawstyle='steps-post', label='predicted peak time')
    if o.measured_peak is not None:
        ax.axhline(o.measured_peak / w, color='k', lw=1.0,
                   label=f'measured peak {o.measured_peak / w:.3g} '
                         f'({o.measured_peak / 1e3:.3g} kN)')
        ax.plot(o.measured_peak_time, o.measured_peak / w, 'kx', ms=7)
        low_ax.axhline(o.measured_peak_time, color='k', lw=1.0,
                       label=f'measured peak time {o.measured_peak_time:.3g} s')
    if len(o.t):
        low_ax.plot([x_lo, x_hi], [x_lo, x_hi], color='0.5', lw=0.8, ls=':',
                    label="the prediction's stamp")
    if c.t_fill is not None:
        low_ax.axhline(c.t_fill, color='tab:blue', lw=0.9, ls='--',
                       label=f'estimated $t_f$ {c.t_fill:.3g} s')
    if o.judged is not None:
        i = o.judged
        text = f'at {FILL_SHARE:.0%} of the fill: {o.peak[i] / w:.3g}'
        if o.measured_peak:
            error = o.peak[i] / o.measured_peak - 1.0
            text += (f' ({error:+.1%} of the measured; '
                     f'{"within" if abs(error) <= PEAK_TOLERANCE else "outside"} '
                     f'{PEAK_TOLERANCE:.0%})')
        ax.plot(o.t[i], o.peak[i] / w, 'o', mfc='none', mec='k', ms=9, mew=1.2, label=text)
    if o.limit is not None:
        ax.axhline(o.limit / w, color='tab:orange', lw=1.2, ls='-.',
                   label=f'riser_limit_load {o.limit / w:.3g} ({o.limit / 1e3:.3g} kN)')
        if o.alarm is not None:
            ax.plot(o.t[o.alarm], o.limit / w, '^', color='tab:orange', ms=8,
                    label=f'alarm (95 % bound above the limit) at {o.t[o.alarm]:.3g} s')
    judge = [] if o.t_judge is None else [(o.t_judge, f'{FILL_SHARE:.0%} of the fill', ':')]
    _mark_times(ax, c, judge)
    _mark_times(low_ax, c, judge, labels=False)
    ax.set_xlim(x_lo, x_hi)
    tops = [float(np.max(o.high)) if len(o.t) else 0.0, o.measured_peak or 0.0]
    if shown.any():
        tops.append(float(np.max(result.measured_load[shown])))
    if o.limit is not None and o.limit <= 3.0 * max(tops):
        tops.append(o.limit)
    ax.set_ylim(0.0, 1.4 * max(max(tops) / w, 1.0))   # room for the legend
    kn = ax.secondary_yaxis('right', functions=(lambda f: f * w / 1e3, lambda k: k * 1e3 / w))
    kn.set_ylabel('total riser force (kN)')
    ax.legend(loc='upper left', fontsize=7.5, ncol=2)
    if low_ax.get_legend_handles_labels()[0]:
        low_ax.legend(loc='upper left', fontsize=7, ncol=2)
    times = np.concatenate([o.peak_time, o.t_fill] + [
        [t] for t in (o.measured_peak_time, c.t_fill) if t is not None])
    if len(times):
        low_ax.set_ylim(0.0, 1.6 * max(float(np.max(times)), 1e-3))
    _notes(low_ax, c.notes + o.notes)
    return fig


_RENDERERS = {'riser_force': riser_force_figure, 'speed': speed_figure,
              'drag_function': drag_function_figure, 'forecast_error': forecast_error_figure,
              'opening': opening_figure}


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
    return paths, c.notes + c.opening.notes
