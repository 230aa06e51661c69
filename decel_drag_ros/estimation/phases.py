"""
The estimator's phase detector: the drop's phase from the total riser load and the fused speed.

``waiting`` until line stretch: the total load leaves the pre-deployment noise by
``line_stretch_threshold`` W for good (:meth:`PhaseDetector.watch_line_stretch`; the first three
loads above :data:`JOINED_LOAD` W are a drop joined after its line stretch); ``inflation`` until
the estimator identifies the end of inflation (:meth:`PhaseDetector.end_inflation`);
``deceleration`` until the fused speed is within 1 % of V_T; then ``terminal``. While waiting
with no drop seen, a loads' level near the weight with the fused speed near V_T is a terminal
descent joined mid-drop (:meth:`PhaseDetector.joined_descent`). After line stretch the
detector says when the estimator re-arms for the next drop (:meth:`PhaseDetector.rearm_due`).
"""
import math

#: the phases, in their order during a drop
WAITING, INFLATION, DECELERATION, TERMINAL = 'waiting', 'inflation', 'deceleration', 'terminal'
#: what :meth:`PhaseDetector.watch_line_stretch` says when the phase becomes ``inflation``:
#: line stretch seen, or the first loads already past it
LINE_STRETCH, JOINED_AFTER_LINE_STRETCH = 'line stretch', 'joined after line stretch'
#: the first three total riser loads above this many W: the estimator joined a drop after its
#: line stretch (a hanging payload reads W, a free-falling one about 0)
JOINED_LOAD = 1.5
#: input time the phase ``terminal`` must last before the estimator re-arms for the next drop, s
#: (longer than any bundled recording's terminal tail, so a single drop's final state stays
#: the estimator's; the drop's summary is kept in any case)
TERMINAL_HOLD = 5.0
#: total riser loads within this many W of the weight (hanging, terminal descent) or of zero
#: (on the ground, not yet deployed) are quiet: ``rearm_timeout`` s of them re-arm
QUIET_BAND = 0.2
#: a joined terminal descent: input time over which, waiting with no drop seen, the loads'
#: level stayed near the weight and the fused speed near V_T (within this share, at most this
#: angle from the vertical: no hanging payload), s
JOINED_DESCENT_TIME, JOINED_DESCENT_SPEED, JOINED_DESCENT_ANGLE = 1.0, 0.1, 0.5


