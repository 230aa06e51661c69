"""
Raw input messages -> estimator -> ROS output messages: the one code path of node and replay.

:class:`TelemetryPipeline` decodes each raw CDR input (``cdr.decode_stamped6``; a load cell's
tension is |force| with the sign of ``force.z``, so the small negative readings of an unloaded
cell stay negative), re-sequences the samples into stamp order (:class:`StampOrder`), feeds
``estimator.DropEstimator`` (which resets itself when the stamps jump backwards) and turns its
outputs into the ROS messages of the node's contract:

- ``/decel_drag/drag`` ``geometry_msgs/msg/WrenchStamped``: the model drag vector, N;
- ``/decel_drag/forecast`` ``std_msgs/msg/Float64MultiArray``: row-major N x 10, columns
  :data:`events.FORECAST_COLUMNS`;
- ``/decel_drag/trajectory`` ``nav_msgs/msg/Path``: the forecast as poses at their future stamps;
- ``/decel_drag/forecast_points`` ``trajectory_msgs/msg/JointTrajectory``: the forecast per
  quantity, each point's ``positions`` against its ``time_from_start`` after the forecast start;
- ``/decel_drag/forecast_samples`` ``sensor_msgs/msg/JointState``: a burst of one message per
  forecast point (at most :data:`MAX_FORECAST_SAMPLES`), stamped at the point's time, ``name``
  the quantities, for plotters that draw one value per message against ``header.stamp``;
- ``/decel_drag/opening`` ``std_msgs/msg/Float64MultiArray``: from line stretch to the end of
  inflation, every :data:`~decel_drag_ros.estimation.opening.OPENING_PERIOD` s of input time, the
  predicted opening (:data:`~decel_drag_ros.estimation.opening.OPENING_FIELDS`; :mod:`opening`);
- ``/diagnostics`` ``diagnostic_msgs/msg/DiagnosticArray``.

Drag, forecast, trajectory, forecast points and samples are encoded straight to CDR bytes
(:mod:`cdr`, fixed layouts and NumPy: no message object per trajectory point); diagnostics are
message objects. The node publishes either as it comes (rclpy publishes ``bytes`` as
serialized), the replay writes :func:`serialize` of the same value into MCAP, so both produce
byte-identical content. Nothing non-finite is ever converted: an output holding NaN or Inf
is dropped and counted in the inputs diagnostics.

Nothing physically absurd is published either: a drag output, or a forecast whose drag or
riser-load column, exceeds :meth:`TelemetryPipeline.output_bound` (the smaller of
:data:`OUTPUT_LOAD_FACTOR` times the largest total riser load measured so far, at least the
weight, and the drag at ``max_airspeed`` with a drag area of :data:`OUTPUT_AREA_FACTOR` times
the canopy area) is withheld, counted and named in the inputs diagnostics (ERROR).
"""
import heapq
import math
from collections import deque
from dataclasses import fields, replace
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, KeyValue
from diagnostic_msgs.msg import DiagnosticStatus as DiagnosticStatusMsg

from ..recording.cdr import (CdrError, decode_imu, decode_stamped6, encode_float64_array,
                             encode_joint_states, encode_joint_trajectory, encode_path,
                             encode_stamped6)
from ..estimation.estimator import DropEstimator
from ..events import (ERROR, ESTIMATE_FIELDS, FORECAST_COLUMNS, OK, WARN, AirspeedSample,
                      DiagnosticsOutput, DiagnosticStatus, DragOutput, EstimateOutput,
                      ForecastOutput, RiserLoadSample)
from ..contract import tension
from ..physics.model import terminal_speed
from ..estimation.opening import OPENING_FIELDS, OpeningOutput, OpeningWatch
from .parameters import REPORTING_ONLY, Settings

DRAG_TOPIC = '/decel_drag/drag'
FORECAST_TOPIC = '/decel_drag/forecast'
TRAJECTORY_TOPIC = '/decel_drag/trajectory'
FORECAST_POINTS_TOPIC = '/decel_drag/forecast_points'
FORECAST_SAMPLES_TOPIC = '/decel_drag/forecast_samples'
DIAGNOSTICS_TOPIC = '/diagnostics'
ESTIMATE_TOPIC = '/decel_drag/estimate'
OPENING_TOPIC = '/decel_drag/opening'
#: output topic -> message type, as the node publishes and the replay records them
OUTPUT_TYPES = {
    DRAG_TOPIC: 'geometry_msgs/msg/WrenchStamped',
    FORECAST_TOPIC: 'std_msgs/msg/Float64MultiArray',
    TRAJECTORY_TOPIC: 'nav_msgs/msg/Path',
    FORECAST_POINTS_TOPIC: 'trajectory_msgs/msg/JointTrajectory',
    FORECAST_SAMPLES_TOPIC: 'sensor_msgs/msg/JointState',
    DIAGNOSTICS_TOPIC: 'diagnostic_msgs/msg/DiagnosticArray',
    ESTIMATE_TOPIC: 'std_msgs/msg/Float64MultiArray',
    OPENING_TOPIC: 'std_msgs/msg/Float64MultiArray',
}
#: a drag output is made once the riser loads have reached its airspeed sample's stamp within
#: this many s (extrapolated over the rest; a total of the staggered 500 Hz cells is complete
#: 2-4 ms after its mean stamp, so the drag waits for no load sample in a steady stream)
NOWCAST_SLACK = 0.005
#: most airspeed samples waiting for their drag output (bounded whatever the loads do)
MAX_NOWCASTS = 1000
#: an airspeed sample whose stamp is one of this many latest airspeed stamps is a repeat (a
#: duplicated message): it gets no second drag output
RECENT_AIRSPEED_STAMPS = 16
#: name of the diagnostics status the pipeline adds its per-topic counts and problems to
INPUTS_STATUS = 'decel_drag: inputs'
#: an output above this many times the largest total riser load measured so far (or the
#: weight, if larger) is withheld: a decelerating canopy's drag stays within about 1.4 times
#: its opening-shock load in every bundled drop
OUTPUT_LOAD_FACTOR = 3.0
#: ... and above the drag at ``max_airspeed`` with this many times the canopy area as drag area
OUTPUT_AREA_FACTOR = 10.0
#: keys of the inputs status for the outputs withheld above the physical bound
BOUND_KEY, BOUND_COUNT_KEY = 'output bound', 'outputs above the physical bound withheld'
_FORECAST_LABEL = ','.join(FORECAST_COLUMNS)
#: ``joint_names`` of ``/decel_drag/forecast_points``: the forecast columns after the time
FORECAST_QUANTITIES = FORECAST_COLUMNS[1:]
#: messages made of one forecast besides its samples: forecast, trajectory and forecast points
_FORECAST_MESSAGES = 3
#: most ``/decel_drag/forecast_samples`` messages per forecast: a longer forecast is thinned to
#: every k-th point and its last one (the bundled drops' forecasts have at most 107 points; the
#: default horizon and spacing allow 1501, which would be 30,000 messages/s at 20 forecasts/s)
MAX_FORECAST_SAMPLES = 200
_ESTIMATE_LABEL = ','.join(ESTIMATE_FIELDS)
_OPENING_LABEL = ','.join(OPENING_FIELDS)

