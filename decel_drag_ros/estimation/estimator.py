"""
The online estimator: telemetry in, one message at a time; drag law, forecasts, diagnostics out.

Pipeline (all times are input times, i.e. message stamps in s; all quantities SI):

1. Validation of every sample (:class:`~decel_drag_ros.estimation.input_monitor.InputMonitor`
   counts the rejects and names topic and reason in ``/diagnostics``): zero or non-finite stamps,
   duplicate and out-of-order stamps per topic, non-finite, zero, upward-pointing or spiking
   airspeed, non-finite, strongly negative (< -0.1 W; small negative cell noise is kept) and
   absurd (> 1e7 N) loads (:mod:`~decel_drag_ros.estimation.input_gate`). A stamp more than
   ``time_jump_threshold`` behind its topic's clock, or ahead of the latest input time, is
   held: :data:`~decel_drag_ros.estimation.input_gate.JUMP_SAMPLES` samples in a row of that topic
   on one new clock make the jump real (a riser clock jumping back resets the estimator, a looped
   replay, as robot_localization does; an airspeed clock jump is re-based on the loads' clock;
   every input jumping ahead is a gap); a sample on the old clock first makes the held ones
   stamp outliers, rejected and counted per topic.
2. :class:`~decel_drag_ros.estimation.fusion.RiserSum` adds the cells at matching sample times
   (single- sample spikes replaced, dead cells restored from their learned share);
   :class:`~decel_drag_ros.estimation.fusion.SpeedFusion` integrates the payload's a = g cos(theta)
   - s F_r/m (Eq. 17) and Eq. 19 from the loads and fits the lagged airspeed with it (sensor lag
   and model, load scale, offset, pre-line-stretch drag, by least squares), so the fused speed
   leads the sensor instead of inheriting its lag.
3. Phases (:class:`~decel_drag_ros.estimation.phases.PhaseDetector`): ``waiting`` until line
   stretch (the total load leaves the pre-deployment noise by ``line_stretch_threshold`` W; first
   loads above :data:`~decel_drag_ros.estimation.phases.JOINED_LOAD` W, or a descent near V_T while
   waiting, are a drop joined after its line stretch: the WARN check ``line_stretch``, and no drag
   law is fitted to part of an inflation); ``inflation`` until t_f. After the opening-force peak
   (which comes before full inflation), once the measured drag area F_r / V^2 stops growing at
   the t^6 rate,
   :func:`~decel_drag_ros.estimation.identification.identify_inflation_end` fits the whole
   inflation history (Eq. 18 with the riser's compliance identified: on an elastic riser the
   canopy's speed is the payload's less the stretch rate) every ``inflation_check_period``.
   Two identifications in a row that agree on t_f, with data after it, where the drag area
   stops growing, publish the estimate (``deceleration``): C_init = S C(t_f) / S, V_i the
   canopy's speed at t_f, V_T from C_D^steady, beta by Eq. 10, delta(t_i) by Eq. 6 with
   Eq. 20's a(t_i), b0, b1 and the paper's validity checks; ``estimate_stamp`` is the input
   time of this first publication (kept in :attr:`DropEstimator.first_estimate`). A t_f the
   identifications keep agreeing on without that confirmation, or none by
   ``max_inflation_time``, is published with the WARN check ``inflation_end``; a speed near
   V_T with no t_f withholds the estimate at ERROR. After ``refine_delay`` s the lagged
   airspeed has seen the whole deceleration and the identification is repeated once at the
   same t_f with the refitted speed. ``terminal`` once the fused speed is within 1 % of V_T.
4. Re-arming (:meth:`DropEstimator.rearm`): after terminal descent (phase ``terminal`` held for
   :data:`~decel_drag_ros.estimation.phases.TERMINAL_HOLD` s of input time, the refinement done),
   or after ``rearm_timeout`` s of total riser loads within
   :data:`~decel_drag_ros.estimation.phases.QUIET_BAND` W of the weight or of zero (a payload
   hanging or on the ground; no riser load at all counts as quiet), the estimator forgets the drop
   and returns to ``waiting`` for the next one, learning the pre-deployment load level anew (a
   level that falls well below the learned one, e.g. a release from a hanging payload, is learned
   again at once). A re-arm is no fault: the diagnostics say "re-armed for the next drop" (OK;
   WARN when the drop ended by the timeout without an estimate) and count the re-arms. Each
   drop's summary (:class:`DropRecord`: first published and final estimate, first forecast,
   input times) is kept in :attr:`DropEstimator.drops`.
5. Outputs (timed by :class:`~decel_drag_ros.estimation.scheduler.OutputScheduler`): a
   :class:`~decel_drag_ros.events.ForecastOutput` (Eqs. 19-20 from the fused state until 1 %
   of V_T) at t_f and then every ``forecast_period``; a
   :class:`~decel_drag_ros.events.DragOutput` at each airspeed sample: nothing while waiting,
   during inflation the measured total riser load (Eq. 17: the riser carries the drag),
   afterwards the model drag (Eqs. 1, 9) at the fused speed; always opposite the airspeed
   vector; a :class:`~decel_drag_ros.events.DiagnosticsOutput` every ``diagnostics_period``
   (and at the first estimate).

:meth:`DropEstimator.push` never raises (an internal failure becomes an ERROR diagnostic) and
never emits a non-finite number (a forecast whose integration fails has no points); all
buffers are bounded.
"""
import copy
import math
from dataclasses import dataclass
from typing import Callable, Optional, Tuple

import numpy as np

from ..physics import forecast as forecast_module
from ..physics import model
from .drag_law import (EARLY_WINDOW, T_F_REPEATS, InflationPeak, TfVotes,
                       acceleration_modulus_at_t_i, drag_area_growing, drag_area_stops_growing,
                       early_drag_area, early_level)
