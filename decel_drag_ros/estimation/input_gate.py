"""
The estimator's input gate: which samples are taken, at which stamp, and which are rejected.

- :func:`load_reject_reason` and :func:`airspeed_value`: the value checks of a riser-load and of
  an airspeed sample (non-finite, strongly negative and absurd loads; non-finite, zero,
  upward-pointing and too fast airspeeds).
- :class:`StampGate`: the stamp checks of every sample against its topic's statistics
  (:class:`~decel_drag_ros.estimation.input_monitor.TopicStats`): zero or non-finite, duplicate and
  out-of-order stamps are rejected; a stamp more than ``time_jump_threshold`` behind its topic's
  clock, or ahead of the latest input time, is held until :data:`JUMP_SAMPLES` samples in a row
  of that topic on one new clock make the jump real (ahead: a gap, the held samples are taken;
  behind: an airspeed clock is re-based on the loads', any other resets the estimator); a
  sample on the old clock first makes the held ones stamp outliers, rejected and counted. The
  gate also counts the messages lost between accepted stamps (:data:`LOSS_GAP`).

Every rejection is counted on the topic and named in the monitor's faults.
"""
import math
from typing import Callable, Optional, Tuple

from ..events import WARN, AirspeedSample

#: a topic's stamp interval above this many of its running mean period means lost messages
LOSS_GAP = 1.6
#: samples in a row of one topic on a new clock (each more than ``time_jump_threshold`` off the
#: topic's clock, within it of the one before) that make a clock jump real; fewer, followed by a
#: sample on the old clock, are stamp outliers (rejected)
JUMP_SAMPLES = 5
#: a stamp this many of its topic's periods (at least :data:`AHEAD_MIN` s, at most
#: ``time_jump_threshold``) ahead of the latest input time is held as a possible outlier
AHEAD_PERIODS, AHEAD_MIN = 5.0, 0.05
#: why a stamp outlier is rejected, by the sign of its offset from the topic's clock
STAMP_AHEAD = 'stamp far ahead of the input clock: sample rejected'
STAMP_BEHIND = 'stamp far behind the topic\'s clock: sample rejected'
#: running mean airspeed sample period before any is measured, s
AIRSPEED_PERIOD = 0.02


def load_bounds(*, weight: float, negative_load_limit: float,
                max_load: float) -> Tuple[float, float]:
    """(low, high), N: a cell's tension is taken strictly between them."""
    return -negative_load_limit * weight, max_load


def load_reject_reason(tension: float, *, weight: float, negative_load_limit: float,
                       max_load: float) -> str:
    """
    Why a cell's ``tension`` (N) is rejected ('' = it is taken).

    Non-finite, below ``-negative_load_limit * weight`` (N) or at least ``max_load`` (N).
    """
    x = tension
    low, high = load_bounds(weight=weight, negative_load_limit=negative_load_limit,
                            max_load=max_load)
    if low < x < high:
        return ''
    if x != x or x in (math.inf, -math.inf):
        return 'non-finite load'
    if x >= max_load:
        return f'absurd load > {max_load:g} N'
    return 'negative load'


def airspeed_value(sample: AirspeedSample, *, min_airspeed: float,
                   max_airspeed: float) -> Tuple[float, str]:
    """
    (speed in m/s, '') of an airspeed sample, or (nan, why it is rejected).

    Non-finite, outside ``min_airspeed`` ... ``max_airspeed`` (m/s) or pointing upwards.
    """
    vx, vy, vz = sample.vx, sample.vy, sample.vz
    speed = math.sqrt(vx * vx + vy * vy + vz * vz) if all(
        -math.inf < c < math.inf for c in (vx, vy, vz)) else math.nan
    if not (min_airspeed <= speed <= max_airspeed):
        if speed != speed:
            return math.nan, 'non-finite airspeed'
        if speed < min_airspeed:
            return math.nan, f'zero airspeed (< {min_airspeed:g} m/s)'
        return math.nan, f'airspeed above {max_airspeed:g} m/s'
    if vz > max(1.0, 0.2 * speed):
        return math.nan, 'negative airspeed (velocity points upwards)'
    return speed, ''


