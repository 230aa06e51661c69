"""
Publisher process of ``decel-drag bench``: a drop's input stream, looped, at a chosen rate.

Run as ``python -m decel_drag_ros.bench.bench_publisher BAG --rate R --duration D``. It publishes
the recording's contract inputs (``/drop/airspeed`` and every ``/drop/riser_load/<cell>``, raw
CDR, their recorded mix) with the recording's own relative timing compressed or stretched so
that the total input rate is ``R`` messages/s. The drop is looped; each pass shifts every
``header.stamp`` forward by the drop's length, so stamps advance like a real (repeated) drop
and the estimator never sees time go backwards. It waits until every topic has ``--subscribers``
matched subscriptions, publishes for ``D`` s of wall time, and prints one JSON line: per-topic
counts, start and end (``time.monotonic_ns``, system-wide on Linux) and, with
``--record-airspeed``, the publication time of each airspeed message by its stamp, which is
what the latency measurement matches ``/decel_drag/drag`` against.
"""
import argparse
import json
import sys
import time
from typing import List, NamedTuple, Tuple

from ..recording.bag import AIRSPEED_TOPIC, Recording
from ..recording.cdr import decode_stamped6, encode_stamped6

#: input QoS history depth of the bench's publishers (reliable, volatile)
PUBLISHER_DEPTH = 100


class InputStream(NamedTuple):
    """
    One pass of a recording's contract inputs, ready to be re-stamped and published.

    Attributes
    ----------
    topics : list of (str, str)
        (topic, message type) of each input channel; ``entries`` refer to them by index.
    entries : list of tuple
        ``(topic_index, offset_ns, stamp_ns, frame_id, values)`` in log-time order;
        ``offset_ns`` is the log time since the first message, ``stamp_ns`` the header stamp.
    period_ns : int
        Length of one pass (ns): the span of the log times plus one mean message spacing,
        so that consecutive passes neither overlap nor leave a gap.
    log_start_ns : int
        Log time of the first message, ns.

    """

    topics: List[Tuple[str, str]]
    entries: list
    period_ns: int
    log_start_ns: int

    @property
    def natural_rate(self) -> float:
        """Total input rate of the recording itself, messages/s."""
        return len(self.entries) / (self.period_ns * 1e-9)


