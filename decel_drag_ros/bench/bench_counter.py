"""
Counting subscriber of ``decel-drag bench``: the rclpy limit the node is measured against.

Run as ``python -m decel_drag_ros.bench.bench_counter TOPIC:TYPE ... [--depth N]``.
It subscribes to every topic with ``raw=True`` (the bytes are not even looked at), counts the
messages and the ``time.monotonic_ns`` of the last arrival, prints ``ready`` once subscribed
and, when a line arrives on stdin (or stdin closes), one JSON line ``{"counts": {topic: n},
"last_ns": t}`` and exits. The QoS (reliable, keep-last ``depth``) and the executor are those
of the node (rclpy's default SingleThreadedExecutor), so that the two differ only in what the
callbacks do.
"""
import argparse
import json
import os
import sys
import threading

from ..ros.parameters import PARAMETERS


def main(argv=None) -> int:
    """Entry point of the counting process (see the module docstring)."""
    parser = argparse.ArgumentParser(prog='python -m decel_drag_ros.bench.bench_counter',
                                     description=__doc__.strip().splitlines()[0])
    parser.add_argument('topics', nargs='+', metavar='TOPIC:TYPE',
                        help='e.g. /drop/airspeed:geometry_msgs/msg/TwistStamped')
    parser.add_argument('--depth', type=int, default=PARAMETERS['input_queue_depth'].default,
                        help="keep-last history depth (reliable); default: the node's "
                             'input_queue_depth')
    args = parser.parse_args(argv)
    import importlib
    import time

    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    rclpy.init(args=[])
    node = rclpy.create_node('decel_drag_bench_counter')
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=args.depth,
                     reliability=ReliabilityPolicy.RELIABLE)
    counts = {}
    last = [0]
    monotonic_ns = time.monotonic_ns

    def counter(topic):
        counts[topic] = 0

        def callback(_raw):
            counts[topic] += 1
            last[0] = monotonic_ns()
        return callback

    for spec in args.topics:
        topic, _, msgtype = spec.partition(':')
        package, _, name = msgtype.rpartition('/')
        cls = getattr(importlib.import_module(package.replace('/', '.')), name)
        node.create_subscription(cls, topic, counter(topic), qos, raw=True)

    def report():
        sys.stdin.readline()
        print(json.dumps({'counts': dict(counts), 'last_ns': last[0]}), flush=True)
        os._exit(0)  # nothing left to flush or release; no executor shutdown race

    threading.Thread(target=report, daemon=True).start()
    print('ready', flush=True)
    rclpy.spin(node)
    return 0


if __name__ == '__main__':
    sys.exit(main())
