"""
The opening load predicted during the inflation: peak total riser load, its time and 1 sigma.

From line stretch (tau = 0) to the end of inflation t_fill the drag area follows Eq. 18,
S C = b0 + b1 tau^6, and the riser carries the drag (Eq. 17: F_r = 1/2 rho S C V^2, with
m dV/dt = W cos(theta) - F_r and Eq. 19 for theta). :class:`OpeningPredictor` takes the
measured total riser load and the fused payload speed sample by sample and, at each
:meth:`~OpeningPredictor.predict`:

1. rebuilds the speed history from the loads (Eq. 17 integrated, anchored on the latest fused
   speed: the fusion's re-anchoring moves its earlier values by whole m/s);
2. spans the hypotheses: fill times t_fill = n D / V(0) over the fill constant's prior
   :data:`FILL_CONSTANT_RANGE` (:data:`HYPOTHESES` values of n, uniform), each with the t^6
   law's origin at one of :data:`ORIGIN_SHIFTS` after the detected line stretch (detection
   error, the riser's lag);
3. fits b0, b1 to the load since :data:`FIT_FROM` of the time so far (the riser's transient
   after line stretch left out) for each (linear least squares: with the speed history,
   F_r = q (b0 + b1 min(tau, t_fill)^6), q = 1/2 rho V^2; a hypothesis whose inflation ended
   before now is judged by the samples after its t_fill, one that ended before the fitted
   samples is dropped: it holds the drag area constant where the gate saw it grow);
4. weights each by its fit residual (Gaussian, the noise level from the best fit, samples
   counted once per :data:`CORRELATION_TIME`) and by the prior of the drag area it implies,
   S C_f = b0 + b1 t_fill^6: C_init = S C_f / S uniform over :data:`C_INIT_RATIO_RANGE` times
   C_D^steady, with the Jacobian dS C_f / db1 = t_fill^6 (the posterior of n under uniform
   priors of n and C_init);
5. integrates Eqs. 17-19 forward from the state now to each end of inflation (vectorised over
   the hypotheses, :meth:`OpeningPredictor._ahead`) and takes the larger of the load measured
   so far (a peak already passed, or the snatch at line stretch) and the one predicted ahead;
6. returns the weighted mean and sigma of the peak (the spread of the hypotheses, plus the
   fitted growth's own relative sigma and a floor of :data:`MODEL_SIGMA` for what Eqs. 17-18
   leave out: flutter, the riser's stretch, the canopy's own mass), of its time and of the
   end of inflation.

Nothing is predicted before the fitted drag area has grown by :data:`MIN_GROWTH` b0 with that
growth known within :data:`MAX_GROWTH_SIGMA`. At most :data:`MAX_FIT_SAMPLES` samples (evenly
strided) enter a prediction, so its cost does not grow with the inflation's length.

After t_fill Eq. 20 adds the air mass rho v_chute to the canopy and the drag law of Eq. 9
decelerates it at constant or shrinking drag area: the load falls, so the opening peak is the
largest load up to t_fill. Times are on the inputs' clock (s); everything is SI.
"""
import math
from collections import deque
from typing import NamedTuple, Optional, Tuple

import numpy as np

from ..drop import STANDARD_GRAVITY, DropParameters
from ..events import ERROR, OK, DiagnosticStatus
from .phases import INFLATION

