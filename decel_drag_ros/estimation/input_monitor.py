"""
Per-topic input health: message rates, staleness and the faults found in the telemetry.

The estimator records every accepted message (:meth:`InputMonitor.seen`) and every fault it
finds (:meth:`InputMonitor.fault`: rejected values, spikes, gaps, dead cells, ...). The
``decel_drag: inputs`` diagnostic status (:meth:`InputMonitor.status`) lists, per topic, its rate
over the last diagnostics period and, while a fault is recent, a WARN/ERROR naming the topic and
the reason. A fault older than ``hold`` seconds of input time is dropped from the level, so the
status returns to OK when good data returns. All times are input times (message stamps), s.

:meth:`InputMonitor.topic_statuses` gives one status per input topic as well, as
diagnostic_updater's topic diagnostics do: named ``decel_drag: input <topic>``, with
``hardware_id`` = the topic (each load cell its own), level STALE while the topic is silent
(never published, or nothing for more than ``stale_timeout``), else the level of its recent
faults.
"""
from typing import Dict, Iterable, List, Optional, Tuple

from ..events import ERROR, OK, STALE, WARN, DiagnosticStatus

#: name of the inputs status in ``/diagnostics``
INPUTS_STATUS = 'decel_drag: inputs'
#: name of the status of one input topic: this prefix and the topic
TOPIC_STATUS_PREFIX = 'decel_drag: input '
#: bound on the number of distinct (topic, reason) faults kept (memory stays bounded)
MAX_FAULTS = 64
#: bound on the number of distinct topics tracked
MAX_TOPICS = 64


class TopicStats:
    """Counters of one input topic (mutable, updated per message by the estimator)."""

    __slots__ = ('topic', 'count', 'last_stamp', 'first_stamp', 'rate_count', 'rate', 'invalid',
                 'stamp_outliers', 'period', 'lost')

    def __init__(self, topic: str):
        self.topic = topic
        self.count = 0            # accepted messages
        self.invalid = 0          # rejected messages
        self.stamp_outliers = 0   # of those, rejected for a stamp far off the topic's clock
        self.period = 0.0         # running mean stamp interval, s (0: not known yet)
        self.lost = 0             # messages inferred lost from the stamps against the period
        self.last_stamp = -1.0    # stamp of the last accepted message, s
        self.first_stamp = None   # stamp of the first accepted message, s
        self.rate_count = 0       # ``count`` at the previous rate evaluation
        self.rate = 0.0           # accepted messages per second of input time