class PhaseDetector:
    """
    The phase of one drop (see the module docstring); the estimator makes one per arming.

    Parameters
    ----------
    weight : float
        Suspended weight W, N.
    v_terminal : float
        Terminal speed V_T, m/s.
    line_stretch_threshold : float
        Line stretch when the total load rises this many W above the pre-deployment level.
    rearm_timeout : float
        After line stretch, this long with quiet total loads (:data:`QUIET_BAND`) re-arms, s.

    Attributes
    ----------
    phase : str
        ``waiting``, ``inflation``, ``deceleration`` or ``terminal``.
    base : float or None
        Pre-deployment load level, N (None before the first quiet load).
    t_quiet : float or None
        Last stamp the total was at the pre-deployment level, s: line stretch, once the phase is
        ``inflation``.
    joined : bool
        The first loads were already past line stretch.
    descent_open : bool
        A terminal descent may still be joined (no drop seen yet).
    t_terminal, t_unquiet : float or None
        Input time the phase became ``terminal``, and the last one the total was not quiet, s.

    """

    def __init__(self, *, weight: float, v_terminal: float, line_stretch_threshold: float,
                 rearm_timeout: float):
        self.weight = weight
        self.v_terminal = v_terminal
        self.line_stretch_threshold = line_stretch_threshold
        self.rearm_timeout = rearm_timeout
        self.phase = WAITING
        self.base = None
        self._base_var = 0.0
        self.t_quiet = None
        self._above = 0                 # totals in a row above the pre-deployment level
        self._below = 0                 # totals in a row well below the pre-deployment level
        self.t_terminal = None
        self.t_unquiet = None
        self.joined = False
        self.descent_open = True
        self._t_descent = None          # input time the joined-descent test started to hold, s

    def watch_line_stretch(self, t: float, f: float) -> str:
        """
        Take the total load ``f`` (N) at ``t`` s while waiting.

        Returns :data:`LINE_STRETCH` or :data:`JOINED_AFTER_LINE_STRETCH` when the phase becomes
        ``inflation`` (line stretch at :attr:`t_quiet`), else ''.
        """
        w = self.weight
        if self.base is None:
            if f > JOINED_LOAD * w:
                self._above += 1
                if self._above == 1:
                    self.t_quiet = t
                elif self._above >= 3:
                    self.joined = True
                    self._start_inflation(t)
                    return JOINED_AFTER_LINE_STRETCH
                return ''
            self.base, self.t_quiet, self._above = f, t, 0
            return ''
        sigma = math.sqrt(self._base_var)
        if self.base - f > max(8.0 * sigma, self.line_stretch_threshold * w):
            # well below the learned level (e.g. released from hanging at the weight): learn
            # the level again once that lasts
            self._below += 1
            if self._below >= 3:
                self.base, self._base_var, self.t_quiet, self._below = f, 0.0, t, 0
                self._above = 0
            return ''
        self._below = 0
        if f - self.base <= max(4.0 * sigma, 0.02 * w):
            self.t_quiet = t
            self._above = 0
            d = f - self.base
            self.base += 0.02 * d
            self._base_var += 0.02 * (d * d - self._base_var)
            return ''
        if f - self.base > max(8.0 * sigma, self.line_stretch_threshold * w):
            self._above += 1
            if self._above >= 3:
                self._start_inflation(t)
                return LINE_STRETCH
        return ''

    def _start_inflation(self, t: float) -> None:
        self.t_unquiet = t
        self.phase = INFLATION

    def note_total(self, t: float, f: float) -> None:
        """
        Take the total load ``f`` (N) at ``t`` s after line stretch.

        Not quiet (off the weight and off zero by more than :data:`QUIET_BAND` W), it puts the
        re-arm off.
        """
        w = self.weight
        if abs(f - w) > QUIET_BAND * w and abs(f) > QUIET_BAND * w:
            self.t_unquiet = t

    def end_inflation(self) -> None:
        """Enter the phase ``deceleration``: the end of inflation is identified."""
        self.phase = DECELERATION

    def watch_terminal(self, t: float, speed: float) -> None:
        """
        Enter the phase ``terminal`` at ``t`` s once the fused speed is within 1 % of V_T.

        Watched during the deceleration; ``speed`` is the fused speed, m/s.
        """
        if self.phase == DECELERATION and abs(speed - self.v_terminal) <= 0.01 * self.v_terminal:
            self.phase = TERMINAL
            self.t_terminal = t

    def joined_descent(self, now: float, fusion) -> bool:
        """
        Return True (once) when the inputs say terminal descent before any drop was seen.

        Waiting with no drop seen since the start, the inputs have said terminal descent for
        :data:`JOINED_DESCENT_TIME` s at input time
        ``now`` (s): the loads' level near the weight, the fused speed (``fusion``: ``ready``,
        ``speed`` m/s, ``theta`` rad from the vertical) near V_T and steep.
        """
        w, v_t = self.weight, self.v_terminal
        if not self.descent_open or self.base is None or not fusion.ready:
            return False
        if abs(self.base - w) > QUIET_BAND * w or \
                abs(fusion.speed - v_t) > JOINED_DESCENT_SPEED * v_t or \
                abs(fusion.theta) > JOINED_DESCENT_ANGLE:
            self._t_descent = None
            return False
        if self._t_descent is None:
            self._t_descent = now
        if now - self._t_descent < JOINED_DESCENT_TIME:
            return False
        self.descent_open = False
        return True

    def rearm_due(self, stamp: float, refining: bool) -> str:
        """
        Why the estimator re-arms before a riser sample at ``stamp`` s ('' = it does not).

        Terminal descent held :data:`TERMINAL_HOLD` s (and no drag-law refinement pending:
        ``refining`` False), or ``rearm_timeout`` s of quiet loads (:data:`QUIET_BAND`).
        """
        if self.phase == TERMINAL and not refining and \
                self.t_terminal is not None and stamp - self.t_terminal >= TERMINAL_HOLD:
            return f'terminal descent for {stamp - self.t_terminal:.1f} s'
        timeout = self.rearm_timeout
        if self.t_unquiet is not None and stamp - self.t_unquiet >= timeout:
            return f'quiet loads for {timeout:g} s'
        return ''
