"""
Sensor fusion of the estimator: riser cells into one total load, load cells with the airspeed.

:class:`RiserSum` adds the load cells' tensions at matching sample times (the cells share
500 Hz sample times up to jitter) and guards each cell against single-sample spikes and death
(stuck at zero or at a constant, or silent): a dead cell's share of the total, learned while it
worked (equal shares by default), is restored by scaling the live cells.

:class:`SpeedFusion` gives a speed that does not inherit the airspeed sensor's lag: the
load-derived tangential acceleration a = g cos(theta) - s F_r / m (Eq. 17 with the measured riser
load) is integrated at the load cells' rate, with theta from Eq. 19; the offset, the load scale s
and the sensor's first-order lag tau are fitted to the airspeed samples by least squares (the
sensor model is the lag filter applied to the fused speed), in batch before and at the estimate
and online (an exponential follower of the same sensor model) afterwards. All quantities SI.
"""
import math
from collections import deque
from itertools import islice, takewhile
from typing import Callable, List, Optional, Sequence

import numpy as np
from scipy.integrate import cumulative_trapezoid
from scipy.signal import lfilter

from ..drop import STANDARD_GRAVITY


#: most load cells summed (further cells are reported and ignored; memory stays bounded)
MAX_CELLS = 32
#: load samples of the sensor model kept for an airspeed sample older than the last load
#: (the node merges the airspeed behind the loads: ``airspeed_merge_delay``), and the most
#: an interpolation walks back
RECENT = 128
#: load samples whose mean slope extrapolates the load to a later time (10 ms at 500 Hz)
SLOPE_SAMPLES = 5
#: weight of the load scale's prior, (m/s)^2: an airspeed noise of about 0.2 m/s against a
#: prior standard deviation of 0.015 (canopy 0.5-4 % of m, cell gains within about 1 %)
SCALE_PRIOR_WEIGHT = (0.2 / 0.015) ** 2
#: after a fit of the lag, the speed offset is set from the airspeed samples of this last
#: stretch of the window, s, when it holds at least LOCAL_SAMPLES of them
LOCAL_ANCHOR, LOCAL_SAMPLES = 0.2, 3
#: a thorough anchoring after an earlier lag fit searches this far around that lag, s
THOROUGH_LAG_WINDOW = 0.06
#: fits of a thorough anchoring: the second rebuilds the pre-line-stretch drag basis from the
#: first's speed (the measured airspeed lags it)
KNEE_PASSES = 2
#: Gauss-Newton steps fitting the initial flight-path angle of a re-integrated path to the
#: measured angles
GAUSS_NEWTON_STEPS = 2
#: the sensor-lag search first tries every this-many-th candidate lag, then the neighbours of
#: the best of those
COARSE_STEP = 4
#: airspeed samples off a speed fit by more than this many standard deviations (and
#: OUTLIER_FLOOR m/s) are left out of the next fit (spikes, faults)
OUTLIER_MADS, OUTLIER_FLOOR = 6.0, 1.0
#: median absolute deviation to standard deviation of a normal distribution
MAD_TO_SIGMA = 1.4826


class Cell:
    """State of one load cell inside :class:`RiserSum`."""

    __slots__ = ('name', 'last', 'gid', 'share', 'run', 'run_total', 'dead', 'missing',
                 'suspect', 'seen')

    def __init__(self, name: str, share: float):
        self.name = name
        self.last = 0.0        # last accepted tension, N
        self.gid = -1          # group id of the last sample added
        self.share = share     # learned fraction of the total load
        self.run = 0           # consecutive identical samples
        self.run_total = 0.0   # total load when the run started, N
        self.dead = ''         # reason the cell is treated as dead ('' = alive)
        self.missing = 0       # consecutive groups completed without this cell
        self.suspect = None    # a held sample that jumped by more than the spike threshold
        self.seen = False