#: the fit starts at this share of the time since line stretch (the riser's transient after
#: line stretch is left out)
FIT_FROM = 0.4
#: shifts of the t^6 law's origin after the detected line stretch, shares of the time since
#: it (the detection's error, the riser's lag), uniform prior
ORIGIN_SHIFTS = np.array([0.0, 0.05, 0.1])
#: prior of the fill constant n = t_fill V(0) / D (uniform)
FILL_CONSTANT_RANGE = (3.0, 14.0)
#: prior of C_init / C_D^steady = S C_f / (S C_D^steady) (uniform)
C_INIT_RATIO_RANGE = (0.9, 3.5)
#: relative width of the soft edges of the C_init prior (log-normal fall-off beyond the range)
PRIOR_EDGE = 0.05
#: fill-time hypotheses spanning :data:`FILL_CONSTANT_RANGE`
HYPOTHESES = 23
#: points of the forward integration grid from now to each hypothesis' t_fill
GRID = 12
#: the residuals' correlation time (flutter, the riser's oscillation): one independent sample
#: per this many s in the residual weighting, s
CORRELATION_TIME = 0.004
#: relative 1 sigma of the peak that Eqs. 17-18 leave out (flutter, riser stretch, canopy mass)
MODEL_SIGMA = 0.03
#: z of the limit-load alarm's one-sided 95 % bound of the predicted peak
ALARM_Z = 1.645
#: the fit and the speed history use at most this many samples, evenly strided
MAX_FIT_SAMPLES = 100
#: a prediction needs this many load samples after line stretch ...
MIN_SAMPLES = 12
#: ... the fitted drag area grown by this many times b0 (the t^6 growth seen) ...
MIN_GROWTH = 1.0
#: ... and that growth known within this relative 1 sigma (it adds to the peak's sigma)
MAX_GROWTH_SIGMA = 0.05
#: input time between two predictions during the inflation, s
OPENING_PERIOD = 0.01
#: total riser loads kept for the prediction that starts at line stretch (its detection comes
#: after the line stretch it places)
RECENT_SAMPLES = 4096
#: most alarms kept (one per drop)
MAX_ALARMS = 1000
#: name of the opening status in ``/diagnostics``
OPENING_STATUS = 'decel_drag: opening'
#: labels of ``/decel_drag/opening``, one value each
OPENING_FIELDS = ('peak_riser_load', 'peak_time', 'peak_riser_load_std', 't_inflation_end')


class OpeningPrediction(NamedTuple):
    """
    The predicted opening (SI units, times on the inputs' clock).

    Attributes
    ----------
    stamp : float
        Input time of the last load sample used, s.
    peak_riser_load, peak_time, peak_riser_load_std : float
        Mean predicted peak total riser load (N), its time (s) and the peak's 1 sigma (N).
    t_inflation_end : float
        Mean predicted end of inflation t_line_stretch + t_fill, s.
    b0, b1 : float
        Eq. 18 fit of the most probable hypothesis, m^2 and m^2/s^6.

    """

    stamp: float
    peak_riser_load: float
    peak_time: float
    peak_riser_load_std: float
    t_inflation_end: float
    b0: float
    b1: float

    @property
    def values(self) -> Tuple[float, float, float, float]:
        """Return the :data:`OPENING_FIELDS` values."""
        return (self.peak_riser_load, self.peak_time, self.peak_riser_load_std,
                self.t_inflation_end)

    def bound(self, z: float = ALARM_Z) -> float:
        """Return the peak's one-sided bound mean + z sigma, N (95 % for the default z)."""
        return self.peak_riser_load + z * self.peak_riser_load_std