from ..drop import DropParameters
from .estimate_status import ESTIMATE_STATUS, estimate_status  # noqa: F401 (re-exported)
from .estimator_config import EstimatorConfig
from ..events import (ERROR, OK, WARN, AirspeedSample, DiagnosticsOutput, DiagnosticStatus,
                      DragOutput, Estimate, ForecastOutput, RiserLoadSample)
from .fusion import RiserSum, SpeedFusion
from .identification import InflationEnd, identify_inflation_end
from .input_gate import StampGate, airspeed_value, load_bounds, load_reject_reason
from .input_monitor import InputMonitor
from .phases import (DECELERATION, INFLATION, JOINED_AFTER_LINE_STRETCH, WAITING,
                     PhaseDetector)
from .scheduler import OutputScheduler
from . import uncertainty

#: topic name used for faults of the summed riser load (not of one cell)
RISER_TOTAL = 'riser_load (total)'
#: why the estimate is withheld while no airspeed sample anchored the speed
NO_AIRSPEED = 'no airspeed sample: speed unknown'
#: why the estimate is withheld while the speed nears V_T with no end of inflation identified
NO_INFLATION_END = 'the speed is near V_T and no end of inflation was identified'
#: airspeed samples this far before line stretch anchor the fused speed during inflation, s
PRE_LINE_STRETCH_ANCHOR = 1.0
#: load samples after t_f that the identification needs (and ``min_post_inflation`` s)
MIN_POST_SAMPLES = 3
#: identifications in a row agreeing on a t_f the drag-area test does not confirm, after which
#: it is published flagged
UNCONFIRMED_REPEATS = 8
#: a fused speed below this many V_T with no end of inflation identified withholds the estimate
NEAR_TERMINAL = 1.1
#: load history after t_f a refinement fits (the riser load's transition after t_f is fitted
#: by a straight line only near t_f), s
REFINE_POST = 0.03
#: riser-load sample period above which the diagnostics say how far it limits t_f, s
COARSE_LOAD_PERIOD = 0.005
#: a fused speed above this many V_i is no deceleration of the identified drag law: no model
#: drag is nowcast there (a new drop before the estimator re-armed)
NOWCAST_SPEED_LIMIT = 1.25
#: most drop summaries kept (later drops are counted, not kept)
MAX_DROPS = 1000
#: what the diagnostics say once the estimator has re-armed
REARMED = 're-armed for the next drop'
#: the WARN check of an estimator that joined a drop after line stretch
JOINED = ('joined mid-drop: line stretch not seen (t_line_stretch is the first riser-load '
          'sample): no drag law is identified without the whole inflation; the drag output is '
          'the measured riser load')
#: the WARN check of an estimator that joined a drop in its terminal descent
#: (:meth:`~decel_drag_ros.estimation.phases.PhaseDetector.joined_descent`)
JOINED_DESCENT = ('joined mid-drop: line stretch not seen (descending near V_T: no drag law can '
                  'be identified without the inflation)')


@dataclass
class DropRecord:
    """
    One drop's results, kept when the estimator re-arms (and for the drop under way).

    Attributes
    ----------
    estimate : Estimate
        The final estimate (a copy, at the re-arm; the live one for the drop under way).
    first_estimate : Estimate or None
        The estimate as first published.
    first_forecast : ForecastOutput or None
        The first post-inflation forecast.
    t_start, t_end : float
        First and last accepted input time of the drop's arming, s.
    ended : str
        Why the estimator re-armed after it ('' for the drop under way).
    arming : int
        Number of the arming (0 first; each re-arm or reset starts the next).

    """

    estimate: Estimate
    first_estimate: Optional[Estimate]
    first_forecast: Optional[ForecastOutput]
    t_start: float
    t_end: float
    ended: str = ''
    arming: int = 0


