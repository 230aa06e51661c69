"""
``decel-drag play``: publish a recording over DDS, paced by its log times.

Messages go out raw (their stored CDR bytes, on publishers of their recorded types), so a
subscriber receives exactly what was recorded. With ``--clock``, ``rosgraph_msgs/Clock`` at the
message's log time is published on ``/clock`` before every message, as
``ros2 bag play --clock-topics-all`` does, so a node under ``use_sim_time`` follows the
recording's time. Before the first message the player waits (up to :data:`WAIT_FOR_SUBSCRIBERS`
s) until every publisher of a contract input topic (``/drop/...``) is matched, and at the end
until every reliable subscriber has acknowledged everything, so that nothing is lost at either
end. ``--namespace NS`` publishes every recorded topic under ``NS`` (``/drop/airspeed`` as
``/NS/drop/airspeed``), for a node running in that namespace; ``/clock`` stays global.
"""
import importlib
import math
import sys
import time
from typing import Dict, List

from ..recording.bag import Recording, RecordingError
from ..recording.cdr import encode_clock

#: longest wait for subscribers before playing anyway, s
WAIT_FOR_SUBSCRIBERS = 10.0
#: longest wait for the subscribers' acknowledgements at the end, s
WAIT_FOR_ACKS = 10.0
#: a message is published when its due time is no more than this far ahead, s
PACING_SLACK = 0.0005
CLOCK_TOPIC = '/clock'
#: the recording contract's input topics: the player waits for their subscribers (not for
#: subscribers of /truth/... or other topics nobody may listen to)
CONTRACT_PREFIX = '/drop/'
QUEUE_DEPTH = 1000


def message_class(msgtype: str):
    """
    Return the Python class of a ROS message type name such as ``geometry_msgs/msg/TwistStamped``.

    Raises
    ------
    ValueError
        When the type is malformed or its package is not installed.

    """
    parts = msgtype.split('/')
    if len(parts) != 3 or parts[1] != 'msg':
        raise ValueError(f'malformed message type {msgtype!r}')
    try:
        return getattr(importlib.import_module(f'{parts[0]}.msg'), parts[2])
    except (ImportError, AttributeError):
        raise ValueError(f'message type {msgtype} is not installed') from None


def select_topics(recording: Recording, topics) -> List[str]:
    """
    Return the recording's topics to play (all, or those named).

    Raises ValueError for unknown names.
    """
    if not topics:
        return sorted(recording.channels)
    unknown = [t for t in topics if t not in recording.channels]
    if unknown:
        raise ValueError(f'topic(s) not in the recording: {", ".join(unknown)} '
                         f'(it has {", ".join(sorted(recording.channels))})')
    return list(dict.fromkeys(topics))


def namespaced(topic: str, namespace: str = '') -> str:
    """``topic`` (absolute) under ``namespace`` ('' or '/': unchanged)."""
    base = namespace.strip('/')
    return f'/{base}{topic}' if base else topic


def check_namespace(namespace: str) -> str:
    """
    ``namespace`` as an absolute ROS namespace (``t1`` and ``/t1/`` are ``/t1``).

    Raises
    ------
    ValueError
        When it is not made of ROS name tokens.

    """
    tokens = namespace.strip('/').split('/') if namespace.strip('/') else []
    for token in tokens:
        if not token or not (token[0].isalpha() or token[0] == '_') or not all(
                c.isalnum() or c == '_' for c in token):
            raise ValueError(f'--namespace {namespace!r} is not a ROS namespace '
                             f'(tokens of letters, digits and _ separated by /)')
    return '/' + '/'.join(tokens)


def play(recording: Recording, node, topics: List[str], rate: float = 1.0, clock: bool = False,
         loop: bool = False, start_offset: float = 0.0, wait: float = WAIT_FOR_SUBSCRIBERS,
         namespace: str = '') -> int:
    """
    Publish ``topics`` of ``recording`` through ``node``; returns the number of messages sent.

    Parameters
    ----------
    recording : bag.Recording
        The recording played.
    node : rclpy.node.Node
        The node whose publishers send the messages.
    topics : list of str
        The recorded topics to publish.
    rate : float
        Playback speed factor (> 0): log-time intervals are divided by it.
    clock : bool
        Publish ``/clock`` before every message.
    loop : bool
        Start over at the end (until interrupted).
    start_offset : float
        Skip the first ``start_offset`` s of log time.
    wait : float
        Longest wait for subscribers, s.
    namespace : str
        Publish every topic under this namespace ('' = as recorded).

    """
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=QUEUE_DEPTH,
                     reliability=ReliabilityPolicy.RELIABLE)
    publishers: Dict[str, object] = {
        topic: node.create_publisher(message_class(recording.channels[topic]),
                                     namespaced(topic, namespace), qos)
        for topic in topics}
    clock_publisher = node.create_publisher(Clock, CLOCK_TOPIC, qos) if clock else None
    contract = [p for t, p in publishers.items() if t.startswith(CONTRACT_PREFIX)]
    _wait_for_subscribers(node, contract or list(publishers.values()), wait)
    sent = 0
    while True:
        sent += _play_once(recording, publishers, clock_publisher, rate, start_offset)
        if not loop:
            break
    for publisher in [*publishers.values(), *([clock_publisher] if clock_publisher else [])]:
        publisher.wait_for_all_acked(_duration(WAIT_FOR_ACKS))
    return sent