class RiserSum:
    """
    Total riser load from per-cell samples, one total per sample time.

    A group collects the samples whose stamps are within ``tolerance`` of the group's first
    stamp; it is complete when every live cell has arrived, or when a sample of a newer time (or
    a second sample of a cell) arrives, a missing cell then contributing its last value. The
    total is passed to ``on_total(stamp, total)`` with the group's mean stamp; with every cell
    dead (frozen or silent: :attr:`n_live` 0) nothing is measured and the last measured total
    is passed on.

    Parameters
    ----------
    cells : sequence of str
        Expected cell names; empty = learn them from the data.
    tolerance : float
        Stamp tolerance of one sample time, s.
    weight : float
        Suspended weight W, N (scale of the spike and dead-cell thresholds).
    spike_jump : float
        A jump of a cell by more than ``spike_jump * max(W, |last|)`` in one sample is held; if
        the next sample returns, the held one was a spike and is replaced by the last value.
    dead_samples : int
        A cell repeating the identical value this many times while the total changes by more
        than ``dead_change * W``, or while every other cell repeats too (all frozen: the total
        of live cells' noise never stays constant), or four times as many times in any case (a
        live cell's noise exceeds its quantum), or missing from this many groups, is dead.
    dead_change : float
        See ``dead_samples``.
    on_total : callable
        ``on_total(stamp, total)``.
    on_fault : callable
        ``on_fault(cell, reason, level_is_error, stamp)``.

    """

    def __init__(self, cells: Sequence[str], tolerance: float, weight: float, spike_jump: float,
                 dead_samples: int, dead_change: float,
                 on_total: Callable[[float, float], None],
                 on_fault: Callable[[str, str, bool, float], None]):
        self.learn = not cells
        self.cells = {}
        self.order: List[Cell] = []
        for name in cells:
            self._add_cell(name)
        self.tolerance = tolerance
        self.weight = weight
        self.spike_jump = spike_jump
        self.dead_samples = dead_samples
        self.dead_change = dead_change * weight
        self.on_total = on_total
        self.on_fault = on_fault
        self.gid = 0
        self.t0 = 0.0          # first stamp of the open group, s
        self.tsum = 0.0        # sum of stamps in the open group
        self.n = 0             # samples in the open group
        self.vsum = 0.0        # sum of live cells' tensions in the open group, N
        self.total = 0.0       # last completed total, N
        self.t_done = -math.inf  # stamp of the last completed group, s
        self.t0_done = -math.inf  # first stamp of the last completed group, s
        self.scale = 1.0       # dead-cell compensation factor
        self.n_live = len(self.order)
        self._share_tick = 0

    def _add_cell(self, name: str) -> Cell:
        cell = Cell(name, 0.0)
        self.cells[name] = cell
        self.order.append(cell)
        for c in self.order:
            c.share = 1.0 / len(self.order)
        return cell

    def add(self, cell_name: str, stamp: float, tension: float) -> None:
        """Add one accepted sample of ``cell_name`` (tension in N at ``stamp`` s)."""
        c = self.cells.get(cell_name)
        if c is None:
            if not self.learn or len(self.order) >= MAX_CELLS:
                self.on_fault(cell_name, 'not an expected cell: ignored', False, stamp)
                return
            c = self._add_cell(cell_name)
            self._update_scale()
        if stamp < self.t0_done + self.tolerance and self.n == 0 or \
                self.n and stamp < self.t0 - self.tolerance:
            # its time's total is already out: keep it as the cell's last value only
            c.last = tension
            return
        if self.n and (stamp - self.t0 > self.tolerance or c.gid == self.gid):
            self._complete()
        if not c.seen:
            c.seen = True
            c.last = tension       # (no earlier reading to judge a jump against)
            self._update_scale()
        c.missing = 0
        # single-sample spike guard
        thr = self.spike_jump * max(self.weight, abs(c.last))
        if abs(tension - c.last) > thr:
            if c.suspect is None or abs(tension - c.suspect) > thr:
                c.suspect = tension
                tension = c.last
            else:
                c.suspect = None       # two consecutive samples agree: a real change
        elif c.suspect is not None:
            c.suspect = None
            self.on_fault(c.name, 'single-sample spike replaced by the previous value', False,
                          stamp)
        # dead-cell guard: identical values while the rest of the load changes
        if tension == c.last:
            c.run += 1
            if c.run == 1:
                c.run_total = self.total
            elif c.run >= self.dead_samples and not c.dead and \
                    (abs(self.total - c.run_total) > self.dead_change
                     or c.run >= 4 * self.dead_samples    # a live cell's noise never repeats
                     or all(o.run >= self.dead_samples for o in self.order)):
                self._set_dead(c, f'dead cell: stuck at {tension:.6g} N for {c.run} samples',
                               stamp)
        else:
            c.run = 0
            if c.dead:
                self._set_dead(c, '', stamp)
        c.last = tension
        if self.n == 0:
            self.t0 = stamp
            self.gid += 1
        c.gid = self.gid
        self.n += 1
        self.tsum += stamp
        if not c.dead:
            self.vsum += tension
        if self.n >= len(self.order) and (self.t_done > -math.inf or not self.learn):
            self._complete()        # (while learning, the first group ends on a newer stamp)

    def _set_dead(self, c: Cell, reason: str, stamp: float) -> None:
        c.dead = reason
        if reason:
            self.on_fault(c.name, reason, True, stamp)
        self._update_scale()

    def _update_scale(self) -> None:
        # a cell never seen carries no known share: it is reported, not compensated
        total_share = sum(c.share for c in self.order if c.seen)
        live_share = sum(c.share for c in self.order if c.seen and not c.dead)
        self.n_live = sum(1 for c in self.order if not c.dead)
        self.scale = total_share / live_share if live_share > 0.0 else 1.0

    def _complete(self) -> None:
        gid = self.gid
        vsum = self.vsum
        if self.n < len(self.order):
            for c in self.order:
                if c.gid != gid:
                    if not c.dead:
                        vsum += c.last
                    c.missing += 1
                    if c.missing == self.dead_samples and not c.dead:
                        self._set_dead(c, 'cell silent: no samples' if c.seen else
                                       'cell never published', self.t0)
        stamp = self.tsum / self.n
        self.t0_done = self.t0
        self.n = 0
        self.tsum = 0.0
        self.vsum = 0.0
        if stamp <= self.t_done:
            return
        total = vsum * self.scale if self.n_live else self.total
        self._share_tick += 1
        if self._share_tick >= 8 and self.n_live == len(self.order) and \
                total > 0.5 * self.weight and all(c.run < 3 for c in self.order):
            self._share_tick = 0
            for c in self.order:
                c.share += 0.1 * (c.last / total - c.share)
        self.total = total
        self.t_done = stamp
        self.on_total(stamp, total)

    def flush(self) -> None:
        """Complete the open group now (e.g. before a long gap is reported)."""
        if self.n:
            self._complete()

    def dead_cells(self) -> List[str]:
        """Names of the cells currently treated as dead."""
        return [c.name for c in self.order if c.dead]