class InputMonitor:
    """
    Rates, staleness and recent faults of the input topics.

    Parameters
    ----------
    stale_timeout : float
        A topic without an accepted message for this long (s of input time) is stale (WARN).
    hold : float
        A fault stays in the status for this long after its last occurrence, s.

    """

    def __init__(self, stale_timeout: float, hold: float):
        self.stale_timeout = stale_timeout
        self.hold = hold
        self.topics: Dict[str, TopicStats] = {}
        #: (topic, reason) -> [level, last stamp, count]
        self.faults: Dict[Tuple[str, str], list] = {}
        self._rate_stamp: Optional[float] = None

    def stats(self, topic: str) -> Optional[TopicStats]:
        """
        Return the counters of ``topic``, created on first use.

        (None beyond :data:`MAX_TOPICS`).
        """
        ts = self.topics.get(topic)
        if ts is None and len(self.topics) < MAX_TOPICS:
            ts = self.topics[topic] = TopicStats(topic)
        return ts

    def latest_stamp(self) -> Optional[float]:
        """Input time of the newest accepted message on any topic, s (None before any)."""
        stamps = [ts.last_stamp for ts in self.topics.values() if ts.count]
        return max(stamps) if stamps else None

    def fault(self, topic: str, reason: str, level: int, stamp: float) -> None:
        """Record a fault on ``topic`` at input time ``stamp`` (a WARN or ERROR ``reason``)."""
        key = (topic, reason)
        entry = self.faults.get(key)
        if entry is None:
            if len(self.faults) >= MAX_FAULTS:
                oldest = min(self.faults, key=lambda k: self.faults[k][1])
                del self.faults[oldest]
            self.faults[key] = [level, stamp, 1]
        else:
            entry[0] = max(entry[0], level) if stamp - entry[1] <= self.hold else level
            entry[1] = stamp
            entry[2] += 1

    def active_faults(self, now: float):
        """Faults seen within ``hold`` s before ``now``: list of (topic, reason, level, count)."""
        return [(topic, reason, e[0], e[2]) for (topic, reason), e in self.faults.items()
                if now - e[1] <= self.hold]

    def status(self, now: float, expected: Iterable[str] = ()) -> DiagnosticStatus:
        """
        Return the ``decel_drag: inputs`` status at input time ``now``.

        Parameters
        ----------
        now : float
            Current input time, s.
        expected : iterable of str
            Topics that must publish: one never seen is an ERROR. Any topic silent for more
            than ``stale_timeout`` is a WARN.

        """
        span = None if self._rate_stamp is None else now - self._rate_stamp
        values = {}
        problems = []
        level = OK
        for topic in sorted(set(self.topics) | set(expected)):
            ts = self.topics.get(topic)
            if ts is None or ts.count == 0:
                problems.append((ERROR, f'{topic}: never published'))
                values[f'{topic} rate'] = '0'
                continue
            if span is not None and span > 0.0:
                ts.rate = (ts.count - ts.rate_count) / span
            ts.rate_count = ts.count
            values[f'{topic} rate'] = f'{ts.rate:.1f}'
            values[f'{topic} messages'] = str(ts.count)
            values[f'{topic} rejected'] = str(ts.invalid)
            values[f'{topic} stamp outliers'] = str(ts.stamp_outliers)
            values[f'{topic} lost'] = str(ts.lost)
            silent = now - ts.last_stamp
            if silent > self.stale_timeout:
                problems.append((WARN, f'{topic}: stale, no message for {silent:.2f} s'))
        for topic, reason, lvl, count in self.active_faults(now):
            problems.append((lvl, f'{topic}: {reason} (x{count})'))
        self._rate_stamp = now
        for lvl, _ in problems:
            level = max(level, lvl)
        message = '; '.join(text for _, text in sorted(problems, key=lambda p: -p[0])) or 'ok'
        return DiagnosticStatus(INPUTS_STATUS, level, message, values)

    def topic_statuses(self, now: float, expected: Iterable[str] = ()) -> List[DiagnosticStatus]:
        """
        One status per input topic (those seen and ``expected``) at input time ``now``.

        Each is named :data:`TOPIC_STATUS_PREFIX` + topic with ``hardware_id`` = the topic:
        STALE when the topic never published or has been silent for more than
        ``stale_timeout``, else the highest level of its faults of the last ``hold`` s (the
        faults of a load cell ``/.../<cell>`` are also those recorded as ``riser cell <cell>``),
        OK when it has none. Reads the rates the last :meth:`status` computed; changes nothing.
        """
        faults: Dict[str, list] = {}
        for topic, reason, level, count in self.active_faults(now):
            faults.setdefault(topic, []).append((level, f'{reason} (x{count})'))
        statuses = []
        for topic in sorted(set(self.topics) | set(expected)):
            ts = self.topics.get(topic)
            own = faults.get(topic, []) + faults.get(f'riser cell {topic.rsplit("/", 1)[-1]}', [])
            values = {'topic': topic}
            if ts is None or ts.count == 0:
                level, texts = STALE, ['no message received']
                values.update(rate='0', messages='0',
                              rejected=str(ts.invalid if ts is not None else 0))
            else:
                silent = now - ts.last_stamp
                values.update(rate=f'{ts.rate:.1f}', messages=str(ts.count),
                              rejected=str(ts.invalid), silent=f'{max(silent, 0.0):.3f}')
                values['stamp outliers'] = str(ts.stamp_outliers)
                values['lost'] = str(ts.lost)
                if silent > self.stale_timeout:
                    level, texts = STALE, [f'stale, no message for {silent:.2f} s']
                else:
                    level, texts = OK, []
            if level != STALE:
                for fault_level, text in own:
                    level = max(level, fault_level)
            texts += [text for _, text in sorted(own, key=lambda f: -f[0])]
            statuses.append(DiagnosticStatus(TOPIC_STATUS_PREFIX + topic, level,
                                             '; '.join(texts) or 'ok', values, hardware_id=topic))
        return statuses

    def clear(self) -> None:
        """Forget all counters and faults (estimator reset)."""
        self.topics.clear()
        self.faults.clear()
        self._rate_stamp = None