Message = object
Outgoing = List[Tuple[str, Message]]


def time_message(stamp: float) -> Time:
    """``builtin_interfaces/Time`` of a stamp in s (rounded to the nanosecond)."""
    sec, nanosec = divmod(_ns(stamp), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def _ns(stamp: float) -> int:
    """Integer ns of a stamp in s (rounded to the nanosecond)."""
    return int(round(stamp * 1e9))


def drag_message(output: DragOutput) -> bytes:
    """
    ``/decel_drag/drag`` (``WrenchStamped`` CDR).

    The model drag vector (N) at the airspeed sample's stamp.
    """
    return encode_stamped6(_ns(output.stamp), output.frame_id,
                           (float(output.fx), float(output.fy), float(output.fz), 0.0, 0.0, 0.0))


def forecast_message(output: ForecastOutput) -> bytes:
    """
    ``/decel_drag/forecast`` (``Float64MultiArray`` CDR).

    Row-major N x C points (C = len(FORECAST_COLUMNS)), ``layout.dim`` = [points (N, stride
    C N), columns (C, stride C)], ``data_offset`` 0.
    """
    n, c = output.points.shape[0], len(FORECAST_COLUMNS)
    return encode_float64_array((('points', n, c * n), (_FORECAST_LABEL, c, c)), output.points)


def estimate_message(output: EstimateOutput) -> bytes:
    """
    ``/decel_drag/estimate`` (``Float64MultiArray`` CDR).

    One value per estimate field, ``layout.dim`` = [(the
    :data:`~decel_drag_ros.events.ESTIMATE_FIELDS` comma-separated, N, N)], SI units (stamps in s
    on the inputs' clock).
    """
    n = len(output.values)
    return encode_float64_array(((_ESTIMATE_LABEL, n, n),), output.values)


def trajectory_message(output: ForecastOutput) -> bytes:
    """
    ``/decel_drag/trajectory`` (``nav_msgs/Path`` CDR).

    The forecast as poses stamped at their future times.

    Frame of the airspeed input, origin at the payload at the forecast start: x, y = downrange
    times the horizontal heading, z = altitude (m). Each orientation turns the x axis onto the
    flight direction (heading yaw, then pitched down by pi/2 - theta, theta from the vertical).
    """
    points = output.points
    hx, hy = output.heading
    yaw = math.atan2(hy, hx)
    pitch = 0.5 * math.pi - points[:, 4]
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    cp, sp = np.cos(0.5 * pitch), np.sin(0.5 * pitch)
    poses = np.column_stack((output.downrange * hx, output.downrange * hy, points[:, 5],
                             -sy * sp, cy * sp, sy * cp, cy * cp))
    stamps = np.rint(points[:, 0] * 1e9).astype(np.int64)
    return encode_path(_ns(output.stamp), output.frame_id, stamps, poses)


def forecast_points_message(output: ForecastOutput) -> bytes:
    """
    ``/decel_drag/forecast_points`` (``trajectory_msgs/JointTrajectory`` CDR).

    The forecast per quantity, plottable against forecast time.

    ``header.stamp`` is the forecast start (the first point's time), ``joint_names`` are
    :data:`FORECAST_QUANTITIES` and each point's ``positions`` the row's values in that order
    (SI units as in ``/decel_drag/forecast``); ``time_from_start`` is the point's time after
    the forecast start (rounded to the nanosecond); velocities, accelerations and effort are
    empty.
    """
    points = output.points
    start = _ns(output.stamp)
    times = np.rint(points[:, 0] * 1e9).astype(np.int64) - start
    return encode_joint_trajectory(start, output.frame_id, FORECAST_QUANTITIES, times,
                                   points[:, 1:])


def forecast_sample_rows(n: int) -> np.ndarray:
    """
    Return the indices of the forecast rows published as samples.

    All ``n`` rows, or, above :data:`MAX_FORECAST_SAMPLES`, every k-th row (k = ceil(n / (MAX -
    1))) and the last one.
    """
    if n <= MAX_FORECAST_SAMPLES:
        return np.arange(n)
    step = -(-n // (MAX_FORECAST_SAMPLES - 1))
    return np.append(np.arange(0, n - 1, step), n - 1)


def _forecast_messages(n: int) -> int:
    """Messages made of one forecast of ``n`` rows, its samples included."""
    samples = n if n <= MAX_FORECAST_SAMPLES else len(forecast_sample_rows(n))
    return _FORECAST_MESSAGES + samples


def forecast_samples_messages(output: ForecastOutput) -> List[bytes]:
    """
    ``/decel_drag/forecast_samples`` (``sensor_msgs/JointState`` CDR).

    One message per forecast row of :func:`forecast_sample_rows`, in time order.

    ``header.stamp`` is the row's time on the inputs' clock (the ``t`` column, rounded to the
    nanosecond), ``header.frame_id`` the airspeed input's frame, ``name`` the
    :data:`FORECAST_QUANTITIES` and ``position`` the row's values in that order (SI units as
    in ``/decel_drag/forecast``); ``velocity`` and ``effort`` are empty. A plotter that puts
    one value per message at its ``header.stamp`` draws each quantity against forecast time,
    on the same axis as the measured inputs.
    """
    points = output.points
    rows = points[forecast_sample_rows(len(points))]
    stamps = np.rint(rows[:, 0] * 1e9).astype(np.int64)
    return encode_joint_states(stamps, output.frame_id, FORECAST_QUANTITIES, rows[:, 1:])


def diagnostics_message(output: DiagnosticsOutput) -> DiagnosticArray:
    """``/diagnostics``: one ``DiagnosticStatus`` per status, values as key/value strings."""
    msg = DiagnosticArray()
    msg.header.stamp = time_message(output.stamp)
    statuses = []
    for status in output.statuses:
        item = DiagnosticStatusMsg(name=status.name, message=status.message,
                                   hardware_id=status.hardware_id or 'decel_drag')
        item.level = bytes([int(status.level)])
        item.values = [KeyValue(key=str(k), value=str(v)) for k, v in status.values.items()]
        statuses.append(item)
    msg.status = statuses
    return msg


def opening_message(output: OpeningOutput) -> bytes:
    """
    ``/decel_drag/opening`` (``Float64MultiArray`` CDR).

    ``layout.dim`` = [(the :data:`~decel_drag_ros.estimation.opening.OPENING_FIELDS`
    comma-separated, 4, 4)], one value each: peak total riser load (N), its time (s), its 1 sigma
    (N), end of inflation (s).
    """
    return encode_float64_array(((_OPENING_LABEL, 4, 4),), output.values)


def serialize(msg: Message) -> bytes:
    """CDR bytes of an output message, exactly as rclpy publishes it (bytes pass through)."""
    if isinstance(msg, bytes):
        return msg
    from rclpy.serialization import serialize_message
    return serialize_message(msg)


def _finite_output(output) -> bool:
    if isinstance(output, DragOutput):
        return math.isfinite(output.fx) and math.isfinite(output.fy) and math.isfinite(output.fz) \
            and math.isfinite(output.stamp)
    if type(output) is EstimateOutput or type(output) is OpeningOutput:
        return all(math.isfinite(value) for value in output.values)
    if isinstance(output, ForecastOutput):   # (a band is finite or not used: see events)
        points = output.base_points
        return (points.ndim == 2 and points.shape[1] == len(FORECAST_COLUMNS)
                and len(points) > 0 and bool(np.isfinite(points).all())
                and bool(np.isfinite(output.downrange).all()))
    return True


class StampOrder:
    """
    Re-sequences input samples into stamp order before the estimator (a watermark merge).

    DDS keeps each topic in order, but an executor serving several subscriptions does not keep
    the order between topics: with a backlog it takes one message per topic per round, so the
    50 Hz airspeed runs ahead of the 500 Hz cells by up to the backlog. A sample is released once
    every input topic has reached its stamp; ties are broken by topic name. Since each topic
    arrives in order, the release order is exactly the stamp order, so the node and the replay
    feed the estimator the same sequence and the live estimate equals the replay's. A topic
    holds nothing back once the other inputs kept arriving for ``hold`` s without it (a silent
    or dead sensor; arrival time is wall time live, log time in a replay), or once its stamps
    lag the newest by more than ``max_lag`` s (a sensor on another clock). That time is
    counted on an *input clock* that advances with the arrivals, each gap between two
    arrivals counting at most :attr:`MAX_GAP_SHARE` of ``hold``: a pause of every input at
    once (the node or the sender stalled, then a burst of the backlog in any topic order)
    never makes a topic silent. Cost: a sample waits for the other
    topics' next samples: a cell sample <= one airspeed period, an airspeed sample <= one cell
    period, 2 ms at 500 Hz, unless the topics have ``delays``.

    The order is that of the *keys*: a sample's stamp plus its topic's delay. The node merges
    the airspeed (50 Hz) ``airspeed_merge_delay`` behind its stamps: the 500 Hz loads then
    never wait for the next airspeed sample (they go on as soon as every cell has reached
    them), and the estimator uses each airspeed sample that much later, for the slow
    anchoring of the fused speed, at its own stamp (:class:`fusion.SpeedFusion`). The keys
    are still a total order fixed by the stamps alone, so the release order does not depend
    on the arrival interleaving: live and replay feed the estimator the same sequence.

    Parameters
    ----------
    hold : float
        s of arrival time; 0 releases everything on arrival (no ordering).
    jump : float
        A topic's stamp this far behind its previous one is a time jump (a looped replay): all
        pending samples are released first and the order starts over (the estimator resets
        itself); the other topics then join the new epoch as they jump too, and their samples
        still from the old one (stragglers, stamps more than ``jump`` ahead of the new epoch)
        go straight on, ahead of the new epoch's held samples, as in the recording.
    max_lag : float
        s of input time (see above).
    delays : dict, optional
        Topic -> delay of its keys, s (>= 0; topics not named: 0).

    """

    #: bound on the samples held (memory stays bounded whatever the stamps)
    MAX_PENDING = 10000
    #: share of ``hold`` one gap between two arrivals (of any topics) counts at most on the
    #: input clock: below 1, so that one pause of all inputs never silences a topic
    MAX_GAP_SHARE = 0.5

    def __init__(self, hold: float, jump: float, max_lag: float = 2.0,
                 delays: Optional[Dict[str, float]] = None):
        self.hold, self.jump, self.max_lag = hold, jump, max_lag
        self._delays = {topic: delay for topic, delay in (delays or {}).items() if delay}
        self._heap: list = []
        self._latest: Dict[str, float] = {}
        self._arrived: Dict[str, float] = {}
        self._waiting: set = set()
        self._previous: Dict[str, float] = {}   # each topic's last stamp, across epochs
        self._epoch: Optional[set] = None       # topics that jumped into the current epoch
        self._start = None
        self._newest = -math.inf
        self._seq = 0
        self._clock = 0.0              # the input clock (see the class docstring), s
        self._last_arrival = math.inf  # the previous push's arrival, s (none yet: inf)
        self._gap_cap = self.MAX_GAP_SHARE * hold   # most one gap adds to the input clock, s
        self._released = -math.inf     # the newest key released, s
        #: topic -> [samples that came after a newer key had been released (out of order for
        #: the estimator), of which since :meth:`take_late`, their largest lateness (s)]
        self.late: Dict[str, list] = {}

    def expect(self, topic: str) -> None:
        """At the start, hold samples back until ``topic`` too is heard from (for <= ``hold``)."""
        if topic not in self._latest:
            self._waiting.add(topic)

    def push(self, sample, arrival: float) -> list:
        """
        Add one sample that arrived at ``arrival`` (s).

        Returns the samples now due, in order.
        """
        stamp = sample.stamp
        if not 0.0 < stamp < math.inf or self.hold <= 0.0:
            return [sample]   # (invalid stamps go straight on: the estimator rejects them)
        topic = sample.topic
        if self._delays:
            stamp += self._delays.get(topic, 0.0)   # the key (see the class docstring)
        latest = self._latest
        released = []
        previous = self._previous.get(topic, -math.inf)
        self._previous[topic] = stamp
        if stamp < previous - self.jump:
            if self._epoch is None or topic in self._epoch:   # a new time jump
                released = self.flush()
                self._epoch = set()
                self._released = -math.inf
            self._epoch.add(topic)
        elif self._epoch is not None and topic not in self._epoch \
                and -math.inf < self._newest < stamp - self.jump:
            return [sample]   # a straggler of the previous epoch
        if stamp < self._released:
            self._count_late(topic, self._released - stamp)
        if stamp > latest.get(topic, -math.inf):
            latest[topic] = stamp
        gap = arrival - self._last_arrival
        self._last_arrival = arrival
        if gap > 0.0:
            self._clock += gap if gap < self._gap_cap else self._gap_cap
        clock = self._clock
        self._arrived[topic] = clock
        if stamp > self._newest:
            self._newest = stamp
        if self._start is None:
            self._start = clock
        heap = self._heap
        self._seq += 1
        heapq.heappush(heap, (stamp, topic, self._seq, sample))
        if self._waiting:
            self._waiting.discard(topic)
            if self._waiting and clock - self._start < self.hold:
                return released   # the first samples of every expected topic are not all in
            self._waiting.clear()
        watermark = self._newest
        quiet, behind = clock - self.hold, self._newest - self.max_lag
        arrived = self._arrived
        for name, last in latest.items():
            if last < watermark and last >= behind and arrived[name] >= quiet:
                watermark = last
        if heap and (heap[0][0] <= watermark or len(heap) > self.MAX_PENDING):
            pop, limit = heapq.heappop, self.MAX_PENDING
            while heap and (heap[0][0] <= watermark or len(heap) > limit):
                item = pop(heap)
                released.append(item[3])
            if item[0] > self._released:   # (popped in key order: the last is the newest)
                self._released = item[0]
        return released

    def _count_late(self, topic: str, lateness: float) -> None:
        entry = self.late.setdefault(topic, [0, 0, 0.0])
        entry[0] += 1
        entry[1] += 1
        entry[2] = max(entry[2], lateness)

    def take_late(self) -> Dict[str, Tuple[int, float]]:
        """
        Return the late samples since the last call, per topic; counting starts over.

        Topic -> (samples that arrived too late for the order, largest lateness in s).
        """
        late = {}
        for topic, entry in self.late.items():
            if entry[1]:
                late[topic] = (entry[1], entry[2])
                entry[1], entry[2] = 0, 0.0
        return late

    def flush(self) -> list:
        """Release every pending sample (end of input, or a time jump); start the order over."""
        items = sorted(self._heap)
        released = [item[3] for item in items]
        if items and items[-1][0] > self._released:
            self._released = items[-1][0]
        self._heap.clear()
        self._waiting |= set(self._latest)
        self._latest.clear()
        self._start = None
        self._newest = -math.inf
        return released


class FieldInputs:
    """
    Riser load and airspeed from field telemetry: a payload IMU and a GNSS velocity.

    Riser load = payload body mass (``payload_body_mass``, else ``payload_mass``) x
    |specific force| less the payload's own drag, 1/2 rho (payload_drag_area) V^2 at the
    latest speed (the IMU measures what the risers and the air exert on the payload body,
    gravity excluded). A sample with a component at
    ``imu_range`` is saturated: rejected and counted. Airspeed = GNSS ground velocity (ENU)
    less the wind, stamped ``gnss_latency`` earlier. Without a given ``wind_velocity`` the
    wind is zero until the steady descent (after the inflation, the GNSS vertical speed within
    :attr:`STEADY_BAND` of V_T: the air velocity is then vertical and the canopy drifts with
    the air), where it is the horizontal ground velocity averaged over the steady samples, the
    latest :attr:`WIND_TIME` s of input time once there are that many.

    Parameters
    ----------
    settings : parameters.Settings
        ``load_source`` / ``speed_source`` say which inputs are field ones.

    Attributes
    ----------
    imu_topic : str or None
        The IMU topic (None: riser loads from cells).
    gnss : bool
        The speed topic is a GNSS velocity.
    saturated : list
        [samples rejected as saturated, of which since the last diagnostics].
    wind : tuple of 3 float
        Wind in use, east, north, up, m/s.

    """

    #: averaging time of the wind estimate in terminal descent, s of input time
    WIND_TIME = 5.0
    #: steady descent: the GNSS vertical speed within this fraction of V_T
    STEADY_BAND = 0.03

    def __init__(self, settings: Settings):
        drop = settings.drop
        self.imu_topic = settings.riser_load_topics[0] if settings.load_source == 'imu' else None
        self.gnss = settings.speed_source == 'gnss'
        self.saturated = [0, 0]
        self._mass = settings.payload_body_mass if settings.payload_body_mass is not None \
            else drop.payload_mass
        self._half_rho_area = 0.5 * drop.air_density * settings.payload_drag_area
        self._range = settings.imu_range if settings.imu_range is not None else math.inf
        self._latency = settings.gnss_latency
        self.wind_given = settings.wind_velocity is not None
        self.wind = tuple(settings.wind_velocity) if self.wind_given else (0.0, 0.0, 0.0)
        self._speed = 0.0
        self._last_gnss = None
        self._v_terminal = terminal_speed(drop.payload_mass, drop.air_density, drop.canopy_area,
                                          drop.cd_steady)
        self._steady_time = 0.0

    def riser_load(self, ax: float, ay: float, az: float) -> Optional[float]:
        """Riser load (N) of one IMU sample (specific force, m/s^2), or None if saturated."""
        limit = self._range
        if not (abs(ax) < limit and abs(ay) < limit and abs(az) < limit):
            if ax == ax and ay == ay and az == az:   # (a NaN goes on, the estimator rejects it)
                self.saturated[0] += 1
                self.saturated[1] += 1
                return None
        return self._mass * math.sqrt(ax * ax + ay * ay + az * az) \
            - self._half_rho_area * self._speed * self._speed

    def airspeed(self, stamp: float, ve: float, vn: float, vu: float, phase: str):
        """
        Return (stamp, vx, vy, vz) of the airspeed from one GNSS ground velocity (ENU, m/s).

        The velocity is at ``stamp`` s; ``phase`` is the estimator's (the wind is learned after
        the inflation).
        """
        last, self._last_gnss = self._last_gnss, stamp
        steady = phase in ('deceleration', 'terminal') and \
            abs(vu + self._v_terminal) <= self.STEADY_BAND * self._v_terminal
        if not self.wind_given and steady and last is not None and stamp > last:
            dt = stamp - last
            self._steady_time += dt
            weight = dt / min(self._steady_time, self.WIND_TIME)
            we, wn, _ = self.wind
            self.wind = (we + weight * (ve - we), wn + weight * (vn - wn), 0.0)
        we, wn, wu = self.wind
        return stamp - self._latency, ve - we, vn - wn, vu - wu

    def note_speed(self, vx: float, vy: float, vz: float) -> None:
        """Keep the latest airspeed (m/s) for the payload's drag."""
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        if speed == speed and speed < math.inf:
            self._speed = speed

    def report(self, values: Dict[str, str], problems: Dict[str, Tuple[int, str]]) -> None:
        """
        Add the saturated-sample count and the wind to an inputs status's ``values``.

        A WARN to ``problems`` for samples saturated since the last call.
        """
        if self.imu_topic is not None:
            values[f'{self.imu_topic} saturated'] = str(self.saturated[0])
            if self.saturated[1] and self.imu_topic not in problems:
                problems[self.imu_topic] = (WARN, f'{self.saturated[1]} sample(s) saturated '
                                            f'(a component at imu_range): rejected')
            self.saturated[1] = 0
        if self.gnss:
            values['wind (east, north, up)'] = '{:.2f}, {:.2f}, {:.2f} m/s ({})'.format(
                *self.wind, 'given' if self.wind_given else
                f'from the terminal drift, {self._steady_time:.1f} s')


class TelemetryPipeline:
    """
    Raw input messages in, ROS output messages out; owns the estimator.

    Every sample goes through :class:`StampOrder` (the airspeed ``airspeed_merge_delay``
    behind its stamps) into ``DropEstimator.push``. The drag output of an airspeed sample is
    made apart from that order, by ``DropEstimator.nowcast``, as soon as the riser loads have
    reached its stamp within :data:`NOWCAST_SLACK` (in a steady stream, on its arrival), so it
    waits neither for the merge nor behind the estimator's periodic work; the events of one
    call are converted drag outputs first (forecasts are integrated when converted).

    Parameters
    ----------
    settings : parameters.Settings
        Drop, estimator configuration and input topics.
    observer : callable, optional
        Passed to :class:`estimator.DropEstimator`
        (``observer(stamp, total_riser_load, fused_speed)``).
    build_messages : bool, optional
        False: return the core output events in place of the ROS messages they would become
        (same topics, same count), for a replay that records nothing.

    Attributes
    ----------
    counts : dict
        Input topic -> messages received (decodable or not).
    messages_out : int
        Output messages produced.

    """

    def __init__(self, settings: Settings, observer: Optional[Callable] = None,
                 build_messages: bool = True):
        self._observer = observer
        self.build_messages = build_messages
        #: ``sink(topic, message)``, when set, gets each output message as soon as it is made
        #: (the node publishes from it) and the methods return empty lists
        self.sink: Optional[Callable] = None
        #: ``samples_wanted()``: False skips building the forecast's per-point burst (the node
        #: asks whether ``/decel_drag/forecast_samples`` has a subscriber; a recording always
        #: gets it)
        self.samples_wanted: Callable[[], bool] = lambda: True
        self.counts: Dict[str, int] = {}
        self.messages_out = 0
        self._kinds: Dict[str, Optional[str]] = {}
        self._problems: Dict[str, Tuple[int, str]] = {}
        self._dropped = 0
        #: stamp of the last decoded input message, s (None before any)
        self.last_stamp: Optional[float] = None
        #: arrival time of the last decoded input message (``handle``'s ``arrival``), s
        self.last_arrival: Optional[float] = None
        self.last_diagnostics: Optional[DiagnosticsOutput] = None
        #: topic -> [undecodable messages, of which since the last diagnostics, last reason]
        self._undecodable: Dict[str, list] = {}
        #: largest finite total riser load measured so far, N (the estimator's riser sums)
        self.peak_riser_load = 0.0
        #: outputs withheld above the physical bound: [total, since the last diagnostics,
        #: largest value withheld since then (N), what it was, the bound then]
        self._absurd = [0, 0, 0.0, '', '']
        self.configure(settings)

    # -- configuration -------------------------------------------------------------------
    def configure(self, settings: Settings) -> None:
        """
        (Re)build the estimator for ``settings``; input counts and problems are kept.

        Raises
        ------
        ValueError
            From the estimator; the pipeline is then unchanged.

        """
        cells = tuple(topic.rsplit('/', 1)[-1] for topic in settings.riser_load_topics)
        config = settings.config
        if cells:
            config = replace(config, riser_cells=cells)
        self.estimator = DropEstimator(settings.drop, config, observer=self._observe)
        self.settings = settings
        drop = settings.drop
        self._physical_bound = 0.5 * drop.air_density * OUTPUT_AREA_FACTOR * drop.canopy_area \
            * config.max_airspeed ** 2
        self._order = StampOrder(hold=settings.input_order_window, jump=config.time_jump_threshold,
                                 delays={settings.airspeed_topic: settings.airspeed_merge_delay})
        self.estimator.nowcast_on_push = False   # handle() nowcasts (see above)
        self._nowcasts: deque = deque()          # airspeed samples not yet nowcast
        self._load_arrival = -math.inf           # arrival of the last riser-load message
        self._resets = 0                         # estimator resets seen by _due_nowcasts
        self._estimate_key: tuple = ()           # the estimate last made an output
        self._estimate_version = -1              # the estimator's estimate_version seen
        self._airspeed_stamps: Dict[float, None] = {}   # the latest airspeed stamps, in order
        #: the opening prediction and the limit-load alarm (:class:`opening.OpeningWatch`)
        self.opening = OpeningWatch(drop, lambda: self.estimator.estimate,
                                    limit=settings.riser_limit_load,
                                    max_load=self._physical_bound)
        self._order.expect(settings.airspeed_topic)
        self._kinds = {settings.airspeed_topic: None}
        self.counts.setdefault(settings.airspeed_topic, 0)
        for topic in settings.riser_load_topics:
            self.add_riser_topic(topic)
        self._field = FieldInputs(settings) \
            if settings.load_source == 'imu' or settings.speed_source == 'gnss' else None

    def retune(self, settings: Settings) -> None:
        """
        Apply ``settings`` that differ only in reporting parameters to the running estimator.

        The reporting parameters are ``parameters.REPORTING_ONLY``. The estimate, state and
        input order are kept; each new value is used from the estimator's next use of it (a
        period already scheduled ends first).

        Raises
        ------
        ValueError
            When ``settings`` change more than the reporting parameters; nothing changes.

        """
        current = self.settings
        # forecast_rate is the config's forecast_period; riser_cells follow riser_load_topics
        kept = [f.name for f in fields(Settings) if f.name not in REPORTING_ONLY | {'config'}]
        knobs = [f.name for f in fields(type(settings.config))
                 if f.name not in REPORTING_ONLY | {'forecast_period', 'riser_cells'}]
        changed = [name for name in kept if getattr(current, name) != getattr(settings, name)]
        changed += [name for name in knobs
                    if getattr(current.config, name) != getattr(settings.config, name)]
        if changed:
            raise ValueError(f'not a reporting parameter: {", ".join(changed)}')
        estimator = self.estimator
        # the estimator reads these knobs from its config at each use; its input monitor
        # holds its own copies of the two it judges staleness and faults by
        estimator.config = replace(settings.config, riser_cells=estimator.config.riser_cells)
        estimator.monitor.stale_timeout = settings.config.stale_timeout
        estimator.monitor.hold = settings.config.fault_hold
        self.opening.limit = settings.riser_limit_load
        self.settings = settings

    def rearm(self, reason: str) -> Outgoing:
        """
        Re-arm the estimator for the next drop on demand.

        (``DropEstimator.rearm``; the drop's summary is kept); returns the diagnostics saying so,
        stamped with the latest input time (none before any input).
        """
        self.estimator.rearm(reason)
        latest = self.estimator.monitor.latest_stamp()
        if latest is None or not math.isfinite(latest):
            return []
        return self.diagnostics(latest)

    def _observe(self, stamp, total_riser_load, fused_speed) -> None:
        """Observe each riser sum for the estimator: track the peak load, then the caller's."""
        if total_riser_load > self.peak_riser_load and total_riser_load < math.inf:
            self.peak_riser_load = total_riser_load
        self.opening.observe(stamp, total_riser_load, fused_speed)
        if self._observer is not None:
            self._observer(stamp, total_riser_load, fused_speed)

    def output_bound(self) -> Tuple[float, str]:
        """
        (bound, what it is): the largest drag or riser load that may be published, N.

        The smaller of :data:`OUTPUT_LOAD_FACTOR` x max(largest total riser load measured so
        far, weight) and the drag at ``max_airspeed`` with :data:`OUTPUT_AREA_FACTOR` x the
        canopy area as drag area (1/2 rho 10 S v_max^2).
        """
        weight = self.settings.drop.weight
        peak = max(self.peak_riser_load, weight)
        measured = OUTPUT_LOAD_FACTOR * peak
        if measured <= self._physical_bound:
            what = 'weight' if peak == weight else 'largest measured riser load'
            return measured, f'{OUTPUT_LOAD_FACTOR:g} x the {what} {peak:.4g} N'
        return self._physical_bound, (f'drag at max_airspeed '
                                      f'{self.settings.config.max_airspeed:g} m/s '
                                      f'with {OUTPUT_AREA_FACTOR:g} x the canopy area')

    def _above_bound(self, output) -> bool:
        """Whether ``output`` (finite) exceeds :meth:`output_bound`; counts it if so."""
        if type(output) is DragOutput:
            value = output.fx * output.fx + output.fy * output.fy + output.fz * output.fz
            bound = OUTPUT_LOAD_FACTOR * max(self.peak_riser_load, self.settings.drop.weight)
            if value <= min(bound, self._physical_bound) ** 2:
                return False
            value, what = math.sqrt(value), 'drag'
        elif isinstance(output, ForecastOutput):
            loads = np.abs(output.base_points[:, 2:4])
            value = float(loads.max())
            if value <= self.output_bound()[0]:
                return False
            what = 'forecast drag' if float(loads[:, 1].max()) >= value else 'forecast riser load'
        else:
            return False
        absurd = self._absurd
        absurd[0] += 1
        absurd[1] += 1
        if value > absurd[2]:
            bound, basis = self.output_bound()
            absurd[2:] = value, what, f'{bound:.4g} N ({basis})'
        return True

    def add_riser_topic(self, topic: str) -> None:
        """Accept ``topic`` as a load cell named by its last component."""
        self._kinds[topic] = topic.rsplit('/', 1)[-1]
        self._order.expect(topic)
        self.counts.setdefault(topic, 0)

    def flag(self, topic: str, level: int, reason: str) -> None:
        """Report a problem with ``topic`` in the inputs diagnostics until :meth:`clear_flag`."""
        self._problems[topic] = (level, reason)

    @property
    def problems(self) -> Dict[str, Tuple[int, str]]:
        """Return the flagged problems: topic -> (level, reason)."""
        return dict(self._problems)

    @property
    def undecodable(self) -> Dict[str, Tuple[int, str]]:
        """Topics with undecodable messages: topic -> (count, the last one's reason)."""
        return {topic: (entry[0], entry[2]) for topic, entry in self._undecodable.items()}

    def clear_flag(self, topic: str) -> None:
        """Forget the problem reported for ``topic``."""
        self._problems.pop(topic, None)

    # -- data ----------------------------------------------------------------------------
    def handle(self, topic: str, raw, arrival: Optional[float] = None) -> Outgoing:
        """
        Feed one raw CDR input message; returns the output messages it produced.

        ``arrival`` is when it arrived, s (monotonic wall time live, log time in a replay;
        default: its stamp), for :class:`StampOrder`.

        Samples reach the estimator in stamp order (:class:`StampOrder`), so an output may
        come from an earlier message. Never raises: an undecodable message is counted, and the
        next diagnostics report it as an ERROR (OK again once only good messages come). An
        airspeed message repeating one of the :data:`RECENT_AIRSPEED_STAMPS` latest airspeed
        stamps (a duplicated message) makes no drag output.
        """
        self.counts[topic] = self.counts.get(topic, 0) + 1
        field = self._field
        try:
            if field is not None and topic == field.imu_topic:
                stamp, frame_id, x, y, z = decode_imu(raw)
            else:
                stamp, frame_id, x, y, z, _, _, _ = decode_stamped6(raw)
        except CdrError as exc:
            entry = self._undecodable.setdefault(topic, [0, 0, ''])
            entry[0] += 1
            entry[1] += 1
            entry[2] = str(exc)
            return []
        cell = self._kinds.get(topic, False)
        duplicate = False
        if cell is None:
            if field is not None:
                if field.gnss:
                    stamp, x, y, z = field.airspeed(stamp, x, y, z,
                                                    self.estimator.estimate.phase)
                field.note_speed(x, y, z)
            sample = AirspeedSample(topic, stamp, x, y, z, frame_id)
            self.opening.note_airspeed(x, y, z)
            recent = self._airspeed_stamps
            duplicate = stamp in recent
            if not duplicate:
                if len(recent) >= RECENT_AIRSPEED_STAMPS:
                    recent.pop(next(iter(recent)))
                recent[stamp] = None
        elif cell is False:
            return []
        elif field is not None and topic == field.imu_topic:
            load = field.riser_load(x, y, z)
            if load is None:
                return []
            sample = RiserLoadSample(topic, stamp, cell, load)
        else:
            sample = RiserLoadSample(topic, stamp, cell, tension(x, y, z))
        self.last_stamp = stamp
        arrival = stamp if arrival is None else arrival
        self.last_arrival = arrival
        events = self._feed(self._order.push(sample, arrival))
        if cell is None:
            if not duplicate:   # (the estimator rejects the repeat as a duplicate stamp)
                self._nowcasts.append(sample)
        else:
            self._load_arrival = arrival
        if self._nowcasts:
            events += self._due_nowcasts(arrival)
        return self._convert(events) if events else []

    def _due_nowcasts(self, arrival: float, every: bool = False) -> list:
        """
        Return the drag outputs of the waiting airspeed samples the loads have now reached.

        Reached within :data:`NOWCAST_SLACK`; every waiting one when ``every``, when no load
        arrived for ``input_order_window`` (silent loads), or when the estimator has reset (a
        looped replay: the samples waiting are from the previous lap).
        """
        reached = self.estimator.loads_time + NOWCAST_SLACK
        resets = self.estimator.resets
        every = every or arrival - self._load_arrival >= self.settings.input_order_window \
            or resets != self._resets
        self._resets = resets
        pending = self._nowcasts
        nowcast = self.estimator.nowcast
        outputs = []
        while pending:
            sample = pending[0]
            if not (every or sample.stamp <= reached or len(pending) > MAX_NOWCASTS):
                break
            pending.popleft()
            outputs += nowcast(sample)
        return outputs

    def flush(self) -> Outgoing:
        """
        Feed the estimator every sample still held for ordering; make the waiting drag outputs.

        For input that ended or paused.
        """
        events = self._feed(self._order.flush()) + self._due_nowcasts(math.inf, every=True)
        return self._convert(events)

    def _feed(self, samples) -> list:
        """
        Return the estimator's output events for ``samples``.

        (in order), and an :class:`~decel_drag_ros.events.EstimateOutput` when they changed the
        estimate.
        """
        push = self.estimator.push
        events = []
        for sample in samples:
            events += push(sample)
        if self.estimator.estimate_version != self._estimate_version:
            self._estimate_version = self.estimator.estimate_version
            estimate = self.estimator.estimate
            stamp = estimate.estimate_stamp
            # (a new estimate is published, or refined, only with these four changing)
            key = (stamp, estimate.c_init, estimate.beta, estimate.v_i)
            if stamp is not None and key != self._estimate_key:
                self._estimate_key = key
                events.append(EstimateOutput(self.estimator.loads_time, tuple(
                    math.nan if value is None else float(value)
                    for value in (getattr(estimate, name) for name in ESTIMATE_FIELDS))))
        openings, changed = self.opening.take()
        if openings:
            events += openings
            if changed:   # (the alarm's level changed: say so now, not at the next period)
                events.append(self.estimator.diagnostics(openings[-1].stamp))
        return events

    def counts_total(self) -> int:
        """Input messages received so far, all topics."""
        return sum(self.counts.values())

    def diagnostics(self, stamp: float) -> Outgoing:
        """Return the ``/diagnostics`` message for ``stamp`` s, outside the estimator's period."""
        return self._convert([self.estimator.diagnostics(stamp)])

    def _convert(self, outputs) -> Outgoing:
        messages = []
        emit = self.sink or (lambda topic, msg: messages.append((topic, msg)))
        build = self.build_messages
        # the drag outputs first: the forecasts made by the same samples are integrated only
        # when read (ForecastOutput), so they do not delay the drag
        drags = [output for output in outputs if type(output) is DragOutput]
        if drags and len(drags) < len(outputs):
            outputs = drags + [output for output in outputs if type(output) is not DragOutput]
        for output in outputs:
            if not _finite_output(output):
                self._dropped += 1
                continue
            if self._above_bound(output):
                continue
            samples = isinstance(output, ForecastOutput) and self.samples_wanted()
            self.messages_out += (_forecast_messages(len(output.base_points)) if samples else
                                  _FORECAST_MESSAGES) if isinstance(output, ForecastOutput) else 1
            if isinstance(output, DragOutput):
                emit(DRAG_TOPIC, drag_message(output) if build else output)
            elif isinstance(output, ForecastOutput):
                emit(FORECAST_TOPIC, forecast_message(output) if build else output)
                emit(TRAJECTORY_TOPIC, trajectory_message(output) if build else output)
                emit(FORECAST_POINTS_TOPIC, forecast_points_message(output) if build else output)
                if build:
                    if samples:
                        for sample in forecast_samples_messages(output):
                            emit(FORECAST_SAMPLES_TOPIC, sample)
                else:
                    emit(FORECAST_SAMPLES_TOPIC, output)
            elif type(output) is EstimateOutput:
                emit(ESTIMATE_TOPIC, estimate_message(output) if build else output)
            elif type(output) is OpeningOutput:
                emit(OPENING_TOPIC, opening_message(output) if build else output)
            elif isinstance(output, DiagnosticsOutput):
                output.statuses.append(self.opening.status())
                self.last_diagnostics = self._with_topic_statuses(self._with_inputs(output))
                emit(DIAGNOSTICS_TOPIC, diagnostics_message(self.last_diagnostics)
                     if build else self.last_diagnostics)
        return messages

    def _with_topic_statuses(self, output: DiagnosticsOutput) -> DiagnosticsOutput:
        """
        Append one status per input topic.

        (``InputMonitor.topic_statuses`` at the output's stamp: ``hardware_id`` = the topic, STALE
        while it is silent, every input the pipeline knows included).
        """
        monitor = self.estimator.monitor
        output.statuses.extend(monitor.topic_statuses(output.stamp, expected=self.counts))
        return output

    def _with_inputs(self, output: DiagnosticsOutput) -> DiagnosticsOutput:
        """
        Add per-topic counts, silent topics, withheld outputs and problems to the inputs status.

        The inputs status is the estimator's, whose per-topic rates and faults it keeps; the
        problems are those flagged.
        """
        inputs = next((s for s in output.statuses if s.name == INPUTS_STATUS), None)
        if inputs is None:
            inputs = DiagnosticStatus(INPUTS_STATUS, OK, 'inputs ok')
            output.statuses.append(inputs)
        values = dict(inputs.values)
        for topic, count in sorted(self.counts.items()):
            values[f'{topic} received'] = str(count)
        values['non-finite outputs withheld'] = str(self._dropped)
        bound, basis = self.output_bound()
        values[BOUND_KEY] = f'{bound:.4g} N ({basis})'
        absurd = self._absurd
        values[BOUND_COUNT_KEY] = str(absurd[0])
        level, reasons = inputs.level, [inputs.message] if inputs.level != OK else []
        problems = dict(self._problems)
        if any(self.counts.values()):
            problems.update({topic: (WARN, 'no message received') for topic, count
                             in self.counts.items() if count == 0 and topic not in problems})
        if self._field is not None:
            self._field.report(values, problems)
        window = self.settings.input_order_window
        for topic, (count, lateness) in sorted(self._order.take_late().items()):
            if topic not in problems:
                problems[topic] = (WARN, f'{count} sample(s) up to {lateness:.3f} s behind the '
                                   f'other inputs (input_order_window {window:g} s): the '
                                   f'estimate may differ from a replay of the same data')
        for topic, entry in sorted(self._order.late.items()):
            values[f'{topic} late for the order'] = str(entry[0])
        for topic, entry in sorted(self._undecodable.items()):
            values[f'{topic} undecodable'] = str(entry[0])
            if entry[1] and topic not in problems:
                problems[topic] = (ERROR, f'{entry[1]} undecodable message(s): {entry[2]}')
            entry[1] = 0
        for topic, (problem_level, reason) in sorted(problems.items()):
            values[f'{topic} problem'] = reason
            level = max(level, problem_level)
            reasons.append(f'{topic}: {reason}')
        if self._dropped:
            level = max(level, WARN)
            reasons.append(f'{self._dropped} non-finite outputs withheld')
        if absurd[1]:
            level = max(level, ERROR)
            reasons.append(f'{absurd[1]} output(s) above the physical bound withheld: '
                           f'{absurd[3]} up to {absurd[2]:.4g} N > {absurd[4]}')
            absurd[1], absurd[2] = 0, 0.0
        message = '; '.join(reasons) if reasons else inputs.message
        return DiagnosticsOutput(output.stamp, [
            DiagnosticStatus(INPUTS_STATUS, level, message, values) if s is inputs else s
            for s in output.statuses])
