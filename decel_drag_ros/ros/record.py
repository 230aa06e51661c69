"""
``decel-drag record``: live topics into an MCAP recording in the recording contract.

A small rclpy node subscribes with ``raw=True`` to the recording contract's topics as they
appear on the ROS graph (polled every :data:`POLL_PERIOD` s): ``/drop/airspeed``, every
``/drop/riser_load/*``, the node's outputs ``/decel_drag/*`` and ``/diagnostics`` (or exactly the
topics given with ``--topics``). Every message is written as received through
:class:`bag.RecordingWriter` (schemas from the installed ``.msg`` definitions, rosbag2's
``offered_qos_profiles``), with log time = the time DDS received it and publish time = the
publisher's source timestamp, both in ns of the system clock, as rosbag2 records them.

A topic is subscribed once it has a publisher, with that publisher's reliability (a reliable
subscription would never match a best-effort publisher). The contract's input topics are only
recorded with the contract's types (``/drop/airspeed`` TwistStamped, ``/drop/riser_load/*``
WrenchStamped); a topic with another type, several types or no installed definition is skipped
with one warning.

Ctrl-C, SIGTERM or ``--duration`` stop the recording: the executor goes on taking what DDS had
already received before the stop (at most :data:`DRAIN_TIMEOUT` s; later messages are not
written; a second Ctrl-C cuts this short), then the file is closed with its summary and the
exit status is 0. ``--drop-params`` writes the ``drop`` metadata record from a ROS 2 parameters
file such as ``config/<drop>.yaml``. The file carries rosbag2's ``rosbag2`` metadata record
naming ``$ROS_DISTRO`` (:data:`DEFAULT_ROS_DISTRO` when unset).
"""
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Dict, Optional, Sequence

from ..recording.bag import RecordingError, RecordingWriter
from ..contract import recording_type
from .parameters import load_params_file, resolve, split_known
from .play import message_class

#: wall-clock period of the graph poll for new topics, s
POLL_PERIOD = 0.1
#: KEEP_LAST depth of each subscription (several seconds of a 500 Hz load cell)
QUEUE_DEPTH = 10000
#: after the stop: no message received before it taken for this long (s) means the backlog is
#: written ...
DRAIN_IDLE = 0.2
#: ... and the taking stops this long (s) after the stop in any case
DRAIN_TIMEOUT = 10.0
#: topics recorded by default besides the contract's inputs
OUTPUT_PREFIX = '/decel_drag/'
DIAGNOSTICS_TOPIC = '/diagnostics'
_FOREVER = (1 << 63) - 1
#: the ROS distribution written into the rosbag2 record when ``$ROS_DISTRO`` is unset
DEFAULT_ROS_DISTRO = 'jazzy'


def recorded_by_default(topic: str) -> bool:
    """
    Return True for the topics recorded without ``--topics``.

    The contract's inputs and the node's outputs.
    """
    return (recording_type(topic) is not None or topic.startswith(OUTPUT_PREFIX)
            or topic == DIAGNOSTICS_TOPIC)


