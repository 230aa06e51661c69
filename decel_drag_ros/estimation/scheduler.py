"""
The estimator's output scheduler: when periodic work and outputs are due, on the input clock.

All times are input times (message stamps, s). From the first accepted input on, diagnostics
are due every ``diagnostics_period`` and the periodic work (anchoring the fused speed, the
drag-law refinement, the forecast) every ``forecast_period`` of the loads' clock; the
identification of the end of inflation every ``inflation_check_period`` during the inflation;
batch anchorings of the fused speed before the first estimate every
:data:`BATCH_ANCHOR_PERIOD`; the drag-law refinement once, ``refine_delay`` after the first
estimate, put off while the airspeed has not yet seen the deceleration. The periods are passed
at each call, so a period changed at run time takes effect from its next use.
"""
import math
from typing import Optional

#: input time between batch anchorings of the fused speed before the first estimate, s
BATCH_ANCHOR_PERIOD = 0.2
#: airspeed samples per second of ``refine_delay`` the refinement waits for after the first
#: estimate, and the longest the last of them may be old, s
REFINE_SAMPLE_RATE, REFINE_MAX_AGE = 25.0, 0.1


class OutputScheduler:
    """
    The input-time timers of one arming of the estimator (see the module docstring).

    Attributes
    ----------
    t_start : float or None
        First accepted input time, s.
    refine_at : float or None
        Input time the drag-law refinement is due, s (None: not scheduled, or done).

    """

    def __init__(self):
        self.t_start: Optional[float] = None
        self.refine_at: Optional[float] = None
        self._next_forecast = math.inf
        self._next_diagnostics = math.inf
        self._next_check = math.inf
        self._next_anchor = -math.inf

    def start(self, stamp: float, *, diagnostics_period: float) -> None:
        """
        Start the timers at the first accepted input, at ``stamp`` s.

        The periodic work is due at once, the diagnostics ``diagnostics_period`` s later.
        """
        self.t_start = stamp
        self._next_diagnostics = stamp + diagnostics_period
        self._next_forecast = stamp

    def diagnostics_due(self, now: float) -> bool:
        """Return True if diagnostics are due at input time ``now`` s."""
        return now >= self._next_diagnostics

    def diagnostics_made(self, now: float, *, diagnostics_period: float) -> None:
        """Diagnostics were output at ``now`` s: the next are due ``diagnostics_period`` s on."""
        self._next_diagnostics = now + diagnostics_period

    def periodic_due(self, t: float) -> bool:
        """Return True if the periodic work is due at the total load of ``t`` s."""
        return t >= self._next_forecast

    def periodic_done(self, now: float, *, forecast_period: float) -> None:
        """Note that the periodic work ran at ``now`` s: next due ``forecast_period`` s on."""
        self._next_forecast = now + forecast_period

    def check_due(self, t: float, *, inflation_check_period: float) -> bool:
        """
        Return True if an end-of-inflation identification is due at the total load of ``t`` s.

        When it is, the next is due ``inflation_check_period`` s on.
        """
        if t < self._next_check:
            return False
        self._next_check = t + inflation_check_period
        return True

    def anchor_due(self, now: float) -> bool:
        """
        Return True if a batch anchoring of the fused speed is due at ``now`` s.

        When it is, the next is due :data:`BATCH_ANCHOR_PERIOD` s on.
        """
        if now < self._next_anchor:
            return False
        self._next_anchor = now + BATCH_ANCHOR_PERIOD
        return True

    def line_stretch(self, t: float) -> None:
        """
        Line stretch seen at the total load of ``t`` s.

        An identification and an anchoring are due at once.
        """
        self._next_check = t
        self._next_anchor = -math.inf

    def schedule_refinement(self, now: float, *, refine_delay: float) -> None:
        """Schedule the refinement ``refine_delay`` s after the first estimate at ``now`` s."""
        self.refine_at = now + refine_delay

    def refinement_due(self, now: float, *, airspeed_samples: int, last_airspeed: float,
                       refine_delay: float, forecast_period: float) -> bool:
        """
        Return True (once) if the drag-law refinement is due at ``now`` s.

        Put off by ``forecast_period`` s at a time while fewer than :data:`REFINE_SAMPLE_RATE` per
        second of ``refine_delay`` airspeed samples came since the first estimate
        (``airspeed_samples``) or the last one (at ``last_airspeed`` s) is older than
        :data:`REFINE_MAX_AGE` s, unless ``now`` is ``2 * refine_delay`` s or more past the due
        time as put off.
        """
        if self.refine_at is None or now < self.refine_at:
            return False
        if (airspeed_samples < REFINE_SAMPLE_RATE * refine_delay
                or now - last_airspeed > REFINE_MAX_AGE) and \
                now < self.refine_at + 2.0 * refine_delay:
            self.refine_at += forecast_period   # airspeed gap: wait for samples
            return False
        self.refine_at = None
        return True