class SpeedFusion:
    """
    Fused speed and flight-path angle from the riser load and the lagged airspeed.

    V(t) = V_off + I_g(t) - s I_F(t) + c K(t), with I_g = int g cos(theta) dt and
    I_F = int F_r/m dt integrated at each total load (trapezoid rule), i.e. Eq. 17's tangential
    acceleration a = g cos(theta) - F_r/m. The load scale s absorbs the canopy's share of m (the
    payload alone is pulled by the risers) and the airspeed gain; c K(t) the aerodynamic drag of
    payload and pack before line stretch (t_knee), which no load cell sees: a drag area b0 on a
    slack riser decelerates them as (V / V_knee)^2, so K(t) = -int_t^t_knee (V / V_knee)^2 dt'
    before t_knee (V the measured airspeed) and 0 after, and c is that deceleration at t_knee.
    theta(t) = theta_int(t) + theta_off with d(theta_int)/dt = -g sin(theta)/V (Eq. 19).
    :meth:`anchor` fits V_off, s, c, theta_off and the airspeed sensor's first-order lag tau by
    least squares (s clamped to :attr:`SCALE_RANGE`: m/m_payload >= 1; one robust pass drops
    outlying airspeed samples): the sensor is modelled as y' = (V - y)/tau, so the fused speed
    leads the sensor instead of inheriting its lag. With ``track`` > 0, V_off and theta_off then
    follow each airspeed sample against the same lagged model (time constant ``track`` s).

    Parameters
    ----------
    mass : float
        Suspended mass m, kg.
    history : int
        Load samples kept (ring buffer), enough for the anchor window and the inflation.
    lags : sequence of float
        Candidate sensor lags tau, s (0 = no lag); a single one is the known lag (not fitted).

    """

    #: allowed range of the load scale s
    SCALE_RANGE = (1.0, 1.05)
    #: the load scale until it is fitted: m / m_payload for a canopy of 2 % of m (0.5-4 % in
    #: practice); the sensor lag is fitted with it, which would otherwise trade off against it
    PRIOR_SCALE = 1.02

    def __init__(self, mass: float, history: int = 4096,
                 lags: Sequence[float] = tuple(0.005 * k for k in range(81))):
        self.inv_mass = 1.0 / mass
        self.lags = np.asarray(lags, float)
        self.history = history
        self.t = deque(maxlen=history)       # load sample times, s
        self.ig = deque(maxlen=history)      # I_g(t), m/s
        self.if_ = deque(maxlen=history)     # I_F(t), m/s
        self.f = deque(maxlen=history)       # total riser load, N
        self.th = deque(maxlen=history)      # theta_int(t), rad
        self.yl = deque(maxlen=RECENT)       # y_lag at the last load sample times, m/s
        self.yt = deque(maxlen=RECENT)       # y_th at the same times, rad
        self.at = deque(maxlen=history // 8)  # airspeed sample times, s
        self.av = deque(maxlen=history // 8)  # measured speed, m/s
        self.ath = deque(maxlen=history // 8)  # measured theta, rad
        self.reset()

    def reset(self) -> None:
        """Forget everything (a new drop or a reset)."""
        for d in (self.t, self.ig, self.if_, self.f, self.th, self.yl, self.yt, self.at, self.av,
                  self.ath):
            d.clear()
        self.v_off = None     # None until the first airspeed sample
        self.scale = self.PRIOR_SCALE
        self.slope = 0.0
        self.t_knee = None
        self._knee = None     # (times, K) of the pre-line-stretch drag basis, or None
        self.vector_sensor = False  # the sensor lags each velocity component (else the speed)
        self._lag_fitted = False    # a fit has found the sensor lag
        self._fit_angles = None  # (theta_int at the load times, measured theta) of a fit
        self.th_off = 0.0
        self.lag = float(self.lags[0]) if len(self.lags) == 1 else 0.0
        self.t_last = None
        self.ig_last = 0.0
        self.if_last = 0.0
        self.th_last = 0.0
        self.g_last = 0.0
        self.f_last = 0.0
        self.y_lag = None     # lag-filtered I_g - s I_F: the sensor model without V_off, m/s
        self.y_th = 0.0       # lag-filtered theta_int, rad
        self.track = 0.0      # time constant of the online anchoring, s (0 = batch only)
        self.t_air = None

    @property
    def ready(self) -> bool:
        """Return True once an airspeed sample anchored the speed."""
        return self.v_off is not None

    @property
    def speed(self) -> float:
        """Fused speed at the last load sample, m/s (0 before the first airspeed sample)."""
        if self.v_off is None:
            return 0.0
        return self.v_off + self.ig_last - self.scale * self.if_last

    @property
    def theta(self) -> float:
        """Fused flight-path angle from the vertical at the last load sample, rad."""
        return self.th_last + self.th_off

    @property
    def accel(self) -> float:
        """Load-derived tangential acceleration g cos(theta) - s F_r/m, last sample, m/s^2."""
        return self.g_last - self.scale * self.f_last * self.inv_mass

    def load(self, t: float, f: float) -> None:
        """
        Integrate to the total riser load ``f`` (N) at ``t`` (s), trapezoid rule.

        (a gap in the loads is bridged linearly).
        """
        th = self.th_last + self.th_off
        gc = STANDARD_GRAVITY * math.cos(th)
        if self.t_last is None:
            self.t_last = t
            self.g_last = gc
            self.f_last = f
        dt = t - self.t_last
        if dt > 0.0:
            self.ig_last += 0.5 * (gc + self.g_last) * dt
            self.if_last += 0.5 * (f + self.f_last) * self.inv_mass * dt
            v = self.speed
            if v > 1.0:
                self.th_last -= STANDARD_GRAVITY * math.sin(th) / v * dt
                if self.th_last + self.th_off < 0.0:
                    self.th_last = -self.th_off
            if self.y_lag is not None:     # the sensor model, run online (first-order lag)
                a = 1.0 - math.exp(-dt / self.lag) if self.lag > 0.0 else 1.0
                self.y_lag += a * (self.ig_last - self.scale * self.if_last - self.y_lag)
                self.y_th += a * (self.th_last - self.y_th)
        self.t_last = t
        self.g_last = gc
        self.f_last = f
        self.t.append(t)
        self.ig.append(self.ig_last)
        self.if_.append(self.if_last)
        self.f.append(f)
        self.th.append(self.th_last)
        if self.y_lag is not None:
            self.yl.append(self.y_lag)
            self.yt.append(self.y_th)

    def airspeed(self, t: float, speed: float, theta: float) -> None:
        """
        Record an accepted airspeed sample at ``t`` s.

        Speed m/s, theta rad from the vertical.
        """
        self.at.append(t)
        self.av.append(speed)
        self.ath.append(theta)
        if self.v_off is None:
            self.v_off = speed - self.ig_last + self.scale * self.if_last
            self.th_off = theta - self.th_last
        elif self.track > 0.0 and self.y_lag is not None and self.t_air is not None:
            # online anchoring: V_off and theta_off follow the sensor against the lagged model
            # at the sample's own time (the loads may already be ahead of it)
            k = min(1.0, (t - self.t_air) / self.track)
            self.v_off += k * (speed - self.v_off - self._recent(t, self.yl, self.y_lag))
            self.th_off += k * (theta - self.th_off - self._recent(t, self.yt, self.y_th))
        self.t_air = t

    def speed_at(self, t: float) -> float:
        """
        Fused speed at ``t`` s, m/s.

        Interpolated in the recent load samples, extrapolated from the last one after it.
        """
        if self.v_off is None:
            return 0.0
        if self.t_last is None:
            return self.v_off
        if t >= self.t_last or len(self.t) < 2:
            return self.speed + self.accel * (t - self.t_last)
        return self.v_off + self._recent(t, self.ig, self.ig_last) - \
            self.scale * self._recent(t, self.if_, self.if_last)

    def sensor_at(self, t: float) -> float:
        """
        Return what the lagged airspeed sensor should read at ``t`` s, m/s.

        The fused speed through the fitted sensor lag (the fused speed itself until the lag model
        runs).
        """
        if self.v_off is None or self.y_lag is None:
            return self.speed_at(t)
        return self.v_off + self._recent(t, self.yl, self.y_lag)

    def load_at(self, t: float) -> float:
        """
        Total riser load at ``t`` s, N.

        Interpolated in the recent load samples, after the last one extrapolated with the mean
        slope of the last :data:`SLOPE_SAMPLES`.
        """
        if self.t_last is None or t <= self.t_last or len(self.t) <= SLOPE_SAMPLES:
            return self._recent(t, self.f, self.f_last)
        t0 = self.t[-1 - SLOPE_SAMPLES]
        slope = (self.f_last - self.f[-1 - SLOPE_SAMPLES]) / (self.t_last - t0) \
            if self.t_last > t0 else 0.0
        return self.f_last + slope * (t - self.t_last)

    def _recent(self, t: float, values: deque, current: float) -> float:
        """
        Interpolate ``values`` (aligned with the last load sample times) at ``t`` s.

        Linearly, walking back at most :data:`RECENT` samples (the oldest kept before
        that; ``current`` at or after the last sample).
        """
        times = self.t
        n = min(len(values), len(times))
        if t >= self.t_last or n == 0:
            return current
        t1, v1 = times[-1], values[-1]
        for i in range(2, n + 1):
            t0, v0 = times[-i], values[-i]
            if t0 <= t:
                return v0 + (v1 - v0) * (t - t0) / (t1 - t0) if t1 > t0 else v1
            t1, v1 = t0, v0
        return v1

    def _model(self, t, ig, i_f):
        v = self.v_off + ig - self.scale * i_f
        if self._knee is not None and self.slope:
            v = v + self.slope * np.interp(t, *self._knee, right=0.0)
        return v

    def _knee_basis(self, lt: np.ndarray, t_knee: float, ig: np.ndarray,
                    i_f: np.ndarray) -> Optional[np.ndarray]:
        """
        K(t) at the load sample times ``lt``.

        (see the class docstring), or None when no sample is before ``t_knee``. V is the fused
        speed of the last fit with a knee (the measured airspeed lags it), else the measured
        airspeed.
        """
        before = lt < t_knee
        if not before.any() or len(self.at) < 2:
            return None
        if self._knee is not None and self.t_knee == t_knee:
            speed = np.maximum(self._model(lt, ig, i_f), 1.0)
        else:
            speed = np.interp(lt, tail_array(self.at, None), tail_array(self.av, None))
        v_knee = float(np.interp(t_knee, lt, speed))
        if not v_knee > 0.0:
            return None
        w = (speed / v_knee) ** 2
        w[~before] = 0.0
        cum = cumulative_trapezoid(w, lt, initial=0.0)
        k_at_knee = float(np.interp(t_knee, lt, cum))
        return np.where(before, cum - k_at_knee, 0.0)

    def arrays(self, t_from: float):
        """Load history since ``t_from`` s: times, fused speeds, loads, thetas (numpy arrays)."""
        n = sum(1 for _ in takewhile(t_from.__le__, reversed(self.t)))
        t = tail_array(self.t, n)
        ig, i_f, f, th = (tail_array(d, n) for d in (self.ig, self.if_, self.f, self.th))
        return t, self._model(t, ig, i_f), f, th + self.th_off

    def anchor(self, t_from: float, fit_lag: bool, fit_scale: bool,
               t_knee: Optional[float] = None, min_span: float = 2.0,
               thorough: bool = False) -> Optional[float]:
        """
        Refit the speed model (and tau when ``fit_lag``) to the airspeed since ``t_from`` s.

        Parameters
        ----------
        t_from : float
            Start of the fit window, s.
        fit_lag : bool
            Also fit tau on the candidate grid (only if the load integral spans at least
            ``min_span`` m/s in the window, otherwise the lag is not observable).
        fit_scale : bool
            Also fit the load scale s (same observability condition).
        t_knee : float, optional
            Fit the pre-line-stretch slope c before this time (line stretch, or now while
            waiting); None keeps c = 0 and drops the term.
        min_span : float
            See ``fit_lag``, m/s.
        thorough : bool
            With ``fit_lag``: also choose between the lagged-speed and lagged-vector sensor
            models and rebuild the pre-line-stretch basis from the first fit's speed (the fits
            an estimate is made from; the routine ones keep the last choice).

        Returns
        -------
        float or None
            RMS residual of the airspeed against the lagged fused speed, m/s (None if too few
            samples).

        """
        if self.v_off is None or len(self.t) < 4:
            return None
        at = tail_array(self.at, None)
        k = int(np.searchsorted(at, t_from))
        at = at[k:]
        if len(at) < 4:
            return None
        n_a = len(at)
        av, ath = tail_array(self.av, n_a), tail_array(self.ath, n_a)
        lt = tail_array(self.t, None)
        j = max(int(np.searchsorted(lt, at[0] - 0.05)) - 1, 0)
        n_l = len(lt) - j
        lt = lt[j:]
        if n_l < 4 or lt[-1] < at[0]:
            return None
        ig, i_f = tail_array(self.ig, n_l), tail_array(self.if_, n_l)
        lth = tail_array(self.th, n_l)
        use = at <= lt[-1]
        at, av, ath = at[use], av[use], ath[use]
        if len(at) < 4:
            return None
        dt = (lt[-1] - lt[0]) / (n_l - 1)
        observable = float(np.ptp(i_f)) >= min_span
        lags = self.lags if fit_lag and observable else np.asarray([self.lag])
        fit_scale = fit_scale and observable
        thorough = thorough and fit_lag and observable
        if thorough and self._lag_fitted:
            # an earlier fit found the lag: search its neighbourhood only
            near = np.abs(lags - self.lag) <= THOROUGH_LAG_WINDOW
            if near.sum() >= 3:
                lags = lags[near]
        for n_pass in range(KNEE_PASSES if thorough else 1):
            if n_pass:
                ig, lth = self._reintegrate_path(lt=lt, ig=ig, i_f=i_f, lth=lth, at=at,
                                                 ath=ath, dt=dt)
            best = self._fit_all(t_knee=t_knee, lags=lags, at=at, av=av, ath=ath, lt=lt, ig=ig,
                                 i_f=i_f, lth=lth, dt=dt, compare_models=thorough and n_pass == 0,
                                 fit_scale=fit_scale)
        sse, tau, (self.v_off, self.scale, self.slope), resid, keep, knee = best
        if keep is not None:
            at, av, ath = at[keep], av[keep], ath[keep]
        if thorough:
            # the speed offset from the latest samples alone: a sensor gain or offset error
            # fitted at the high speeds of the whole window would be a large share of the low
            # speed now (the load integral carries the speed the rest of the way)
            recent = at >= at[-1] - LOCAL_ANCHOR
            if recent.sum() >= LOCAL_SAMPLES:
                self.v_off += float(np.mean(resid[recent]))
        if len(lags) > 1:
            self.lag = float(tau)
            self._lag_fitted = True
        self.t_knee = t_knee
        self._knee = None if knee is None else (lt, knee)
        yth = uniform_lag_filter(lth, self.lag, dt)
        self.th_off = float(np.mean(ath - np.interp(at, lt, yth)))
        x = ig - self.scale * i_f + (self.slope * knee if knee is not None else 0.0)
        y = uniform_lag_filter(x, self.lag, dt)
        self.y_lag = float(y[-1])
        self.y_th = float(yth[-1])
        self.yl.clear()
        self.yl.extend(y[-RECENT:].tolist())
        self.yt.clear()
        self.yt.extend(yth[-RECENT:].tolist())
        return math.sqrt(sse / len(at))

    def _reintegrate_path(self, *, lt, ig, i_f, lth, at, ath, dt):
        """
        Integrate the flight-path angle and the gravity integral again with the fitted speed.

        Over the fit window, with the speed of the last fit; they are stored as
        ``(I_g, theta_int)`` at ``lt``.

        Online, theta (Eq. 19) is integrated with the speed known at each sample, which before
        the sensor lag is fitted is the lagged sensor's (too high in a deceleration: the path
        turns too slowly, and g cos(theta) comes out low by up to a few per cent of g, which the
        load integral carries to V_i). Eq. 19 with V known integrates in closed form,
        tan(theta/2) = tan(theta_0/2) exp(-int g/V dt); theta_0 is set by
        :data:`GAUSS_NEWTON_STEPS` Gauss-Newton steps on the measured angles through the sensor
        lag (d theta / d theta_0 = sin(theta) / sin(theta_0)).
        """
        speed = np.maximum(self._model(lt, ig, i_f), 1.0)
        decay = np.exp(-STANDARD_GRAVITY * cumulative_trapezoid(1.0 / speed, lt, initial=0.0))

        def path_angle(theta0):
            return 2.0 * np.arctan(math.tan(0.5 * min(max(theta0, 1e-6), math.pi - 1e-6))
                                   * decay)

        theta0 = float(lth[0] + self.th_off)
        for _ in range(GAUSS_NEWTON_STEPS):
            theta = path_angle(theta0)
            sens = np.sin(theta) / max(math.sin(theta0), 1e-6)
            lagged = uniform_lag_filter(np.vstack([theta, sens]), self.lag, dt)
            y, jac = (np.interp(at, lt, row) for row in lagged)
            den = float(np.dot(jac, jac))
            if not den > 0.0:
                break
            theta0 += float(np.dot(jac, ath - y)) / den
        theta = path_angle(theta0)
        ig_new = ig[0] + cumulative_trapezoid(STANDARD_GRAVITY * np.cos(theta), lt, initial=0.0)
        lth_new = theta - self.th_off
        n = len(lt)
        for d, values in ((self.ig, ig_new), (self.th, lth_new)):
            keep = list(islice(d, 0, len(d) - n))
            d.clear()
            d.extend(keep)
            d.extend(values.tolist())
        self.ig_last = float(ig_new[-1])
        self.th_last = float(lth_new[-1])
        return ig_new, lth_new

    def _fit_all(self, *, t_knee, lags, at, av, ath, lt, ig, i_f, lth, dt, compare_models,
                 fit_scale):
        """
        One fit of the speed model.

        (both sensor models when ``compare_models``), with its robust pass: ``(sse, tau, (V_off, s,
        c), residuals, kept samples or None, knee basis)``; sets the model's parameters so that a
        further pass rebuilds the knee basis from them.
        """
        knee = None if t_knee is None else self._knee_basis(lt, t_knee, ig, i_f)
        if knee is not None and not knee.any():
            knee = None
        self._fit_angles = (lth, ath)
        if compare_models and len(lags) > 1:
            # which sensor model: a lagged speed or a lagged velocity vector (the better fit)
            fits = []
            for vector in (False, True):
                self.vector_sensor = vector
                fits.append(self._fit_lags(lags, at, av, lt, ig, i_f, knee, dt, fit_scale,
                                           None))
            self.vector_sensor = fits[1][0] < fits[0][0]
            best = fits[int(self.vector_sensor)]
        else:
            best = self._fit_lags(lags, at, av, lt, ig, i_f, knee, dt, fit_scale, None)
        # one robust pass: drop airspeed samples far off the best fit (spikes, faults), refit
        keep = robust_inliers(best[3], centre=0.0)
        if not keep.all() and keep.sum() >= 4:
            best = self._fit_lags(lags, at, av, lt, ig, i_f, knee, dt, fit_scale, keep)
        else:
            keep = None
        self.v_off, self.scale, self.slope = best[2]
        self.lag = float(best[1]) if len(lags) > 1 else self.lag
        self.t_knee = t_knee
        self._knee = None if knee is None else (lt, knee)
        return best + (keep, knee)

    def _fit_lags(self, lags, at, av, lt, ig, i_f, knee, dt, fit_scale, keep):
        """
        Return the best fit over the candidate lags.

        (see :meth:`_fit_lag_grid`), searched coarse to fine: every :data:`COARSE_STEP`-th
        candidate, then the candidates around the best of those (the fit error is smooth in tau),
        then between the grid's lags.
        """
        step = COARSE_STEP
        if len(lags) <= 2 * step:
            return self._fit_lag_grid(lags, at, av, lt, ig, i_f, knee, dt, fit_scale, keep)
        coarse = np.unique(np.append(lags[::step], lags[-1]))
        best = self._fit_lag_grid(coarse, at, av, lt, ig, i_f, knee, dt, fit_scale, keep)
        i = int(np.searchsorted(lags, best[1]))
        fine = np.setdiff1d(lags[max(i - step + 1, 0):i + step], coarse)
        if len(fine):
            near = self._fit_lag_grid(fine, at, av, lt, ig, i_f, knee, dt, fit_scale, keep)
            if near[0] < best[0] or (near[0] == best[0] and near[1] < best[1]):
                best = near
        # between the grid's lags: the vertex of the parabola through the best and its
        # neighbours (a few ms of lag are a few per cent of speed in a fast deceleration)
        h = float(lags[1] - lags[0])
        tau = best[1]
        if tau - h >= 0.0:
            sides = [self._fit_lag_grid(np.array([x]), at, av, lt, ig, i_f, knee, dt,
                                        fit_scale, keep)[0] for x in (tau - h, tau + h)]
            curvature = sides[0] - 2.0 * best[0] + sides[1]
            if curvature > 0.0:
                vertex = tau + 0.5 * h * (sides[0] - sides[1]) / curvature
                refined = self._fit_lag_grid(np.array([vertex]), at, av, lt, ig, i_f, knee,
                                             dt, fit_scale, keep)
                if refined[0] < best[0]:
                    best = refined
        return best

    def _fit_lag_grid(self, lags, at, av, lt, ig, i_f, knee, dt, fit_scale, keep):
        """
        Least squares of the lagged speed model for every candidate lag at once.

        The best ``(sse, tau, (V_off, s, c), residuals)``; ``keep`` selects the airspeed samples
        (None = all). A fitted s outside :attr:`SCALE_RANGE` is clamped and the rest refitted.

        For each tau the sensor model av = V_off + L(I_g) - s L(I_F) + c L(knee) (L: the lag
        filter, linear and exact on constants) is linear in (V_off, c, s); the normal equations
        of all the lags are solved together (a few columns, well conditioned in float64). With
        :attr:`vector_sensor` the sensor lags each velocity component instead (a sensor of the
        velocity vector while the flight path turns reads less than the lagged speed): the
        measured speed is divided by |L(V u)| / L(V), u the unit vector along the path, from the
        current speed model (the ratio depends on the path's rotation, not on its offset).
        """
        if keep is not None:
            at, av = at[keep], av[keep]
        signals = np.vstack([ig, i_f] if knee is None else [ig, i_f, knee])
        # linear interpolation at the airspeed times, the same for every lag
        j = np.clip(np.searchsorted(lt, at, side='right') - 1, 0, len(lt) - 2)
        w = np.clip((at - lt[j]) / (lt[j + 1] - lt[j]), 0.0, 1.0)
        sampled = np.empty((len(lags), len(signals), len(at)))
        observed = np.empty((len(lags), len(at)))
        if self.vector_sensor:
            theta = self._fit_angles[0]
            speed = np.maximum(self._model(lt, ig, i_f), 1.0)
            path = np.vstack([speed * np.sin(theta), speed * np.cos(theta), speed])
        for k, tau in enumerate(lags):
            y = uniform_lag_filter(signals, tau, dt)
            sampled[k] = y[:, j] * (1.0 - w) + y[:, j + 1] * w
            if self.vector_sensor:
                lagged = uniform_lag_filter(path, tau, dt)
                ratio = np.hypot(lagged[0], lagged[1]) / lagged[2]
                observed[k] = av / (ratio[j] * (1.0 - w) + ratio[j + 1] * w)
            else:
                observed[k] = av
        base = observed - sampled[:, 0]                   # (lags, samples)
        lf = sampled[:, 1]
        cols = [np.ones_like(base)] + ([] if knee is None else [sampled[:, 2]])
        lo, hi = self.SCALE_RANGE
        scale = np.full(len(lags), float(self.scale))
        if fit_scale:
            coef, _ = _solve(cols + [-lf], base, prior=(self.PRIOR_SCALE, SCALE_PRIOR_WEIGHT))
            scale = np.clip(coef[:, -1], lo, hi)
        coef, resid = _solve(cols, base + scale[:, None] * lf)
        sse = np.einsum('ij,ij->i', resid, resid)
        if fit_scale:
            sse = sse + SCALE_PRIOR_WEIGHT * (scale - self.PRIOR_SCALE) ** 2
        k = int(np.argmin(sse))
        return (float(sse[k]), float(lags[k]),
                (float(coef[k, 0]), float(scale[k]),
                 float(coef[k, 1]) if knee is not None else 0.0), resid[k])


def _solve(columns, y, prior=None):
    """
    Least squares y ~ sum_c coef_c columns_c, per row.

    (one problem per candidate lag), by the normal equations: (coef of shape (rows, columns),
    residuals of the shape of ``y``).

    ``prior`` = (value, weight) adds the penalty weight * (coef_last - value)^2 (a Gaussian
    prior on the last coefficient, weight = residual variance / prior variance).
    """
    x = np.stack(columns, axis=-1)                        # (rows, samples, columns)
    gram = np.einsum('rsi,rsj->rij', x, x)
    rhs = np.einsum('rsi,rs->ri', x, y)
    if prior is not None:
        value, weight = prior
        gram[:, -1, -1] += weight
        rhs[:, -1] += weight * value
    coef = np.linalg.solve(gram, rhs[..., None])[..., 0]
    return coef, y - np.einsum('rsi,ri->rs', x, coef)


def robust_inliers(residual: np.ndarray, *, centre: Optional[float] = None) -> np.ndarray:
    """
    Return the mask of the airspeed samples near a speed fit: faults and spikes out.

    Near is within :data:`OUTLIER_MADS` scaled median absolute deviations (the MAD about the
    residuals' median, times :data:`MAD_TO_SIGMA`) of ``centre``, and at least
    :data:`OUTLIER_FLOOR`.

    Parameters
    ----------
    residual : numpy.ndarray
        Airspeed minus the fitted sensor model, m/s.
    centre : float, optional
        Residual the distances are taken from, m/s: 0 for a fit with its own offset; the
        residuals' median when None.

    Returns
    -------
    numpy.ndarray of bool

    """
    median = float(np.median(residual))
    spread = MAD_TO_SIGMA * float(np.median(np.abs(residual - median)))
    centre = median if centre is None else centre
    return np.abs(residual - centre) <= max(OUTLIER_MADS * spread, OUTLIER_FLOOR)


def tail_array(d: deque, n: Optional[int]) -> np.ndarray:
    """Return the last ``n`` items of deque ``d`` (all if None) as a float array."""
    if n is None or n >= len(d):
        return np.fromiter(d, float, len(d))
    out = np.fromiter(islice(reversed(d), n), float, n)
    return out[::-1]


def uniform_lag_filter(x: np.ndarray, tau: float, dt: float) -> np.ndarray:
    """
    First-order lag y' = (x - y)/tau on a uniform grid of step ``dt``, at rest at x[0].

    (along the last axis of ``x``: one signal per row).

    The exact recursion y[n] = r y[n-1] + (1 - r) x[n], r = exp(-dt/tau).
    """
    if tau <= 0.0 or x.shape[-1] == 0:
        return x
    r = math.exp(-dt / tau)
    zi = r * x[..., :1]
    return lfilter([1.0 - r], [1.0, -r], x, axis=-1, zi=zi)[0]