class OpeningPredictor:
    """
    Predicts the opening load from the inflation so far (see the module docstring).

    Parameters
    ----------
    drop : DropParameters
        m, S, D, C_D^steady, rho.
    t_line_stretch : float
        Line stretch on the inputs' clock, s.
    theta0 : float
        Flight-path angle from the vertical at line stretch, rad.
    gravity : float, optional
        g, m/s^2.

    """

    def __init__(self, drop: DropParameters, t_line_stretch: float, theta0: float,
                 gravity: float = STANDARD_GRAVITY):
        if not (math.isfinite(t_line_stretch) and 0.0 <= theta0 < math.pi):
            raise ValueError(f't_line_stretch={t_line_stretch!r} s must be finite and '
                             f'theta0={theta0!r} rad in [0, pi)')
        self.drop, self.t_line_stretch, self.gravity = drop, float(t_line_stretch), gravity
        self._theta = float(theta0)
        # rows: stamp (s), load (N), fused speed (m/s), cos(theta)
        self._data = np.empty((4, 256))
        self._count = 0
        self._last = -math.inf
        self._peak = (-math.inf, math.nan)   # the largest load so far (N) and its stamp (s)
        n = np.linspace(*FILL_CONSTANT_RANGE, int(HYPOTHESES))
        # the hypotheses (origin shift, fill constant), flattened
        self._n = np.tile(n, len(ORIGIN_SHIFTS))
        self._shift = np.repeat(ORIGIN_SHIFTS, len(n))
        self._s_idx = np.repeat(np.arange(len(ORIGIN_SHIFTS)), len(n))
        self._log_jacobian = 6.0 * np.log(self._n)   # t_fill^6 up to a constant factor
        self._grid = np.linspace(0.0, 1.0, int(GRID))

    def add(self, stamp: float, load: float, speed: float) -> None:
        """
        One total riser load (N) at ``stamp`` (s) with the fused payload speed (m/s).

        Samples before line stretch, out of order or not finite are ignored. Eq. 19 carries theta
        along.
        """
        if not (stamp >= self.t_line_stretch and stamp > self._last and -math.inf < load < math.inf
                and 0.0 < speed < math.inf):
            return
        if self._count:
            self._theta -= self.gravity * math.sin(self._theta) / speed * (stamp - self._last)
        if self._count == self._data.shape[1]:
            self._data = np.concatenate((self._data, np.empty_like(self._data)), axis=1)
        self._data[:, self._count] = stamp, load, speed, math.cos(self._theta)
        self._count += 1
        self._last = stamp
        if load > self._peak[0]:
            self._peak = (load, stamp)

    @property
    def samples(self) -> int:
        """Load samples taken since line stretch."""
        return self._count

    def predict(self) -> Optional[OpeningPrediction]:
        """
        Return the prediction from the samples so far, or None.

        None while they do not determine one (fewer than :data:`MIN_SAMPLES`, no t^6 growth of
        :data:`MIN_GROWTH` b0 yet, or a non-finite result).
        """
        count = self._count
        if count < MIN_SAMPLES:
            return None
        drop, g = self.drop, self.gravity
        m, rho = drop.payload_mass, drop.air_density
        stride = -(-count // MAX_FIT_SAMPLES)   # (the newest sample always among them)
        stamps, load, fused, cos_theta = self._data[:, count - 1::-stride][:, ::-1]
        tau = stamps - self.t_line_stretch
        now = float(tau[-1])
        if not now > 0.0:
            return None
        # the speed history from the loads (Eq. 17, m dV/dt = W cos(theta) - F_r), anchored on
        # the latest fused speed (the fusion's re-anchoring moves its earlier values)
        accel = g * cos_theta - load / m
        gained = np.concatenate(([0.0], np.cumsum(0.5 * np.diff(tau) * (accel[1:] + accel[:-1]))))
        v = fused[-1] + gained - gained[-1]
        if not v.min() > 0.0:
            return None
        q = 0.5 * rho * v * v
        fit = (tau >= FIT_FROM * now).astype(float)
        qq, qf = fit * q * q, fit * q * load
        # the gate first, on the unshifted t^6 law still growing (tau scaled by now)
        x6 = (tau / now) ** 6
        a00, a01, a11 = float(qq.sum()), float(qq @ x6), float(qq @ (x6 * x6))
        y0, y1, ff = float(qf.sum()), float(qf @ x6), float(fit @ (load * load))
        det = a00 * a11 - a01 * a01
        if not det > 0.0:
            return None
        b0, c1 = (a11 * y0 - a01 * y1) / det, (a00 * y1 - a01 * y0) / det
        used = float(fit.sum())
        n_eff = min(used, max((1.0 - FIT_FROM) * now / CORRELATION_TIME, 2.0))
        sigma2 = max(ff - b0 * y0 - c1 * y1, 1e-12 * y0 * y0 / a00) / used
        growth_sigma = math.sqrt(sigma2 * used / n_eff * a00 / det) / c1 if c1 > 0.0 \
            else math.inf
        if not (c1 >= MIN_GROWTH * b0 and growth_sigma <= MAX_GROWTH_SIGMA):
            return None
        # the hypotheses: S C = b0 + b1 min(tau - shift, t_fill)^6 after the shifted origin;
        # the normal equations from sums over the samples, split at each end of inflation
        # already passed (cumulative sums, only when some hypothesis has ended)
        shift, s_idx = self._shift * now, self._s_idx
        t_fill = self._n * (drop.canopy_diameter / v[0])
        x6 = (np.maximum(tau[None, :] - ORIGIN_SHIFTS[:, None] * now, 0.0) / now) ** 6
        a01, a11, y1 = (x6 @ qq)[s_idx], ((x6 * x6) @ qq)[s_idx], (x6 @ qf)[s_idx]
        ended = np.flatnonzero(shift + t_fill < now)
        if len(ended):
            k6 = (t_fill[ended] / now) ** 6
            sums = np.cumsum(np.stack((np.broadcast_to(qq, x6.shape), qq * x6, qq * x6 * x6,
                                       np.broadcast_to(qf, x6.shape), qf * x6), axis=1), axis=2)
            j = np.searchsorted(tau, shift[ended] + t_fill[ended], side='right')
            upto = np.where(j > 0, sums[s_idx[ended], :, np.maximum(j - 1, 0)].T, 0.0)
            after_qq, after_qf = a00 - upto[0], y0 - upto[3]
            a01[ended] = upto[1] + k6 * after_qq
            a11[ended] = upto[2] + k6 * k6 * after_qq
            y1[ended] = upto[4] + k6 * after_qf
        det = a00 * a11 - a01 * a01
        with np.errstate(divide='ignore', invalid='ignore'):
            b0 = (a11 * y0 - a01 * y1) / det
            c1 = (a00 * y1 - a01 * y0) / det
            rss = ff - b0 * y0 - c1 * y1
            # an inflation ended before the fitted samples holds the drag area constant over
            # them: b0 and b1 are not separable (and the gate saw it grow there)
            ok = (b0 > 0.0) & (c1 >= 0.0) & (det > 0.0) & (shift + t_fill > FIT_FROM * now)
            b1 = c1 / now ** 6
            # weights: residual likelihood (the noise level of the gate's fit) x C_init prior
            # x Jacobian t_fill^6
            ratio = (b0 + b1 * t_fill ** 6) / (drop.canopy_area * drop.cd_steady)
            log_r = np.log(np.where(ok & (ratio > 0.0), ratio, 1.0))
        lo, hi = math.log(C_INIT_RATIO_RANGE[0]), math.log(C_INIT_RATIO_RANGE[1])
        edge = (log_r - np.minimum(np.maximum(log_r, lo), hi)) / PRIOR_EDGE
        log_w = np.where(ok, -0.5 * (rss * (n_eff / used / sigma2) + edge * edge)
                         + self._log_jacobian, -np.inf)
        if not log_w.max() > -np.inf:
            return None
        w = np.exp(log_w - log_w.max())
        keep = w > 1e-6 * w.max()
        w, b0, b1, t_fill, shift = (a[keep] for a in (w, b0, b1, t_fill, shift))
        w /= w.sum()
        end = shift + t_fill
        # the peak: the largest load measured so far, or the largest predicted ahead
        peak = np.full(len(w), self._peak[0])
        t_peak = np.full(len(w), self._peak[1] - self.t_line_stretch)
        ahead = end > now
        if ahead.any():
            fp, tp = self._ahead(b0[ahead], b1[ahead], shift[ahead], end[ahead], now,
                                 float(v[-1]), m, rho, g)
            later = fp > peak[ahead]
            peak[ahead] = np.where(later, fp, peak[ahead])
            t_peak[ahead] = np.where(later, tp, t_peak[ahead])
        mean = float(w @ peak)
        spread = float(w @ (peak - mean) ** 2)
        std = math.sqrt(spread + ((MODEL_SIGMA + growth_sigma) * mean) ** 2)
        t_ls = self.t_line_stretch
        top = int(np.argmax(w))
        out = OpeningPrediction(stamp=float(stamps[-1]), peak_riser_load=mean,
                                peak_time=t_ls + float(w @ t_peak), peak_riser_load_std=std,
                                t_inflation_end=t_ls + float(w @ end), b0=float(b0[top]),
                                b1=float(b1[top]))
        if not (all(math.isfinite(x) for x in out) and mean > 0.0):
            return None
        return out

    def _ahead(self, b0, b1, shift, end, now, v_now, m, rho, g):
        """
        Return the peak load (N) and its time (s after line stretch) of each hypothesis.

        From ``now`` to each ``end`` of inflation (S C = b0 + b1 (tau - shift)^6), vectorised
        over the hypotheses.

        Eqs. 17-19 on a :data:`GRID` point grid, for u = 1/V: du/dtau = k - g cos(theta) u^2
        with k = rho S C / (2 m) integrated exactly (trapezoid of the known drag area) and
        gravity semi-implicitly, u' = (u + dK) / (1 + h g cos(theta) u): positive and stable
        however long the step, with the equilibrium of drag and weight exact; theta by Eq. 19.
        """
        x = self._grid
        tau = now + (end - now)[:, None] * x[None, :]
        h = (end - now) / (len(x) - 1)
        area = b0[:, None] + b1[:, None] * (tau - shift[:, None]) ** 6
        k = 0.5 * rho / m * area
        gained = 0.5 * h[:, None] * (k[:, 1:] + k[:, :-1])
        u = np.empty_like(k)
        u[:, 0] = 1.0 / v_now
        theta = np.full(len(h), self._theta)
        gh = g * h
        for i in range(len(x) - 1):
            ui = u[:, i]
            u[:, i + 1] = (ui + gained[:, i]) / (1.0 + gh * np.cos(theta) * ui)
            theta -= gh * np.sin(theta) * ui
        load = 0.5 * rho * area / (u * u)
        i = np.argmax(load, axis=1)
        rows = np.arange(len(i))
        return load[rows, i], tau[rows, i]


class OpeningOutput(NamedTuple):
    """Return ``/decel_drag/opening``: a prediction's :data:`OPENING_FIELDS` at ``stamp`` s."""

    stamp: float
    values: Tuple[float, float, float, float]


class OpeningWatch:
    """
    Run an :class:`OpeningPredictor` through each drop's inflation; raise the limit-load alarm.

    The predictor runs from line stretch to the end of inflation; the alarm is the
    ``decel_drag: opening`` status.

    Fed every total riser load (:meth:`observe`) and the airspeed's direction
    (:meth:`note_airspeed`, for theta at line stretch); every :data:`OPENING_PERIOD` s of
    input time during the inflation (the estimator's phase) it predicts and queues an
    :class:`OpeningOutput` (:meth:`take`). The alarm is the 95 % bound of the predicted peak
    (mean + 1.645 sigma) above ``limit``; a change of its level queues a diagnostics at once.

    Parameters
    ----------
    drop : DropParameters
        The drop's constants.
    estimate : callable
        ``estimate() -> events.Estimate``: the estimator's current estimate (phase, line
        stretch, checks).
    limit : float or None
        ``riser_limit_load``, N (None: no alarm).
    max_load : float
        A predicted peak whose 95 % bound is above this (N) is withheld as absurd.

    """

    def __init__(self, drop: DropParameters, estimate, limit: Optional[float] = None,
                 max_load: float = math.inf):
        self.drop, self._estimate, self.limit, self.max_load = drop, estimate, limit, max_load
        self._recent = deque(maxlen=RECENT_SAMPLES)
        self._next = -math.inf
        self._theta = None
        self._outputs: list = []
        self._level_changed = False
        #: (t_line_stretch, stamp) of each drop's first alarm, s
        self.alarms: list = []
        self._new_drop(None)

    def _new_drop(self, t_line_stretch: Optional[float]) -> None:
        self._t_ls = t_line_stretch
        self._predictor: Optional[OpeningPredictor] = None
        self._done = False
        self.last: Optional[OpeningPrediction] = None
        self.alarm_stamp: Optional[float] = None
        self._alarm = False
        self._why = 'waiting for line stretch' if t_line_stretch is None else \
            'inflating: no prediction yet (too few samples or no t^6 growth seen)'
        self.measured_peak = 0.0

    def note_airspeed(self, vx: float, vy: float, vz: float) -> None:
        """Note the latest airspeed vector (m/s, z up): its flight-path angle from the vertical."""
        theta = math.atan2(math.sqrt(vx * vx + vy * vy), -vz)
        if 0.0 <= theta < math.pi:
            self._theta = theta

    def observe(self, stamp: float, load: float, speed: float) -> None:
        """One total riser load (N) at ``stamp`` (s) with the fused speed (m/s, NaN if unknown)."""
        self._recent.append((stamp, load, speed))
        predictor = self._predictor
        if predictor is not None:
            predictor.add(stamp, load, speed)
            if load > self.measured_peak and load < math.inf:
                self.measured_peak = load
        if stamp >= self._next:
            self._tick(stamp)

    def _tick(self, stamp: float) -> None:
        self._next = stamp + OPENING_PERIOD
        est = self._estimate()
        t_ls = est.t_line_stretch
        if t_ls != self._t_ls:
            self._new_drop(t_ls)
        if t_ls is None or self._done:
            return
        if est.phase != INFLATION:
            self._predictor, self._done = None, True
            if self.last is None:
                self._why = 'inflation ended before a prediction'
            return
        if est.checks.get('line_stretch') == 'warn':
            self._why = 'joined after line stretch: no prediction without the whole inflation'
            return
        if self._predictor is None:
            if self._theta is None:
                self._why = 'inflating: no airspeed sample (flight-path angle unknown)'
                return
            self._predictor = OpeningPredictor(self.drop, t_ls, self._theta)
            for sample in self._recent:
                self._predictor.add(*sample)
            self.measured_peak = max((f for s, f, _ in self._recent if s >= t_ls), default=0.0)
        prediction = self._predictor.predict()
        if prediction is None:
            return
        if not prediction.bound() <= self.max_load:
            self._why = (f'inflating: prediction withheld ({prediction.bound():.4g} N above the '
                         f'physical bound {self.max_load:.4g} N)')
            return
        self.last = prediction
        self._outputs.append(OpeningOutput(prediction.stamp, prediction.values))
        alarm = self.limit is not None and prediction.bound() > self.limit
        if alarm != self._alarm:
            self._alarm, self._level_changed = alarm, True
            if alarm and self.alarm_stamp is None:
                self.alarm_stamp = prediction.stamp
                if len(self.alarms) < MAX_ALARMS:
                    self.alarms.append((t_ls, prediction.stamp))

    def take(self) -> Tuple[list, bool]:
        """
        Return the :class:`OpeningOutput` s queued since the last call, and an alarm change.

        The second value says whether the alarm's level changed since then.
        """
        outputs, changed = self._outputs, self._level_changed
        self._outputs, self._level_changed = [], False
        return outputs, changed

    def status(self) -> DiagnosticStatus:
        """
        Return the ``decel_drag: opening`` status.

        ERROR while the last prediction's 95 % bound exceeds ``limit`` (naming the predicted peak,
        its time and the limit), else OK with the prediction or what it waits for.
        """
        p, limit = self.last, self.limit
        values = {'riser_limit_load': '' if limit is None else f'{limit:.6g}',
                  'measured_peak_riser_load': f'{self.measured_peak:.6g}',
                  'alarm_stamp': '' if self.alarm_stamp is None else f'{self.alarm_stamp:.6f}'}
        if p is None:
            values.update({name: '' for name in OPENING_FIELDS + ('peak_riser_load_p95',)})
            return DiagnosticStatus(OPENING_STATUS, OK, self._why, values)
        values.update({'peak_riser_load': f'{p.peak_riser_load:.6g}',
                       'peak_time': f'{p.peak_time:.6f}',
                       'peak_riser_load_std': f'{p.peak_riser_load_std:.6g}',
                       't_inflation_end': f'{p.t_inflation_end:.6f}',
                       'peak_riser_load_p95': f'{p.bound():.6g}',
                       'prediction_stamp': f'{p.stamp:.6f}'})
        text = (f'predicted peak riser load {p.peak_riser_load:.4g} +/- '
                f'{p.peak_riser_load_std:.2g} N at {p.peak_time:.3f} s')
        if self._alarm:
            return DiagnosticStatus(OPENING_STATUS, ERROR, (
                f'{text}: its 95 % bound {p.bound():.4g} N exceeds riser_limit_load '
                f'{limit:.4g} N'), values)
        if limit is not None:
            text += f' (95 % bound {p.bound():.4g} N, riser_limit_load {limit:.4g} N)'
        return DiagnosticStatus(OPENING_STATUS, OK, text, values)