def _make_node_class():
    """Return the recorder node class (rclpy is imported only when recording)."""
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    class RecorderNode(Node):
        """
        Node ``decel_drag_record``: subscribes to topics as they appear, writes every message.

        Parameters
        ----------
        writer : bag.RecordingWriter
            Where the messages go (written from the executor's thread only).
        topics : sequence of str
            Exactly these topics; empty = :func:`recorded_by_default`.

        """

        def __init__(self, writer: RecordingWriter, topics: Sequence[str] = ()):
            super().__init__('decel_drag_record')
            self.writer = writer
            self.topics = frozenset(topics)
            self.counts: Dict[str, int] = {}
            #: system time (ns) after which received messages are no longer written
            self.stop_ns = _FOREVER
            #: monotonic time of the last message written, s
            self.last_written = time.monotonic()
            self._skipped = set()
            self._subscriptions_by_topic = {}
            self._steady = Clock(clock_type=ClockType.STEADY_TIME)
            self.create_timer(POLL_PERIOD, self.poll, clock=self._steady)
            self.poll()

        def wanted(self, topic: str) -> bool:
            """Return whether ``topic`` is to be recorded."""
            return topic in self.topics if self.topics else recorded_by_default(topic)

        def poll(self) -> None:
            """Subscribe to every wanted topic that has appeared on the graph with a publisher."""
            for topic, types in self.get_topic_names_and_types():
                if topic in self._subscriptions_by_topic or topic in self._skipped \
                        or not self.wanted(topic):
                    continue
                publishers = self.get_publishers_info_by_topic(topic)
                if not publishers:
                    continue   # only subscribers so far: wait to see the publishers' QoS
                reason = self._subscribe(topic, types, publishers)
                if reason:
                    self._skipped.add(topic)
                    self.get_logger().warning(f'not recording {topic}: {reason}')

        def _subscribe(self, topic: str, types, publishers) -> Optional[str]:
            """Subscribe to ``topic`` and add its channel; returns why not, or None."""
            if len(types) != 1:
                return f'it has several types ({", ".join(types)})'
            (msgtype,) = types
            expected = recording_type(topic)
            if expected and msgtype != expected:
                return f'it has type {msgtype}, the recording contract\'s is {expected}'
            best_effort = any(p.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
                              for p in publishers)
            try:
                msg_class = message_class(msgtype)
                self.writer.add_channel(topic, msgtype,
                                        'best_effort' if best_effort else 'reliable')
            except (ValueError, RecordingError) as exc:
                return str(exc)
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=QUEUE_DEPTH,
                             reliability=(ReliabilityPolicy.BEST_EFFORT if best_effort
                                          else ReliabilityPolicy.RELIABLE),
                             durability=DurabilityPolicy.VOLATILE)
            self.counts[topic] = 0
            write, counts, monotonic, now_ns = self.writer.write, self.counts, time.monotonic, \
                time.time_ns

            def callback(raw, info, topic=topic):
                received = info['received_timestamp'] or now_ns()
                if received > self.stop_ns:
                    return
                write(topic, received, raw, info['source_timestamp'] or None)
                counts[topic] += 1
                self.last_written = monotonic()
            self._subscriptions_by_topic[topic] = self.create_subscription(
                msg_class, topic, callback, qos, raw=True)
            self.get_logger().info(f'recording {topic} ({msgtype}, '
                                   f'{"best_effort" if best_effort else "reliable"})')
            return None

    return RecorderNode


def _spin(executor, failure: list) -> None:
    """
    Spin ``executor`` until it is shut down.

    An exception out of a callback goes to ``failure``.
    """
    from rclpy.executors import ExternalShutdownException
    try:
        executor.spin()
    except ExternalShutdownException:
        pass
    except Exception as exc:   # e.g. the disk filled up: reported by run()
        failure.append(exc)


class StopRequests:
    """
    A signal handler counting Ctrl-C / SIGTERM.

    The first stops the recording, the second the draining too. (It only counts: a lock taken in a
    signal handler can deadlock.)
    """

    def __init__(self):
        self.count = 0

    def __call__(self, *_) -> None:
        self.count += 1