class DropEstimator:
    """
    Online estimator of the decelerating-parachute drag law (see the module docstring).

    Parameters
    ----------
    drop : DropParameters
        The drop's constants.
    config : EstimatorConfig, optional
        Knobs (defaults if None).
    observer : callable, optional
        ``observer(stamp, total_riser_load, fused_speed)`` called once per completed riser-load
        sum (s, N, m/s; the speed is NaN before any airspeed sample).

    Attributes
    ----------
    first_forecast : ForecastOutput or None
        The first post-inflation forecast (made when the estimate is first published).
    first_estimate : Estimate or None
        A copy of the estimate as the first diagnostics that carried a drag law published it
        (the value a range engineer acts on; later refinements do not change it).
    resets, rearms : int
        Resets (a fault: time jumped backwards) and re-arms for the next drop so far.
    arming : int
        Number of the current arming (each reset or re-arm starts the next).

    """

    def __init__(self, drop: DropParameters, config: Optional[EstimatorConfig] = None,
                 observer: Optional[Callable[[float, float, float], None]] = None):
        if not isinstance(drop, DropParameters):
            raise ValueError(f'drop={drop!r} must be a DropParameters')
        self.drop = drop
        self.config = config if config is not None else EstimatorConfig()
        if not isinstance(self.config, EstimatorConfig):
            raise ValueError(f'config={config!r} must be an EstimatorConfig')
        self.observer = observer
        #: True: :meth:`push` emits the drag output of each accepted airspeed sample (False:
        #: the caller calls :meth:`nowcast` itself, e.g. on arrival)
        self.nowcast_on_push = True
        self.v_terminal = model.terminal_speed(mass=drop.payload_mass,
                                               air_density=drop.air_density,
                                               area=drop.canopy_area, cd_steady=drop.cd_steady)
        self.weight = drop.weight
        cfg = self.config
        self.monitor = InputMonitor(cfg.stale_timeout, cfg.fault_hold)
        self.resets = 0
        self.rearms = 0
        self.arming = 0
        self._drops: list = []          # DropRecord of each drop re-armed after (bounded)
        self._drops_not_kept = 0
        self._rearm_note: Optional[Tuple[int, str]] = None   # (level, text) since the re-arm
        self._gate = StampGate(monitor=self.monitor, time_jump_threshold=cfg.time_jump_threshold,
                               reset=self.reset, dispatch=self._dispatch)
        #: counts every change of :attr:`estimate` (a new drop's, a published or refined drag
        #: law): a caller compares it instead of the estimate's fields
        self.estimate_version = 0
        self._load_low, self._load_high = load_bounds(
            weight=self.weight, negative_load_limit=cfg.negative_load_limit,
            max_load=cfg.max_load)
        self._init_state()

    # ------------------------------------------------------------------ state

    def _init_state(self) -> None:
        cfg = self.config
        self._fusion = SpeedFusion(self.drop.payload_mass) if cfg.airspeed_lag is None else \
            SpeedFusion(self.drop.payload_mass, lags=(cfg.airspeed_lag,))
        self._riser = RiserSum(cells=cfg.riser_cells, tolerance=cfg.riser_group_tolerance,
                               weight=self.weight, spike_jump=cfg.spike_jump,
                               dead_samples=cfg.dead_cell_samples, dead_change=0.05,
                               on_total=self._on_total, on_fault=self._on_cell_fault)
        self._estimate = Estimate(cd_steady=self.drop.cd_steady, v_terminal=self.v_terminal)
        self.estimate_version += 1
        self.first_forecast: Optional[ForecastOutput] = None
        self.first_estimate: Optional[Estimate] = None
        self._out: list = []
        self._now = -math.inf           # latest accepted input time, s
        self._schedule = OutputScheduler()
        self._phases = PhaseDetector(weight=self.weight, v_terminal=self.v_terminal,
                                     line_stretch_threshold=cfg.line_stretch_threshold,
                                     rearm_timeout=cfg.rearm_timeout)
        self._t_total = None            # stamp of the last total load, s
        self._votes = TfVotes()         # the last identifications in a row that agree on t_f
        self._refined_stamp = None
        # the last identification, published or not
        self._last_found: Optional[InflationEnd] = None
        self._t_f_unconfirmed = False   # published at max_inflation_time without confirmation
        self._load_period = 0.002       # running mean riser-load sample period, s
        self._peak = InflationPeak()    # the load peak before the end of inflation
        self._early_load = None         # mean load just after line stretch, N
        self._early_area = None         # mean measured drag area then, N s^2/m^2
        self._model: Optional[Tuple[float, float, float]] = None
        self._uncertainty = None        # standard errors of the drag law (uncertainty module)
        self._airspeed_topics = set()
        self._airspeed_rejects = 0
        self._airspeed_after_tf = 0     # airspeed samples accepted since the first estimate
        self._withheld = ''             # why the estimate is withheld ('' = not withheld)
        self._check_messages = {}       # validity check name -> its message
        self._frame_id = ''             # frame of the airspeed input
        self._heading = (1.0, 0.0)      # unit horizontal direction of the last airspeed
        self._lost_in_inflation = 0     # input messages inferred lost during the inflation
        self._late_cells = {}           # cell -> first stamp, of the cells first heard inflating
        self._unmeasured_since = None   # first total with every cell dead during inflation, s
        self._unmeasured_time = 0.0     # inflation time since then with every cell dead, s

    def reset(self, reason: str) -> None:
        """Forget the drop (estimate, fusion, phase) and start over; ``reason`` is diagnosed."""
        stamp = self._now if math.isfinite(self._now) else 0.0
        self.resets += 1
        self.arming += 1
        self._rearm_note = None
        self.monitor.clear()
        self.monitor.fault('estimator', f'reset: {reason}', WARN, stamp)
        self._gate.restart()
        self._init_state()

    def rearm(self, reason: str) -> None:
        """
        Forget the drop and wait for the next one; its summary is kept in :attr:`drops`.

        Forgotten are the estimate, fusion and phase, not the inputs' statistics nor the
        learned cells. ``reason`` (e.g. 'terminal descent') is said in the diagnostics, at OK
        (WARN when a drop that had started ended by the quiet-load timeout without an
        estimate).
        """
        self._riser.flush()   # (the open sample time is the drop's, not the next one's)
        record = self._current_record()
        level = OK
        if record is not None:
            record.ended = reason
            record.estimate = copy.deepcopy(record.estimate)
            if len(self._drops) < MAX_DROPS:
                self._drops.append(record)
            else:
                self._drops_not_kept += 1
            if record.first_estimate is None and reason.startswith('quiet'):
                level = WARN
                reason += ', the drop had no estimate'
        self.rearms += 1
        self.arming += 1
        at = self._now
        self._rearm_note = (level, f'{REARMED} ({reason}' +
                            (f' at {at:.3f} s)' if math.isfinite(at) else ')'))
        riser, load_period = self._riser, self._load_period
        self._init_state()
        self._gate.loads_since_airspeed = 0
        self._phases.descent_open = False   # (the descent after the re-arm is the last drop's)
        # the inputs' own properties outlive the drop: learned cells, sensor clock, rates
        self._riser, self._load_period = riser, load_period

    def _current_record(self) -> Optional[DropRecord]:
        """Return the drop under way as a :class:`DropRecord`, or None before its line stretch."""
        if self._estimate.t_line_stretch is None:
            return None
        t_start = self._schedule.t_start
        return DropRecord(estimate=self.estimate, first_estimate=self.first_estimate,
                          first_forecast=self.first_forecast,
                          t_start=t_start if t_start is not None else self._now,
                          t_end=self._now, arming=self.arming)

    @property
    def drops(self) -> list:
        """
        Return a :class:`DropRecord` per drop (line stretch seen) since the estimator was made.

        Those it re-armed after (at most :data:`MAX_DROPS`), then the one under way.
        """
        current = self._current_record()
        return self._drops + ([current] if current is not None else [])

    @property
    def loads_time(self) -> float:
        """Stamp of the last total riser load, s (-inf before any)."""
        return -math.inf if self._t_total is None else self._t_total

    @property
    def estimate(self) -> Estimate:
        """Return the current :class:`~decel_drag_ros.events.Estimate` (phase, drag law)."""
        self._estimate.phase = self._phases.phase
        return self._estimate

    # ------------------------------------------------------------------ input

    def push(self, sample) -> list:
        """
        Feed one input sample; return the outputs it produced.

        Parameters
        ----------
        sample : AirspeedSample or RiserLoadSample
            The sample, in arrival order.

        Returns
        -------
        list
            :class:`DragOutput`, :class:`ForecastOutput` and :class:`DiagnosticsOutput` objects
            (often empty). Never raises: an internal failure becomes an ERROR diagnostic.

        """
        out = self._out = []
        try:
            kind = type(sample)
            if kind is RiserLoadSample:
                self._push_riser(sample)
            elif kind is AirspeedSample:
                self._push_airspeed(sample)
            else:
                self.monitor.fault('estimator', f'unknown input {type(sample).__name__}', WARN,
                                   self._now if math.isfinite(self._now) else 0.0)
                return out
            if self._schedule.diagnostics_due(self._now):
                self._emit_diagnostics(self._now)
        except Exception as exc:  # noqa: BLE001 - push must never raise
            self.monitor.fault('estimator', f'internal error: {type(exc).__name__}: {exc}',
                               ERROR, self._now if math.isfinite(self._now) else 0.0)
        return out

    def _dispatch(self, sample) -> None:
        if type(sample) is RiserLoadSample:
            self._push_riser(sample)
        else:
            self._push_airspeed(sample)

    def _push_riser(self, s: RiserLoadSample) -> None:
        stamp = s.stamp
        ts = self.monitor.topics.get(s.topic) or self.monitor.stats(s.topic)
        if ts is None:
            return
        if self._gate.check(ts, s.topic, s, self._now) is None:
            return
        ts = self.monitor.topics.get(s.topic) or self.monitor.stats(s.topic)
        x = s.tension
        cfg = self.config
        if not self._load_low < x < self._load_high:   # (the common case needs no reason)
            self._gate.reject(ts, s.topic, load_reject_reason(
                x, weight=self.weight, negative_load_limit=cfg.negative_load_limit,
                max_load=cfg.max_load), stamp)
            return
        if self._phases.phase != WAITING and stamp > self._now:
            reason = self._phases.rearm_due(stamp,
                                            refining=self._schedule.refine_at is not None)
            if reason:
                self.rearm(reason)
        if ts.first_stamp is None:
            ts.first_stamp = stamp
            if self._phases.phase == INFLATION:
                self._late_cells[s.cell] = stamp
        self._accept(ts, stamp, airspeed=False)
        if stamp > self._now:
            self._now = stamp
            if self._schedule.t_start is None:
                self._schedule.start(stamp, diagnostics_period=self.config.diagnostics_period)
        self._riser.add(s.cell, stamp, x)

    def _accept(self, ts, stamp: float, airspeed: bool) -> None:
        """
        Take a sample of a topic (stats ``ts``) at ``stamp`` s.

        (:meth:`StampGate.accept`), counting the messages lost before it during the inflation.
        """
        lost = self._gate.accept(ts, stamp, airspeed=airspeed)
        if lost and self._phases.phase == INFLATION:
            self._lost_in_inflation += lost

    def _push_airspeed(self, s: AirspeedSample) -> None:
        ts = self.monitor.stats(s.topic)
        if ts is None:
            return
        gate = self._gate
        stamp = gate.check(ts, s.topic, s, self._now, airspeed=True)
        if stamp is None:
            return
        ts = self.monitor.stats(s.topic)
        speed, reason = self._airspeed_value(s)
        if reason:
            gate.reject(ts, s.topic, reason, stamp)
            return
        vx, vy, vz = s.vx, s.vy, s.vz
        fusion = self._fusion
        if self._is_spike(stamp, speed):
            self._airspeed_rejects += 1
            gate.reject(ts, s.topic, 'airspeed spike (disagrees with the load-derived speed)',
                        stamp)
            return
        self._airspeed_rejects = 0
        self._accept(ts, stamp, airspeed=True)
        self._airspeed_topics.add(s.topic)
        if stamp > self._now:
            self._now = stamp
            if self._schedule.t_start is None:
                self._schedule.start(stamp, diagnostics_period=self.config.diagnostics_period)
        theta = math.atan2(math.sqrt(vx * vx + vy * vy), -vz)
        phase = self._phases.phase
        if phase != WAITING and phase != INFLATION:
            self._airspeed_after_tf += 1
        fusion.airspeed(stamp, speed, theta)
        self._frame_id = s.frame_id
        h = math.hypot(vx, vy)
        if h > 1e-6:
            self._heading = (vx / h, vy / h)
        if self.nowcast_on_push:
            self._out += self._drag_at(s, stamp, speed)

    def _is_spike(self, stamp: float, speed: float) -> bool:
        """
        Return True if an airspeed of ``speed`` m/s at ``stamp`` s is a spike.

        Far off the fused speed while the lagged sensor can agree with it, and fewer than
        ``airspeed_spike_samples`` rejected in a row (then the sensor is believed again). Never
        while no riser load is measured, nor after the inflation went unmeasured (the fused speed
        is then no judge of the sensor).
        """
        cfg = self.config
        fusion = self._fusion
        if not (fusion.ready and self._riser.n_live and self._unmeasured_since is None
                and self._t_total is not None and stamp - self._t_total < cfg.max_gap
                and abs(fusion.accel) * max(fusion.lag, 0.2) < 0.1 * fusion.speed
                and self._airspeed_rejects < cfg.airspeed_spike_samples):
            return False
        predicted = fusion.sensor_at(stamp)
        return abs(speed - predicted) > cfg.airspeed_spike * max(predicted, self.v_terminal)

    def _airspeed_value(self, s: AirspeedSample) -> Tuple[float, str]:
        """(speed in m/s, '') of an airspeed sample, or (nan, why it is rejected)."""
        cfg = self.config
        return airspeed_value(s, min_airspeed=cfg.min_airspeed, max_airspeed=cfg.max_airspeed)

    def _on_cell_fault(self, cell: str, reason: str, is_error: bool, stamp: float) -> None:
        self.monitor.fault(f'riser cell {cell}', reason, ERROR if is_error else WARN, stamp)

    # ------------------------------------------------------------------ per total load

    def _on_total(self, t: float, measured: float) -> None:
        cfg = self.config
        fusion = self._fusion
        f = measured if self._riser.n_live else self._unmeasured_load(t)
        if self._t_total is not None:
            gap = t - self._t_total
            # a gap is judged against the cells' own period (a 20 Hz field log is no gap)
            if gap > max(cfg.max_gap, 3.0 * self._load_period):
                self.monitor.fault(RISER_TOTAL, f'gap of {gap * 1e3:.0f} ms in the riser loads',
                                   WARN, t)
                if self._phases.phase == INFLATION and \
                        gap > max(4 * cfg.min_post_inflation, 6.0 * self._load_period):
                    self._withheld = f'riser-load gap of {gap * 1e3:.0f} ms during inflation'
            elif gap > 0.0:
                self._load_period += 0.05 * (gap - self._load_period)
        self._t_total = t
        fusion.load(t, f)
        if self._schedule.periodic_due(t):
            self._periodic(t)
        if self.observer is not None:
            self.observer(t, measured, fusion.speed if fusion.ready else math.nan)
        phases = self._phases
        phase = phases.phase
        if phase != WAITING:
            phases.note_total(t, f)
        if phase == WAITING:
            started = phases.watch_line_stretch(t, f)
            if started:
                self._start_inflation(t, joined=started == JOINED_AFTER_LINE_STRETCH)
        elif phase == INFLATION:
            ready = fusion.ready and fusion.speed > 0.0
            self._peak.note(t, f, drag_area=f / fusion.speed ** 2 if ready else None,
                            early_area=self._early_drag_area(t) if ready else None)
            if self._schedule.check_due(t, inflation_check_period=cfg.inflation_check_period):
                self._check_inflation_end(t)
        elif phase == DECELERATION and fusion.ready:
            phases.watch_terminal(t, fusion.speed)

    def _unmeasured_load(self, t: float) -> float:
        """
        Return the riser load at ``t`` s while every cell is dead (frozen or silent), N.

        The model drag at the fused speed once a drag law is known (Eq. 17: the riser carries the
        drag), else the last measured total (the time is counted during the inflation).
        """
        fusion = self._fusion
        if self._phases.phase == INFLATION:
            if self._unmeasured_since is None:
                self._unmeasured_since = t
            self._unmeasured_time = t - self._unmeasured_since
        if self._model is None or not fusion.ready or not fusion.speed > 0.0:
            return self._riser.total
        c_init, v_i, beta = self._model
        drop = self.drop
        return model.model_drag_force(v=min(fusion.speed, NOWCAST_SPEED_LIMIT * v_i),
                                      air_density=drop.air_density, area=drop.canopy_area,
                                      c_init=c_init, v_i=v_i, beta=beta)

    def _start_inflation(self, t: float, joined: bool) -> None:
        """
        Line stretch at the last quiet total; the phase ``inflation`` from the total at ``t`` s on.

        ``joined``: the first totals were already past line stretch, no identification follows
        (check ``line_stretch`` WARN: :data:`JOINED`).
        """
        self._estimate.checks.pop('line_stretch', None)
        self._estimate.t_line_stretch = self._phases.t_quiet
        self._rearm_note = None
        self._schedule.line_stretch(t)
        if joined:
            self._estimate.checks['line_stretch'] = 'warn'
            self._check_messages['line_stretch'] = JOINED

    def _check_inflation_end(self, now: float) -> None:
        """
        Identify t_f from the inflation history so far and publish the estimate once found.

        The identification
        (:func:`~decel_drag_ros.estimation.identification.identify_inflation_end`) starts once the
        load has passed its peak (the opening-force maximum comes before full inflation) at well
        above the load just after line stretch. The estimate is published when two identifications
        in a row agree on t_f, with at least ``min_post_inflation`` s and :data:`MIN_POST_SAMPLES`
        load samples after it, and the measured drag area stops growing there
        (:func:`~decel_drag_ros.estimation.drag_law.drag_area_stops_growing`).
        """
        cfg = self.config
        t_ls = self._estimate.t_line_stretch
        fusion = self._fusion
        if not fusion.ready:
            self._withheld = NO_AIRSPEED
            return
        if self._withheld == NO_AIRSPEED:
            self._withheld = ''
        if self._phases.joined or not self._riser.n_live:
            return      # (part of an inflation, or no load measured: no drag law is fitted)
        if now - t_ls > cfg.max_inflation_time or self._votes.count >= UNCONFIRMED_REPEATS:
            self._inflation_timeout(now)
            return
        if fusion.speed < NEAR_TERMINAL * self.v_terminal and self._last_found is None:
            self._withheld = NO_INFLATION_END
        post = max(cfg.min_post_inflation, MIN_POST_SAMPLES * self._load_period)
        if not self._peak.passed(now=now, load=self._riser.total,
                                 early_load=self._early_level(), wait=post):
            return
        if drag_area_growing(fusion, now=now, window=post, t_line_stretch=t_ls):
            self._votes.clear()
            return
        found = self._identify(fit_lag=False)
        if found is not None:
            self._last_found = found
        if found is None or now - found.t_inflation_end < post or \
                found.post_samples < MIN_POST_SAMPLES:
            self._votes.clear()
            return
        repeats = self._votes.vote(found.t_inflation_end, load_period=self._load_period)
        if repeats < T_F_REPEATS or not drag_area_stops_growing(
                fusion, t_f=found.t_inflation_end, t_line_stretch=t_ls, peak_load=self._peak.load,
                min_slope_change=cfg.min_slope_change):
            return
        # the sensor lag and the load scale are observable now (the sensor has seen most of
        # the inflation deceleration): refit them and identify once more
        found = self._identify(fit_lag=self.config.airspeed_lag is None, fit_scale=True) or found
        self._finish_inflation(now, found)

    def _early_level(self) -> float:
        """
        Mean total load just after line stretch.

        (:func:`~decel_drag_ros.estimation.drag_law.early_level`), N; inf until those samples are
        in.
        """
        if self._early_load is None:
            self._early_load = early_level(self._fusion,
                                           t_line_stretch=self._estimate.t_line_stretch)
        return math.inf if self._early_load is None else self._early_load

    def _early_drag_area(self, now: float) -> Optional[float]:
        """
        Mean measured drag area just after line stretch, N s^2/m^2; None until known.

        (:func:`~decel_drag_ros.estimation.drag_law.early_drag_area`, looked for once its
        window has passed at ``now`` s).
        """
        t_ls = self._estimate.t_line_stretch
        if self._early_area is None and now >= t_ls + EARLY_WINDOW[1]:
            self._early_area = early_drag_area(self._fusion, t_line_stretch=t_ls)
        return self._early_area

    def _inflation_timeout(self, now: float) -> None:
        """
        Give up waiting for a confirmed end of inflation.

        That is ``max_inflation_time`` s after line stretch, or after
        :data:`UNCONFIRMED_REPEATS` identifications in a row agreeing on a t_f that the drag
        area's stop does not confirm: publish the last identification flagged (check
        ``inflation_end`` WARN), or withhold the estimate with an ERROR saying so; never wait on at
        OK.
        """
        cfg = self.config
        found = self._last_found
        if found is not None:
            found = self._identify(fit_lag=cfg.airspeed_lag is None, fit_scale=True,
                                   fixed_t_f=found.t_inflation_end) or found
            self._t_f_unconfirmed = True
            self._finish_inflation(now, found)
            return
        self._withheld = (f'no end of inflation found within {cfg.max_inflation_time:g} s of '
                          'line stretch')
        self.monitor.fault(RISER_TOTAL, self._withheld, ERROR, now)

    def _identify(self, fit_lag: bool, fixed_t_f: Optional[float] = None,
                  fit_scale: bool = False) -> Optional[InflationEnd]:
        """
        Identify the end of inflation once on the inflation history.

        After refitting the speed model to the airspeed when ``fit_lag`` or ``fit_scale``
        (thoroughly for the first estimate: see :meth:`SpeedFusion.anchor`; the refinement at
        ``fixed_t_f`` keeps its sensor model).

        The drag area is fitted to the measured load times the fused load scale s (about
        m / m_payload, with the cells' gain): the canopy's drag exceeds the riser load by the
        canopy's own inertia, m_c (g cos(theta) - dV_c/dt), about (m_c / m_payload) T while the
        canopy decelerates with the payload, so the load alone reads C_init low by the canopy's
        share of the mass (0.5-4 %). An end of inflation whose V_i is not above V_T is searched
        again before the payload speed first falls to V_T.
        """
        t_ls = self._estimate.t_line_stretch
        fusion = self._fusion
        if fit_lag or fit_scale:
            fusion.anchor(t_ls - PRE_LINE_STRETCH_ANCHOR, fit_lag=fit_lag, fit_scale=fit_scale,
                          t_knee=t_ls, thorough=fixed_t_f is None)
        t, v, f, _ = fusion.arrays(t_ls - 0.05)
        if fixed_t_f is not None:
            n = int(np.searchsorted(t, fixed_t_f + REFINE_POST))
            t, v, f = t[:n], v[:n], f[:n]
        drop = self.drop
        history = dict(t=t, load=f * fusion.scale, payload_speed=v, t_line_stretch=t_ls,
                       air_density=drop.air_density, canopy_area=drop.canopy_area,
                       min_post=self.config.min_post_inflation, fixed_t_f=fixed_t_f)
        found = identify_inflation_end(**history)
        if found is not None and fixed_t_f is None and found.v_i <= self.v_terminal:
            # no deceleration from there: the end of inflation lies before the speed first
            # falls to V_T (a soft riser's late kink, or its ringing, won the search)
            found = identify_inflation_end(**history, v_terminal=self.v_terminal) or found
        return found

    def _finish_inflation(self, now: float, found: InflationEnd) -> None:
        """Publish the first estimate (from the identified t_f) and make the first forecast."""
        est = self._estimate
        if self._withheld == NO_INFLATION_END:
            self._withheld = ''
        est.t_inflation_end = found.t_inflation_end
        est.fill_time = found.t_inflation_end - est.t_line_stretch
        self._phases.end_inflation()
        self._schedule.schedule_refinement(now, refine_delay=self.config.refine_delay)
        self._fusion.track = self.config.anchor_window
        if not self._drag_law(now, found):
            return
        est.estimate_stamp = now
        self.estimate_version += 1
        self._forecast(now)
        self._emit_diagnostics(now)

    def _drag_law(self, now: float, found: InflationEnd) -> bool:
        """
        Set V_i, C_init, b0, b1, beta, delta_i and the checks from an identification.

        Returns False (estimate withheld, ERROR) if Eq. 10 has no solution.
        """
        drop = self.drop
        est = self._estimate
        t, _, _, th = self._fusion.arrays(found.t_inflation_end - 0.05)
        theta_f = float(np.interp(found.t_inflation_end, t, th)) if len(t) else self._fusion.theta
        v_i, c_init = found.v_i, found.c_init
        est.v_i, est.c_init, est.b0, est.b1 = v_i, c_init, found.b0, found.b1
        est.delta_i = acceleration_modulus_at_t_i(drop, c_init=c_init, v_i=v_i, theta_f=theta_f)
        checks = model.validity_checks(c_init=c_init, v_i=v_i, v_f=self.v_terminal,
                                       delta_i=est.delta_i)
        est.checks = {c.name: c.level for c in checks}
        self._check_messages = {c.name: c.message for c in checks}
        if self._withheld.startswith('riser-load gap'):
            est.checks['inputs'] = 'warn'
        self._input_checks()
        if self._t_f_unconfirmed:
            est.checks['inflation_end'] = 'warn'
            self._check_messages['inflation_end'] = (
                'end of inflation not confirmed (by two agreeing identifications and the drag '
                'area\'s stop): t_f is the best fit of the inflation history')
        t_loads, _, _, _ = self._fusion.arrays(est.t_line_stretch)
        period = float(np.median(np.diff(t_loads))) if len(t_loads) > 2 else self._load_period
        if period > COARSE_LOAD_PERIOD:
            est.checks['load_rate'] = 'warn'
            self._check_messages['load_rate'] = (
                f'riser-load rate {1.0 / period:.0f} Hz: t_f cannot be placed closer than '
                f'+/-{0.5e3 * period:.0f} ms')
        try:
            est.beta = model.beta_exponent(c_init=c_init, cd_steady=drop.cd_steady, v_i=v_i,
                                           v_terminal=self.v_terminal)
        except ValueError as exc:
            est.beta = None
            self._model = None
            self._withheld = f'no drag law: {exc}'
            self.monitor.fault('estimator', self._withheld, ERROR, now)
            return False
        self._model = (c_init, v_i, est.beta)
        self._uncertainty = uncertainty.estimate_uncertainty(
            fusion=self._fusion, drop=drop, t_line_stretch=est.t_line_stretch,
            t_inflation_end=found.t_inflation_end, c_init=c_init, v_i=v_i, beta=est.beta,
            v_terminal=self.v_terminal, riser_compliance=found.riser_compliance,
            load_period=period, anchor_from=est.t_line_stretch - PRE_LINE_STRETCH_ANCHOR,
            post=REFINE_POST, local_anchor=self._refined_stamp is None)
        uncertainty.annotate(est, self._uncertainty)
        self.estimate_version += 1
        return True

    def _input_checks(self) -> None:
        """
        Make the estimate's checks of inputs missing during the inflation.

        Messages lost (``input_loss`` WARN; not when a riser-load gap already degraded it), every
        cell dead for a while (``riser_dead`` ERROR) and cells first heard after line stretch
        (``late_cell`` WARN).
        """
        est = self._estimate
        lost = self._lost_in_inflation
        if lost and not self._withheld.startswith('riser-load gap'):
            est.checks['input_loss'] = 'warn'
            self._check_messages['input_loss'] = (
                f'{lost} input message(s) lost during the inflation (inferred from the stamps '
                'against each topic\'s rate): the estimate may be off')
        if self._unmeasured_since is not None:
            est.checks['riser_dead'] = 'error'
            self._check_messages['riser_dead'] = (
                f'no riser load measured (every cell dead) from '
                f'{self._unmeasured_since - est.t_line_stretch:.2f} s after line stretch on, '
                f'for {self._unmeasured_time:.2f} s of the inflation: the drag law is unreliable')
        if self._late_cells:
            est.checks['late_cell'] = 'warn'
            delay = min(self._late_cells.values()) - est.t_line_stretch
            self._check_messages['late_cell'] = (
                f'riser cell(s) {", ".join(sorted(self._late_cells))} first published '
                f'{delay:.2f} s after line stretch: the load before lacks its share')

    # ------------------------------------------------------------------ outputs

    def _periodic(self, now: float) -> None:
        """
        Work due at the forecast period of the loads' clock (``now``, s).

        Anchoring, the drag-law refinement, the forecast.
        """
        cfg = self.config
        schedule = self._schedule
        schedule.periodic_done(now, forecast_period=cfg.forecast_period)
        fusion = self._fusion
        phase = self._phases.phase
        if phase == WAITING:
            if schedule.anchor_due(now):
                fusion.anchor(now - cfg.anchor_window, fit_lag=False, fit_scale=False, t_knee=now)
                if self._phases.joined_descent(now, fusion=fusion):
                    self._estimate.checks['line_stretch'] = 'warn'
                    self._check_messages['line_stretch'] = JOINED_DESCENT
        elif phase == INFLATION:
            if schedule.anchor_due(now):
                t_ls = self._estimate.t_line_stretch
                fusion.anchor(t_ls - PRE_LINE_STRETCH_ANCHOR, fit_lag=cfg.airspeed_lag is None,
                              fit_scale=False, t_knee=t_ls)
        else:
            if schedule.refinement_due(
                    now, airspeed_samples=self._airspeed_after_tf,
                    last_airspeed=fusion.at[-1] if fusion.at else -math.inf,
                    refine_delay=cfg.refine_delay, forecast_period=cfg.forecast_period):
                self._refine(now)
            if self._model is not None:
                self._forecast(now)           # (the fused speed is anchored online meanwhile)

    def _refine(self, now: float) -> None:
        """
        Refine the drag law at ``now`` s, once.

        The sensor has now seen the whole inflation deceleration, so the lag and the load scale are
        observable (same t_f and F(t_f)).
        """
        cfg = self.config
        self._refined_stamp = now
        found = self._identify(fit_lag=cfg.airspeed_lag is None, fit_scale=True,
                               fixed_t_f=self._estimate.t_inflation_end)
        if found is not None and self._drag_law(now, found) and \
                self._estimate.estimate_stamp is None:
            self._estimate.estimate_stamp = now

    def _forecast(self, now: float) -> None:
        """
        Forecast Eqs. 19-20 from the fused state at ``now`` until 1 % of V_T.

        (computed when the output is first read: see
        :class:`~decel_drag_ros.events.ForecastOutput`).
        """
        fusion = self._fusion
        if self._model is None or not fusion.ready or self._t_total is None:
            return
        c_init, v_i, beta = self._model
        v0 = fusion.speed
        theta0 = min(max(fusion.theta, 0.0), math.pi)
        if not (v0 > 0.0 and math.isfinite(v0)):
            return
        drop, cfg, t0, spread = self.drop, self.config, fusion.t_last, self._uncertainty
        v_terminal = self.v_terminal

        computed = {}

        def compute():   # (run when the output is first read; everything it uses is captured)
            fc = forecast_module.forecast(drop, c_init=c_init, v_i=v_i, beta=beta, t0=t0, v0=v0,
                                          theta0=theta0, horizon=cfg.forecast_horizon,
                                          output_dt=cfg.forecast_output_dt, stop_fraction=0.01)
            computed['forecast'] = fc
            return fc.points(), fc.downrange

        def band():      # (run when the points are read for publishing or scoring)
            return uncertainty.forecast_band(
                computed.pop('forecast'), drop=drop, c_init=c_init, v_i=v_i,
                v_terminal=v_terminal, uncertainty=spread, t0=t0, v0=v0, theta0=theta0,
                horizon=cfg.forecast_horizon, output_dt=cfg.forecast_output_dt).points()

        out = ForecastOutput(stamp=t0, heading=self._heading, frame_id=self._frame_id,
                             compute=compute, band=None if spread is None else band)
        if self.first_forecast is None:
            self.first_forecast = out
        self._out.append(out)

    def nowcast(self, s: AirspeedSample) -> list:
        """
        Return the drag vector at an airspeed sample, from the state now.

        (see the module docstring for each phase); reads the state, changes nothing.

        A pipeline that merges the airspeed into the stamp order behind the loads calls it on
        the sample's arrival (with :attr:`nowcast_on_push` False), so the drag output waits
        for nothing; the sample is checked as :meth:`push` checks it (values, spike). Returns
        a list with one :class:`DragOutput`, or an empty one (no fused state near the sample's
        stamp, or an unusable sample).
        """
        try:
            speed, reason = self._airspeed_value(s)
            if reason or not (s.stamp > 0.0 and s.stamp < math.inf):
                return []
            stamp = s.stamp + self._gate.airspeed_offset
            if self._is_spike(stamp, speed):
                return []   # (push rejects it too, unless the loads have moved on by then)
            return self._drag_at(s, stamp, speed)
        except Exception as exc:  # noqa: BLE001 - never raises, as push
            self.monitor.fault('estimator', f'internal error: {type(exc).__name__}: {exc}',
                               ERROR, self._now if math.isfinite(self._now) else 0.0)
            return []

    def _drag_at(self, s: AirspeedSample, stamp: float, speed: float) -> list:
        """
        [DragOutput] at an accepted airspeed sample.

        (``stamp`` s corrected, ``speed`` m/s), or [] when there is no fused state near it.
        """
        phase = self._phases.phase
        if phase == WAITING or self._t_total is None or \
                abs(stamp - self._t_total) > self.config.stale_timeout:
            return []   # (no loads near this time: no fused state to nowcast from)
        if self._model is None:
            if phase != INFLATION:
                return []
            magnitude = self._fusion.load_at(stamp)   # (Eq. 17: the riser carries the drag)
        else:
            c_init, v_i, beta = self._model
            v = self._fusion.speed_at(min(stamp, self._t_total + self.config.max_gap))
            if not (v > 0.0 and v <= NOWCAST_SPEED_LIMIT * v_i):
                return []   # (faster than V_i: not this drag law's deceleration)
            magnitude = model.model_drag_force(v=v, air_density=self.drop.air_density,
                                               area=self.drop.canopy_area, c_init=c_init,
                                               v_i=v_i, beta=beta)
        if not (magnitude >= 0.0 and magnitude < math.inf):
            return []
        k = -magnitude / speed
        return [DragOutput(stamp, k * s.vx, k * s.vy, k * s.vz, s.frame_id)]

    def _emit_diagnostics(self, now: float) -> None:
        self._schedule.diagnostics_made(now, diagnostics_period=self.config.diagnostics_period)
        self._out.append(self.diagnostics(now))
        if self.first_estimate is None and self._estimate.estimate_stamp is not None:
            self.first_estimate = copy.deepcopy(self.estimate)

    def diagnostics(self, stamp: float) -> DiagnosticsOutput:
        """Return the statuses ``decel_drag: estimate`` and ``decel_drag: inputs`` at ``stamp``."""
        return DiagnosticsOutput(stamp, [self._estimate_status(), self._inputs_status(stamp)])

    def _estimate_status(self) -> DiagnosticStatus:
        est = self.estimate
        riser = self._riser
        return estimate_status(
            est, airspeed_lag=self._fusion.lag, load_scale=self._fusion.scale,
            refined_stamp=self._refined_stamp, rearms=self.rearms, resets=self.resets,
            drops=len(self._drops) + self._drops_not_kept + (est.t_line_stretch is not None),
            rearm_note=self._rearm_note, check_messages=self._check_messages,
            every_cell_dead=not riser.n_live and bool(riser.order),
            drag_law_known=self._model is not None, withheld=self._withheld)

    def _inputs_status(self, stamp: float) -> DiagnosticStatus:
        mon = self.monitor
        t_start = self._schedule.t_start
        if t_start is not None and stamp - t_start > self.config.stale_timeout:
            if not self._airspeed_topics:
                mon.fault('airspeed', 'no airspeed sample received: speed unknown, estimate '
                          'withheld', ERROR, stamp)
            if not self._riser.order:
                mon.fault('riser_load', 'no riser load sample received', ERROR, stamp)
        dead = self._riser.dead_cells()
        if dead and self._riser.n_live:
            mon.fault(RISER_TOTAL, f'dead cell(s) {", ".join(dead)}: total restored from the '
                      'live cells\' shares', ERROR, stamp)
        elif dead:
            mon.fault(RISER_TOTAL, f'every cell dead ({", ".join(dead)}): no riser load '
                      'measured, ' + ('the model drag at the fused speed used instead'
                                      if self._model is not None else
                                      'the last measured total held'), ERROR, stamp)
        if t_start is not None and stamp - t_start > self.config.stale_timeout:
            for cell in self._riser.order:
                if not cell.seen:
                    mon.fault(f'riser cell {cell.name}', 'never published', ERROR, stamp)
        return mon.status(stamp)