def _duration(seconds: float):
    from rclpy.duration import Duration
    return Duration(nanoseconds=int(seconds * 1e9))


def _wait_for_subscribers(node, publishers, wait: float) -> None:
    deadline = time.monotonic() + wait
    while time.monotonic() < deadline:
        if all(p.get_subscription_count() > 0 for p in publishers):
            time.sleep(0.2)   # let the subscribers' side of the discovery settle too
            return
        time.sleep(0.05)
    missing = [p.topic_name for p in publishers if p.get_subscription_count() == 0]
    if missing:
        node.get_logger().warning(f'no subscriber after {wait:g} s on {", ".join(missing)}; '
                                  f'playing anyway')


def _play_once(recording, publishers, clock_publisher, rate, start_offset) -> int:
    first = None
    start_wall = None
    sent = 0
    sleep, monotonic = time.sleep, time.monotonic
    for message in recording.messages(topics=list(publishers)):
        if first is None:
            first = message.log_time_ns + int(start_offset * 1e9)
        if message.log_time_ns < first:
            continue
        if start_wall is None:
            start_wall = monotonic()
        due = start_wall + (message.log_time_ns - first) * 1e-9 / rate
        ahead = due - monotonic()
        while ahead > PACING_SLACK:   # in steps: a slow rate never overflows sleep()
            sleep(min(ahead, 1.0))
            ahead = due - monotonic()
        if clock_publisher is not None:
            clock_publisher.publish(encode_clock(message.log_time_ns))
        publishers[message.topic].publish(bytes(message.data))
        sent += 1
    return sent


def add_arguments(parser) -> None:
    """
    Add the arguments of ``decel-drag play``.

    ``decel-drag play BAG [--rate R] [--clock] [--loop] [--start-offset S] [--topics T...]
    [--namespace NS]``.
    """
    parser.add_argument('bag', help='recording: an .mcap file or a rosbag2 bag directory')
    parser.add_argument('--rate', type=float, default=1.0,
                        help='playback speed factor, finite and > 0 (default 1)')
    parser.add_argument('--clock', action='store_true',
                        help='publish /clock before every message (for use_sim_time)')
    parser.add_argument('--loop', action='store_true', help='play again and again')
    parser.add_argument('--start-offset', type=float, default=0.0, metavar='S',
                        help='skip the first S seconds of the recording '
                        '(0 <= S <= its length)')
    parser.add_argument('--topics', nargs='+', metavar='T',
                        help='play only these topics (as recorded)')
    parser.add_argument('--namespace', default='', metavar='NS',
                        help='publish every topic under namespace NS (/drop/airspeed as '
                        '/NS/drop/airspeed), for a decel-drag-node run with -r __ns:=/NS; '
                        '/clock stays global')


def run(args) -> int:
    """Play ``args.bag``; returns 0 (a one-line CliError for bad input)."""
    from ..errors import CliError
    if not (math.isfinite(args.rate) and args.rate > 0):
        raise CliError(f'--rate must be a finite number > 0 (got {args.rate})')
    if not (math.isfinite(args.start_offset) and args.start_offset >= 0):
        raise CliError(f'--start-offset must be a finite number >= 0 s (got {args.start_offset})')
    try:
        namespace = check_namespace(args.namespace)
        recording = Recording(args.bag)
        recording.check_contract()
        topics = select_topics(recording, args.topics)
        for topic in topics:
            message_class(recording.channels[topic])
        # every message read once: damage is reported before anything is sent
        first = last = None
        for message in recording.messages(topics=topics):
            if first is None:
                first = message.log_time_ns
            last = message.log_time_ns
    except (RecordingError, ValueError) as exc:
        raise CliError(str(exc)) from None
    span = 0.0 if first is None else (last - first) * 1e-9
    if args.start_offset > span:
        raise CliError(f'--start-offset {args.start_offset:g} s is beyond the end of the '
                       f'recording (its messages span {span:.3f} s of log time)')
    for warning in recording.warnings:
        print(f'decel-drag play: warning: {warning}', file=sys.stderr)
    import rclpy
    from rclpy.executors import ExternalShutdownException
    rclpy.init(args=[])
    node = rclpy.create_node('decel_drag_play')
    try:
        sent = play(recording, node, topics, rate=args.rate, clock=args.clock, loop=args.loop,
                    start_offset=args.start_offset, namespace=namespace)
    except RecordingError as exc:
        raise CliError(str(exc)) from None
    except (ExternalShutdownException, KeyboardInterrupt):
        return 130
    except Exception:
        if not rclpy.ok():   # Ctrl-C shut the context down under a publish ("context is invalid")
            return 130
        raise
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    print(f'decel-drag play: {sent} messages published from {recording.path.name}',
          file=sys.stderr)
    return 0
