"""
What flows through the core: telemetry samples in, drag / forecast / diagnostics out.

Data flows one way: messages -> :class:`AirspeedSample` / :class:`RiserLoadSample` ->
``estimator.DropEstimator`` -> :class:`DragOutput` / :class:`ForecastOutput` /
:class:`DiagnosticsOutput` (and :class:`EstimateOutput`, made by the pipeline from the estimate)
-> ROS messages (node) or MCAP records (replay).
All quantities are SI; stamps are seconds on the inputs' clock (``header.stamp``).
Inputs are ``NamedTuple`` so that building one per message costs as little as possible.
"""
from dataclasses import dataclass, field
from typing import Callable, Dict, NamedTuple, Optional, Tuple

import numpy as np

#: ``diagnostic_msgs/DiagnosticStatus`` levels
OK, WARN, ERROR, STALE = 0, 1, 2, 3

#: column order of :attr:`ForecastOutput.points` and of ``/decel_drag/forecast``: the forecast,
#: then the 5 % and 95 % quantiles of its riser load and speed
FORECAST_COLUMNS = ('t', 'speed', 'riser_load', 'drag', 'theta', 'altitude',
                    'riser_load_p05', 'riser_load_p95', 'speed_p05', 'speed_p95')
#: value order of :attr:`EstimateOutput.values` and of ``/decel_drag/estimate``: fields of
#: :class:`Estimate`
ESTIMATE_FIELDS = ('c_init', 'beta', 'v_i', 't_inflation_end', 'v_terminal', 'cd_steady',
                   'delta_i', 't_line_stretch', 'estimate_stamp', 'b0', 'b1', 'fill_time')


class AirspeedSample(NamedTuple):
    """
    One ``/drop/airspeed`` sample: payload velocity relative to the air.

    Attributes
    ----------
    topic : str
        Topic it arrived on.
    stamp : float
        ``header.stamp`` in s.
    vx, vy, vz : float
        Velocity relative to the air in a local level frame (x along the track, z up), m/s.
    frame_id : str
        ``header.frame_id`` (the frame of the published trajectory).

    """

    topic: str
    stamp: float
    vx: float
    vy: float
    vz: float
    frame_id: str = ''


class RiserLoadSample(NamedTuple):
    """
    One load-cell sample from ``/drop/riser_load/<cell>``.

    Attributes
    ----------
    topic : str
        Topic it arrived on.
    stamp : float
        ``header.stamp`` in s.
    cell : str
        Cell name (the last topic component, e.g. ``r0``).
    tension : float
        Cell tension |wrench.force| in N.

    """

    topic: str
    stamp: float
    cell: str
    tension: float


class DragOutput(NamedTuple):
    """
    Model drag vector at an airspeed sample's stamp (``/decel_drag/drag``).

    ``fx, fy, fz`` in N, opposite the airspeed vector; ``frame_id`` as the airspeed input.
    """

    stamp: float
    fx: float
    fy: float
    fz: float
    frame_id: str = ''