def load_input_stream(path) -> InputStream:
    """
    Read a recording's contract inputs into an :class:`InputStream`.

    The contract inputs are the airspeed and riser-load topics.

    Raises
    ------
    decel_drag_ros.recording.bag.RecordingError
        Unreadable recording or one without the contract's inputs.
    ValueError
        Fewer than two input messages (no timing to repeat).

    """
    recording = Recording(path)
    recording.check_contract()
    names = [AIRSPEED_TOPIC] + recording.riser_topics() if AIRSPEED_TOPIC in recording.channels \
        else recording.riser_topics()
    index = {topic: i for i, topic in enumerate(names)}
    entries, first = [], None
    for message in recording.messages(names):
        stamp_s, frame_id, *values = decode_stamped6(message.data)
        if first is None:
            first = message.log_time_ns
        entries.append((index[message.topic], message.log_time_ns - first, round(stamp_s * 1e9),
                        frame_id, tuple(values)))
    if len(entries) < 2:
        raise ValueError(
            f'{path}: {len(entries)} input messages, at least 2 are needed to loop a drop')
    span = entries[-1][1]
    return InputStream([(t, recording.channels[t]) for t in names], entries,
                       span + max(span // (len(entries) - 1), 1), first)


def publish_stream(node, stream: InputStream, rate: float, duration: float, subscribers: int,
                   record_airspeed: bool, match_timeout: float = 20.0) -> dict:
    """
    Publish ``stream`` at ``rate`` messages/s for ``duration`` s of wall time; return the report.

    Message ``k`` of pass ``j`` is due ``(j * period + offset_k) * natural_rate / rate`` after
    the start; everything due is published at once, then the process sleeps until the next is
    due (no busy wait: on a 2-core machine the subscriber needs the other core).

    Raises
    ------
    TimeoutError
        When a topic has fewer than ``subscribers`` matched subscriptions after
        ``match_timeout`` s.

    """
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from geometry_msgs.msg import TwistStamped, WrenchStamped
    classes = {'geometry_msgs/msg/TwistStamped': TwistStamped,
               'geometry_msgs/msg/WrenchStamped': WrenchStamped}
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=PUBLISHER_DEPTH,
                     reliability=ReliabilityPolicy.RELIABLE)
    publishers = [node.create_publisher(classes[msgtype], topic, qos)
                  for topic, msgtype in stream.topics]
    deadline = time.monotonic() + match_timeout
    while any(p.get_subscription_count() < subscribers for p in publishers):
        if time.monotonic() > deadline:
            missing = [t for (t, _), p in zip(stream.topics, publishers)
                       if p.get_subscription_count() < subscribers]
            raise TimeoutError(f'no {subscribers} matched subscriber(s) on {", ".join(missing)} '
                               f'after {match_timeout:g} s')
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(0.5)  # let the subscribers' side of the match settle too

    entries, n, period = stream.entries, len(stream.entries), stream.period_ns
    scale = stream.natural_rate / rate
    airspeed_index = next((i for i, (t, _) in enumerate(stream.topics) if t == AIRSPEED_TOPIC), -1)
    counts = [0] * len(stream.topics)
    airspeed_times = []
    publish = [p.publish for p in publishers]
    monotonic_ns, sleep = time.monotonic_ns, time.sleep
    duration_ns = int(duration * 1e9)
    start = monotonic_ns()
    k = 0
    while True:
        loop, i = divmod(k, n)
        due = int((loop * period + entries[i][1]) * scale)
        if due >= duration_ns:
            break
        wait = start + due - monotonic_ns()
        if wait > 0:
            sleep(wait * 1e-9)
        topic_index, _, stamp_ns, frame_id, values = entries[i]
        stamp_ns += loop * period
        data = encode_stamped6(stamp_ns, frame_id, values)
        if topic_index == airspeed_index and record_airspeed:
            airspeed_times.append((stamp_ns, monotonic_ns()))
        publish[topic_index](data)
        counts[topic_index] += 1
        k += 1
    end = monotonic_ns()
    from rclpy.duration import Duration
    ack_deadline = time.monotonic() + 5.0
    for publisher in publishers:  # reliable delivery of the tail before the process exits
        publisher.wait_for_all_acked(Duration(seconds=max(ack_deadline - time.monotonic(), 0.0)))
    return {
        'counts': {topic: c for (topic, _), c in zip(stream.topics, counts)},
        'published': k,
        'start_ns': start,
        'end_ns': end,
        'target_rate': rate,
        'achieved_rate': k / max((end - start) * 1e-9, 1e-9),
        'airspeed_times': airspeed_times,
    }


def main(argv=None) -> int:
    """Entry point of the publisher process (see the module docstring)."""
    parser = argparse.ArgumentParser(prog='python -m decel_drag_ros.bench.bench_publisher',
                                     description=__doc__.strip().splitlines()[0])
    parser.add_argument('bag', help='drop recording whose inputs are published')
    parser.add_argument('--rate', type=float, required=True, help='total input rate, messages/s')
    parser.add_argument('--duration', type=float, required=True, help='publishing time, s')
    parser.add_argument('--subscribers', type=int, default=1,
                        help='matched subscriptions to wait for on every topic')
    parser.add_argument('--record-airspeed', action='store_true',
                        help='report each airspeed publication time')
    args = parser.parse_args(argv)
    if not (args.rate > 0 and args.duration > 0):
        parser.error('--rate and --duration must be positive')
    stream = load_input_stream(args.bag)
    import rclpy
    rclpy.init(args=[])
    node = rclpy.create_node('decel_drag_bench_publisher')
    try:
        report = publish_stream(node, stream, args.rate, args.duration, args.subscribers,
                                args.record_airspeed)
    except TimeoutError as exc:
        print(f'bench_publisher: {exc}', file=sys.stderr)
        return 3
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    print(json.dumps(report), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