def record(writer: RecordingWriter, topics: Sequence[str] = (), duration: Optional[float] = None,
           stop: Optional[StopRequests] = None) -> Dict[str, int]:
    """
    Record into ``writer`` until a stop is requested or ``duration`` s (wall clock) passed.

    ``rclpy`` must be initialised, preferably without its signal handlers (they would shut the
    context down before the executor has taken what was already received). Returns the number of
    messages written per topic.

    Raises
    ------
    RecordingError
        When writing failed.

    """
    from rclpy.executors import SingleThreadedExecutor
    stop = stop or StopRequests()
    # SingleThreadedExecutor: the EventsExecutor of Jazzy fails on callbacks taking message info
    executor = SingleThreadedExecutor()
    node = _make_node_class()(writer, topics)
    failure: list = []
    spinner = None
    try:
        executor.add_node(node)
        spinner = threading.Thread(target=_spin, args=(executor, failure), daemon=True)
        spinner.start()
        deadline = math.inf if duration is None else time.monotonic() + duration
        while spinner.is_alive() and not stop.count and time.monotonic() < deadline:
            time.sleep(0.05)
        node.stop_ns = time.time_ns()
        stopped = time.monotonic()
        # the backlog: what DDS received before the stop but the executor has not taken yet
        while (spinner.is_alive() and stop.count < 2
               and time.monotonic() - stopped < DRAIN_TIMEOUT
               and time.monotonic() - max(stopped, node.last_written) < DRAIN_IDLE):
            time.sleep(0.02)
    finally:
        executor.shutdown(timeout_sec=DRAIN_TIMEOUT)
        if spinner is not None:
            spinner.join(timeout=DRAIN_TIMEOUT)
        node.destroy_node()
    if failure:
        raise RecordingError(f'writing {writer.path} failed: {failure[0]}')
    return dict(node.counts)


def add_arguments(parser) -> None:
    """``decel-drag record -o FILE.mcap [--topics T ...] [--duration S] [--drop-params FILE]``."""
    parser.add_argument('-o', '--output', required=True, metavar='FILE.mcap',
                        help='output recording (overwritten)')
    parser.add_argument('--topics', nargs='+', metavar='T',
                        help='record exactly these topics (default: /drop/airspeed, '
                             '/drop/riser_load/*, /decel_drag/* and /diagnostics)')
    parser.add_argument('--duration', type=float, metavar='S',
                        help='stop after S seconds (default: at Ctrl-C or SIGTERM)')
    parser.add_argument('--drop-params', metavar='FILE.yaml',
                        help='ROS 2 parameters file whose drop parameters go into the "drop" '
                             'metadata record')


def _drop_metadata(path) -> Dict[str, str]:
    """Return the ``drop`` metadata record of the drop parameters in the params file ``path``."""
    known, _ = split_known(load_params_file(path))
    return resolve(known).drop.to_metadata()


def run(args) -> int:
    """Record until stopped; returns 0 (a one-line CliError for bad input)."""
    from ..errors import CliError
    if args.duration is not None and not args.duration > 0:
        raise CliError(f'--duration must be > 0 s (got {args.duration})')
    output = Path(args.output)
    if output.is_dir() or not output.parent.is_dir():
        raise CliError(f'-o {output}: not a file in an existing directory')
    try:
        metadata = _drop_metadata(args.drop_params) if args.drop_params else None
    except ValueError as exc:
        raise CliError(f'--drop-params: {exc}') from None
    import rclpy
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.signals import SignalHandlerOptions
    from rclpy.validate_full_topic_name import validate_full_topic_name
    topics = list(dict.fromkeys(args.topics or ()))
    try:
        for topic in topics:
            validate_full_topic_name(topic)
    except InvalidTopicNameException as exc:
        lines = str(exc).splitlines() + ['']
        raise CliError(f'--topics: {lines[0]} {lines[1].strip()}') from None
    try:
        writer = RecordingWriter(output,
                                 ros_distro=os.environ.get('ROS_DISTRO') or DEFAULT_ROS_DISTRO)
    except OSError as exc:
        raise CliError(f'cannot write {output}: {exc.strerror or exc}') from None
    # Ctrl-C and SIGTERM request the stop (also when a shell started us in the background with
    # SIGINT ignored); rclpy's own handlers would shut the context down at once and lose what
    # DDS had already received
    stop = StopRequests()
    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    try:
        if metadata:
            writer.add_metadata('drop', metadata)
        counts = record(writer, topics, args.duration, stop)
    except RecordingError as exc:
        raise CliError(str(exc)) from None
    finally:
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        writer.close()
    total = sum(counts.values())
    print(f'decel-drag record: {total} messages on {len(counts)} topics written to {output}',
          file=sys.stderr)
    for topic, count in sorted(counts.items()):
        print(f'  {topic}: {count}', file=sys.stderr)
    return 0