class ForecastOutput:
    """
    A forecast from the current state to terminal speed.

    (``/decel_drag/forecast``, ``/trajectory``).

    Either given its arrays, or lazily by ``compute``: the estimator snapshots the state a
    forecast starts from and the integration runs when ``points`` is first read, so that a
    consumer can publish the drag outputs of the same input first (the forecast does not delay
    them) and the result is the same whenever it is read.

    Parameters / attributes
    -----------------------
    stamp : float
        Input time (s) at which the forecast was made; ``points[0, 0]``.
    points : numpy.ndarray
        Shape (N, 10), columns :data:`FORECAST_COLUMNS`: absolute time (s), speed (m/s),
        predicted total riser load W cos(theta) - m a (N), drag (N), theta from the vertical
        (rad), altitude relative to the first point (m), then the 5 % and 95 % quantiles of
        the riser load (N) and of the speed (m/s). Empty (0, 10) if the integration failed or
        gave a non-finite value (consumers withhold such a forecast).
    downrange : numpy.ndarray
        Shape (N,), horizontal distance travelled from the first point along ``heading`` (m).
    heading : tuple of float
        Unit horizontal direction (x, y) of the airspeed at the forecast start.
    frame_id : str
        Frame of the airspeed input.
    compute : callable, optional
        ``compute() -> (points, downrange)``, called once, in place of the two arrays.
    band : callable, optional
        ``band() -> points`` with the quantile columns filled, called once (after ``compute``)
        when ``points`` is first read; until then, and where it fails, the quantiles are the
        values. ``base_points`` reads the forecast without computing the band.
    """

    __slots__ = ('stamp', 'heading', 'frame_id', '_compute', '_band', '_points', '_downrange')

    def __init__(self, stamp: float, points: Optional[np.ndarray] = None,
                 downrange: Optional[np.ndarray] = None, heading: Tuple[float, float] = (1.0, 0.0),
                 frame_id: str = '', compute: Optional[Callable[[], tuple]] = None,
                 band: Optional[Callable[[], np.ndarray]] = None):
        if compute is None and (points is None or downrange is None):
            raise ValueError('ForecastOutput needs points and downrange, or compute')
        self.stamp, self.heading, self.frame_id = stamp, heading, frame_id
        self._compute, self._band = compute, band
        self._points, self._downrange = points, downrange

    def _resolve(self) -> None:
        compute, self._compute = self._compute, None
        try:
            points, downrange = compute()
        except (ValueError, ArithmeticError):
            points, downrange = None, None
        if points is None or not (np.isfinite(points).all() and np.isfinite(downrange).all()):
            points, downrange = np.empty((0, len(FORECAST_COLUMNS))), np.empty(0)
        self._points, self._downrange = points, downrange

    def _resolve_band(self) -> None:
        band, self._band = self._band, None
        if not len(self._points):
            return
        try:
            banded = band()
        except (ValueError, ArithmeticError):
            return
        if banded.shape == self._points.shape and np.isfinite(banded).all():
            self._points = banded

    @property
    def base_points(self) -> np.ndarray:
        """Return the points without computing the band (quantile columns: maybe the values)."""
        if self._compute is not None:
            self._resolve()
        return self._points

    @property
    def points(self) -> np.ndarray:
        if self._compute is not None:
            self._resolve()
        if self._band is not None:
            self._resolve_band()
        return self._points

    @property
    def downrange(self) -> np.ndarray:
        if self._compute is not None:
            self._resolve()
        return self._downrange

    def __repr__(self) -> str:
        state = 'pending' if self._compute is not None else f'{len(self._points)} points'
        return f'ForecastOutput(stamp={self.stamp!r}, {state}, frame_id={self.frame_id!r})'


class EstimateOutput(NamedTuple):
    """
    The drag law as numbers, made when an estimate is first published and whenever it changes.

    (refined, or the next drop's).

    Attributes
    ----------
    stamp : float
        Input time it was made at, s.
    values : tuple of float
        The :data:`ESTIMATE_FIELDS` of the :class:`Estimate`, SI units.

    """

    stamp: float
    values: Tuple[float, ...]


@dataclass
class DiagnosticStatus:
    """
    One ``diagnostic_msgs/DiagnosticStatus``.

    Level (OK/WARN/ERROR/STALE), name, message, values, and the ``hardware_id`` it reports on ('' =
    the node itself).
    """

    name: str
    level: int
    message: str
    values: Dict[str, str] = field(default_factory=dict)
    hardware_id: str = ''


@dataclass
class DiagnosticsOutput:
    """A ``/diagnostics`` array at input time ``stamp`` (s)."""

    stamp: float
    statuses: list


@dataclass
class Estimate:
    """
    The drop estimate, in the paper's symbols (SI units); ``None`` where not yet known.

    ``c_init`` is C(t_f) = 2 F_D(t_f) / (rho S V_i^2); ``beta`` from Eq. 10; ``delta_i`` from
    Eq. 6 at t_f; ``b0``, ``b1`` (m^2, m^2/s^6) and ``fill_time`` (s) the Eq. 18 inflation fit;
    ``checks`` maps each validity requirement of the paper to "ok" / "warn" / "error";
    ``c_init_std``, ``beta_std``, ``v_i_std`` (m/s), ``t_inflation_end_std`` (s) and
    ``v_terminal_std`` (m/s) are the 1-sigma standard errors of those values
    (:mod:`~decel_drag_ros.estimation.uncertainty`).
    """

    phase: str = 'waiting'
    c_init: Optional[float] = None
    cd_steady: Optional[float] = None
    beta: Optional[float] = None
    v_i: Optional[float] = None
    v_terminal: Optional[float] = None
    delta_i: Optional[float] = None
    t_line_stretch: Optional[float] = None
    t_inflation_end: Optional[float] = None
    estimate_stamp: Optional[float] = None
    b0: Optional[float] = None
    b1: Optional[float] = None
    fill_time: Optional[float] = None
    checks: Dict[str, str] = field(default_factory=dict)
    c_init_std: Optional[float] = None
    beta_std: Optional[float] = None
    v_i_std: Optional[float] = None
    t_inflation_end_std: Optional[float] = None
    v_terminal_std: Optional[float] = None