class StampGate:
    """
    The stamp checks of the estimator's inputs (see the module docstring).

    Parameters
    ----------
    monitor : InputMonitor
        Where rejections and clock jumps are reported (``monitor.fault``).
    time_jump_threshold : float
        A stamp this far behind its topic's clock (or at most this far ahead of the latest input
        time) is held, s.
    reset : callable
        ``reset(reason)``: forget the drop after a clock jump backwards of a riser-load topic.
    dispatch : callable
        ``dispatch(sample)``: push a held sample again once its clock jump is real.

    Attributes
    ----------
    airspeed_offset : float
        Correction added to airspeed stamps after a sensor clock jump, s.
    airspeed_period : float
        Running mean airspeed sample period, s.
    loads_since_airspeed : int
        Riser samples accepted since the last airspeed one.

    """

    def __init__(self, *, monitor, time_jump_threshold: float, reset: Callable[[str], None],
                 dispatch: Callable[[object], None]):
        self.monitor = monitor
        self.time_jump_threshold = time_jump_threshold
        self._reset = reset
        self._dispatch = dispatch
        self._released = None           # the held sample that starts a confirmed forward jump
        self.restart()

    def restart(self) -> None:
        """Forget the held samples and the sensor clock (the estimator was reset)."""
        self._held: list = []           # samples off their topic's clock, in arrival order
        self._chains: dict = {}         # topic -> [held samples, last stamp s, first offset s]
        self.airspeed_offset = 0.0
        self.airspeed_period = AIRSPEED_PERIOD
        self.loads_since_airspeed = 0

    def check(self, ts, topic: str, sample, now: float, airspeed: bool = False) -> Optional[float]:
        """
        Return the accepted stamp of ``sample`` of ``topic``.

        (stats ``ts``; ``now`` the latest input time, s), or None to drop it (counted) or hold it;
        ``airspeed``: the stamp is corrected by :attr:`airspeed_offset`.

        Behind is judged on each topic's own clock, ahead on every input's, so topics delivered
        with different latencies, or one resuming after a dropout, are never held. A sample on
        the topic's clock makes its held ones stamp outliers (rejected).
        """
        stamp = sample.stamp
        if not (stamp > 0.0 and stamp < math.inf):
            reason = 'zero stamp' if stamp == 0.0 else f'invalid stamp {stamp!r}'
            self.reject(ts, topic, reason, now if math.isfinite(now) else 0.0)
            return None
        if airspeed:
            stamp += self.airspeed_offset
        if ts.count > 0:
            threshold = self.time_jump_threshold
            if (stamp < ts.last_stamp - threshold or stamp > now + AHEAD_MIN
                    and stamp > now + self.ahead_limit(ts)) and \
                    sample is not self._released:
                self._hold(ts, topic, stamp, sample, now)
                return None
            if self._chains and topic in self._chains:
                self._drop_held(ts, topic, now)
        if stamp <= ts.last_stamp:
            self.reject(ts, topic, 'duplicate stamp' if stamp == ts.last_stamp
                        else 'out-of-order stamp', stamp)
            return None
        return stamp

    def accept(self, ts, stamp: float, airspeed: bool = False) -> int:
        """
        Take the sample of a topic (stats ``ts``) at its checked ``stamp`` (s).

        Returns the messages inferred lost before it, counted on the topic: a stamp interval above
        :data:`LOSS_GAP` times the topic's running mean period (which it does not update).
        """
        lost = 0
        if ts.count:
            dt = stamp - ts.last_stamp
            if airspeed:
                self.airspeed_period += 0.1 * (min(dt, 1.0) - self.airspeed_period)
            period = ts.period
            if period <= 0.0:
                ts.period = dt
            elif dt > LOSS_GAP * period:
                lost = max(1, round(dt / period) - 1)
                ts.lost += lost
            else:
                ts.period = period + 0.05 * (dt - period)
        if airspeed:
            self.loads_since_airspeed = 0
        else:
            self.loads_since_airspeed += 1
        ts.count += 1
        ts.last_stamp = stamp
        return lost

    def ahead_limit(self, ts) -> float:
        """
        Return how far ahead of the latest input time a stamp of the topic may be, s.

        A stamp further ahead is held. The limit is :data:`AHEAD_PERIODS` periods of the topic
        (stats ``ts``), within :data:`AHEAD_MIN` and ``time_jump_threshold`` (the threshold
        while its period is not known).
        """
        threshold = self.time_jump_threshold
        if ts.period <= 0.0:
            return threshold
        return min(max(AHEAD_PERIODS * ts.period, AHEAD_MIN), threshold)

    def reject(self, ts, topic: str, reason: str, stamp: float) -> None:
        """Count a rejected sample of ``topic`` (stats ``ts``, if any) and report ``reason``."""
        if ts is not None:
            ts.invalid += 1
        self.monitor.fault(topic, reason, WARN, stamp)

    def _hold(self, ts, topic: str, stamp: float, sample, now: float) -> None:
        """
        Hold ``sample`` of ``topic`` (at ``stamp`` s, off the topic's clock).

        The :data:`JUMP_SAMPLES`-th in a row on one new clock makes the jump real
        (:meth:`_clock_jump`).
        """
        chain = self._chains.get(topic)
        if chain is not None and not chain[1] < stamp <= chain[1] + self.time_jump_threshold:
            self._drop_held(ts, topic, now)   # not one new clock: the held ones were outliers
            chain = None
        if chain is None:
            chain = self._chains[topic] = [0, stamp, stamp - ts.last_stamp]
        chain[0] += 1
        chain[1] = stamp
        self._held.append(sample)
        if chain[0] >= JUMP_SAMPLES:
            self._clock_jump(ts, topic, ahead=chain[2] > 0.0)

    def _drop_held(self, ts, topic: str, now: float) -> None:
        """Reject the held samples of ``topic``: stamp outliers, counted on the topic."""
        count, _, offset = self._chains.pop(topic)
        self._held = [h for h in self._held if h.topic != topic]
        ts.invalid += count
        ts.stamp_outliers += count
        for _ in range(count):
            self.monitor.fault(topic, STAMP_AHEAD if offset > 0.0 else STAMP_BEHIND, WARN, now)

    def _clock_jump(self, ts, topic: str, ahead: bool) -> None:
        """
        Take the jump of the clock of ``topic`` as real.

        Ahead, its held samples are taken as they are (a gap); behind, an airspeed clock is
        re-based on the loads' (while they stream), any other resets the estimator. Then every held
        sample is pushed again, in arrival order (the jump's first one first).
        """
        held = self._held
        self._held, self._chains = [], {}
        first = next(h for h in held if h.topic == topic)
        if ahead:
            self._released = first
            held.remove(first)
            held.insert(0, first)
        elif type(first) is AirspeedSample and self.loads_since_airspeed > 0:
            offset = ts.last_stamp + self.airspeed_period - first.stamp
            self.monitor.fault(topic, f'sensor clock jumped by '
                               f'{self.airspeed_offset - offset:+.3f} s: stamps re-based',
                               WARN, ts.last_stamp)
            self.airspeed_offset = offset
        else:
            stamp = first.stamp + (self.airspeed_offset if type(first) is AirspeedSample
                                   else 0.0)
            self._reset(f'time jumped backwards from {ts.last_stamp:.3f} s to {stamp:.3f} s on '
                        f'{topic}')
        for sample in held:
            self._dispatch(sample)
        self._released = None
