"""
The opening load predicted during the inflation: peak total riser load, its time and 1 sigma.

From line stretch (tau = 0) to the end of inflation t_fill the drag area follows Eq. 18,
S C = b0 + b1 tau^6, and the riser carries the drag (Eq. 17: F_r = 1/2 rho S C V^2, with
m dV/dt = W cos(theta) - F_r and Eq. 19 for theta). :class:`OpeningPredictor` takes the
measured total riser load and the fused payload speed sample by sample and, at each
:meth:`~OpeningPredictor.predict`:

1. spans the fill time with hypotheses t_fill = n D / V(0) over the fill constant's prior
   :data:`FILL_CONSTANT_RANGE` (:data:`HYPOTHESES` values of n, uniform);
2. fits b0, b1 to the load so far for each (linear least squares: with the measured speed,
   F_r = q (b0 + b1 min(tau, t_fill)^6), q = 1/2 rho V^2; a hypothesis whose inflation ended
   before now is judged by the samples after its t_fill);
3. weights each by its fit residual (Gaussian, the noise level from the best fit, samples
   counted once per :data:`CORRELATION_TIME`) and by the prior of the drag area it implies,
   S C_f = b0 + b1 t_fill^6: C_init = S C_f / S uniform over :data:`C_INIT_RATIO_RANGE` times
   C_D^steady, with the Jacobian dS C_f / db1 = t_fill^6 (the posterior of n under uniform
   priors of n and C_init);
4. integrates Eqs. 17-19 forward from the state now to each t_fill (vectorised over the
   hypotheses: the speed's Riccati equation du/dtau = rho S C / (2 m) - g cos(theta) u^2,
   u = 1/V, by two Picard iterations on a :data:`GRID` point grid) and takes the peak of
   the fitted load so far and of the predicted one ahead;
5. returns the weighted mean and sigma of the peak (the spread of the hypotheses, with a
   floor of :data:`MODEL_SIGMA` of the peak for what Eqs. 17-18 leave out: flutter, the
   riser's stretch, the canopy's own mass), of its time and of the end of inflation.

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

#: prior of the fill constant n = t_fill V(0) / D (uniform)
FILL_CONSTANT_RANGE = (3.0, 14.0)
#: prior of C_init / C_D^steady = S C_f / (S C_D^steady) (uniform)
C_INIT_RATIO_RANGE = (0.9, 3.5)
#: relative width of the soft edges of the C_init prior (log-normal fall-off beyond the range)
PRIOR_EDGE = 0.05
#: fill-time hypotheses spanning :data:`FILL_CONSTANT_RANGE`
HYPOTHESES = 45
#: points of the forward integration grid from now to each hypothesis' t_fill
GRID = 40
#: the residuals' correlation time (flutter, the riser's oscillation): one independent sample
#: per this many s in the residual weighting, s
CORRELATION_TIME = 0.004
#: relative 1 sigma of the peak that Eqs. 17-18 leave out (flutter, riser stretch, canopy mass)
MODEL_SIGMA = 0.03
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

    def bound(self, z: float = 1.645) -> float:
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
        self._data = np.empty((3, 256))   # rows: stamp (s), load (N), speed (m/s)
        self._count = 0
        self._last = -math.inf
        self._n = np.linspace(*FILL_CONSTANT_RANGE, HYPOTHESES)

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
        self._data[:, self._count] = stamp, load, speed
        self._count += 1
        self._last = stamp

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
        stamps, load, v = self._data[:, :count]
        tau = stamps - self.t_line_stretch
        now = float(tau[-1])
        if not now > 0.0:
            return None
        q = 0.5 * rho * v * v
        x6 = (tau / now) ** 6
        t_fill = self._n * drop.canopy_diameter / v[0]
        k6 = np.minimum(t_fill / now, 1.0) ** 6
        # Eq. 18 per hypothesis, tau scaled by now: F = q (b0 + c1 min(tau, t_fill)^6 / now^6),
        # the normal equations from cumulative sums split at each t_fill
        qq, qf = q * q, q * load
        sums = np.cumsum(np.stack((qq, qq * x6, qq * x6 * x6, qf, qf * x6)), axis=1)
        j = np.searchsorted(tau, t_fill, side='right')
        upto = np.where(j > 0, sums[:, np.maximum(j - 1, 0)], 0.0)
        total = sums[:, -1:]
        after_qq, after_qf = total[0] - upto[0], total[3] - upto[3]
        a00, y0 = float(total[0, 0]), float(total[3, 0])
        a01 = upto[1] + k6 * after_qq
        a11 = upto[2] + k6 * k6 * after_qq
        y1 = upto[4] + k6 * after_qf
        det = a00 * a11 - a01 * a01
        with np.errstate(divide='ignore', invalid='ignore'):
            b0 = (a11 * y0 - a01 * y1) / det
            c1 = (a00 * y1 - a01 * y0) / det
        rss = float(load @ load) - b0 * y0 - c1 * y1
        ok = np.isfinite(b0) & np.isfinite(c1) & (b0 > 0.0) & (c1 >= 0.0)
        if not ok.any():
            return None
        b1 = c1 / now ** 6
        best = int(np.argmin(np.where(ok, rss, np.inf)))
        # the growth's 1 sigma from the fit (residual variance, one sample per correlation time)
        n_eff = min(count, max(now / CORRELATION_TIME, 2.0))
        sigma2 = max(rss[best], 1e-12 * float(load @ load)) / count
        growth_sigma = math.sqrt(sigma2 * count / n_eff * a00 / det[best]) / c1[best] \
            if c1[best] > 0.0 and det[best] > 0.0 else math.inf
        if not (c1[best] >= MIN_GROWTH * b0[best] and growth_sigma <= MAX_GROWTH_SIGMA):
            return None
        # weights: residual likelihood x C_init prior x Jacobian t_fill^6
        ratio = (b0 + b1 * t_fill ** 6) / (drop.canopy_area * drop.cd_steady)
        log_r = np.log(np.where(ok & (ratio > 0.0), ratio, 1.0))
        lo, hi = math.log(C_INIT_RATIO_RANGE[0]), math.log(C_INIT_RATIO_RANGE[1])
        edge = (log_r - np.clip(log_r, lo, hi)) / PRIOR_EDGE
        log_w = (-0.5 * (rss - rss[best]) / sigma2 * n_eff / count - 0.5 * edge * edge
                 + 6.0 * np.log(t_fill))
        log_w = np.where(ok, log_w, -np.inf)
        w = np.exp(log_w - log_w.max())
        keep = w > 1e-6 * w.max()
        w, b0, b1, c1, t_fill, k6 = (a[keep] for a in (w, b0, b1, c1, t_fill, k6))
        w /= w.sum()
        # the fitted load so far: its peak per hypothesis
        past = q[None, :] * (b0[:, None] + c1[:, None] * np.minimum(x6[None, :], k6[:, None]))
        i_past = np.argmax(past, axis=1)
        peak, t_peak = past[np.arange(len(w)), i_past], tau[i_past]
        ahead = t_fill > now
        if ahead.any():
            fp, tp = self._ahead(b0[ahead], b1[ahead], t_fill[ahead], now, float(v[-1]), m, rho,
                                 g)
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
                                t_inflation_end=t_ls + float(w @ t_fill), b0=float(b0[top]),
                                b1=float(b1[top]))
        if not (all(math.isfinite(x) for x in out) and mean > 0.0):
            return None
        return out

    def _ahead(self, b0, b1, t_fill, now, v_now, m, rho, g):
        """
        Peak load (N) and its time (s after line stretch) from ``now`` to each ``t_fill``.

        Eqs. 17-19 by two Picard iterations of du/dtau = rho S C / (2 m) - g cos(theta) u^2 (u =
        1/V) on a :data:`GRID` point grid, theta turning by Eq. 19 to first order.
        """
        x = np.linspace(0.0, 1.0, GRID)
        tau = now + (t_fill - now)[:, None] * x[None, :]
        h = np.diff(tau, axis=1)
        area = b0[:, None] + b1[:, None] * tau ** 6
        k = 0.5 * rho / m * area

        def cumulative(f):
            out = np.zeros_like(f)
            np.cumsum(0.5 * h * (f[:, 1:] + f[:, :-1]), axis=1, out=out[:, 1:])
            return out

        u0 = 1.0 / v_now
        theta = self._theta
        base = u0 + cumulative(k)
        travel = cumulative(base)          # int u dtau, s^2/m
        cos_theta = np.cos(theta - g * math.sin(theta) * travel)
        u = base
        for _ in range(2):
            u = base - g * cumulative(cos_theta * u * u)
        u = np.maximum(u, 1e-9)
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
