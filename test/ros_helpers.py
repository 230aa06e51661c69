"""Shared by the DDS tests: the project's console scripts as processes, and an output listener."""
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import decel_drag_ros

BIN = Path(sys.prefix) / 'bin'
#: console script -> the module whose ``main()`` it runs (setup.py's entry points)
ENTRY_POINTS = {'decel-drag-node': 'decel_drag_ros.ros.node',
                'decel-drag': 'decel_drag_ros.commands.cli'}
#: whether the package under test is the installed one (not a working tree on PYTHONPATH)
INSTALLED = Path(decel_drag_ros.__file__).resolve().is_relative_to(Path(sys.prefix).resolve())


def script(name):
    """
    Command line of one of the package's console scripts.

    The venv's script when the package under test is the installed one, else ``-m`` of its
    entry point's module (a working tree on ``PYTHONPATH`` may have moved it).
    """
    path = BIN / name
    if INSTALLED and path.exists():
        return [sys.executable, str(path)]
    return [sys.executable, '-m', ENTRY_POINTS[name]]


def env(domain=None):
    """
    Return the tests' environment for child processes.

    Loopback DDS, this run's domain (set by conftest) or ``domain``, the same ``decel_drag_ros`` as
    this process (installed, or ``PYTHONPATH``).
    """
    result = dict(os.environ)
    result['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    result['PYTHONUNBUFFERED'] = '1'
    if domain is not None:
        result['ROS_DOMAIN_ID'] = str(domain)
    return result


#: input_order_window of the nodes whose live estimate a test compares with the replay's: on a
#: loaded 2-core machine Fast DDS drops shared-memory samples of a starved reader and its reliable
#: repair delivers them up to ~3 s late; the node then waits that long for a late topic
ORDER_WINDOW = 5.0


def quiet_domain(settle=1.5, tries=4):
    """
    Return a ROS domain with no other node on it, this run's own first.

    For tests that count the messages on the contract topics: another run on the same machine
    sharing the domain would add its own. Each candidate is watched for ``settle`` s.
    """
    import random
    import rclpy
    candidates = [int(os.environ.get('ROS_DOMAIN_ID', '0'))]
    candidates += random.Random(os.getpid()).sample(
        [d for d in range(1, 102) if d != candidates[0]], tries - 1)
    for domain in candidates:
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain)
        node = rclpy.create_node('decel_drag_test_domain_probe', context=context)
        try:
            time.sleep(settle)
            others = [n for n, _ in node.get_node_names_and_namespaces()
                      if n != 'decel_drag_test_domain_probe']
        finally:
            node.destroy_node()
            rclpy.try_shutdown(context=context)
        if not others:
            return domain
    return candidates[0]


def run(name, *args, timeout=120, domain=None, **kwargs):
    """Run a console script to completion; returns the CompletedProcess (text)."""
    return subprocess.run(script(name) + [str(a) for a in args], env=env(domain),
                          capture_output=True, text=True, timeout=timeout, **kwargs)


def start(name, *args, domain=None):
    """Start a console script in the background (stdout/stderr captured)."""
    return subprocess.Popen(script(name) + [str(a) for a in args], env=env(domain),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def stop(process, timeout=10.0):
    """SIGINT a process started by :func:`start`; returns (returncode, stdout, stderr)."""
    if process.poll() is None:
        process.send_signal(2)
    try:
        out, err = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        out, err = process.communicate()
    return process.returncode, out, err


class Listener:
    """Subscribes (own rclpy context, background executor) to the node's four outputs."""

    def __init__(self, domain=None):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from nav_msgs.msg import Path as PathMsg
        from std_msgs.msg import Float64MultiArray
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node('decel_drag_test_listener', context=self.context)
        self.lock = threading.Lock()
        self.messages = {'drag': [], 'forecast': [], 'trajectory': [], 'diagnostics': [],
                         'estimate': []}
        for key, msgtype, topic in (('drag', WrenchStamped, '/decel_drag/drag'),
                                    ('forecast', Float64MultiArray, '/decel_drag/forecast'),
                                    ('trajectory', PathMsg, '/decel_drag/trajectory'),
                                    ('diagnostics', DiagnosticArray, '/diagnostics')):
            self.node.create_subscription(msgtype, topic, self._keep(key), 1000)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def subscribe_latched_estimate(self, topic='/decel_drag/estimate'):
        """Subscribe now, transient-local, to the latched estimate (into ``messages``)."""
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Float64MultiArray
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.node.create_subscription(Float64MultiArray, topic, self._keep('estimate'), qos)

    def _keep(self, key):
        def callback(msg):
            with self.lock:
                self.messages[key].append(msg)
        return callback

    def _spin(self):
        try:
            self.executor.spin()
        except Exception:   # context shut down
            pass

    def status(self, name):
        """Key/values of the newest diagnostics status ``name`` (None if none yet)."""
        with self.lock:
            arrays = list(self.messages['diagnostics'])
        for array in reversed(arrays):
            for status in array.status:
                if status.name == name:
                    values = {kv.key: kv.value for kv in status.values}
                    return values, status.level[0], status.message
        return None

    def wait_for(self, predicate, timeout):
        """Poll ``predicate()`` until true or ``timeout`` s; returns its last value."""
        deadline = time.monotonic() + timeout
        value = predicate()
        while not value and time.monotonic() < deadline:
            time.sleep(0.1)
            value = predicate()
        return value

    def close(self):
        import rclpy
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self.thread.join(timeout=5)


def finite(values):
    """Return True when every value is a finite number."""
    return all(math.isfinite(v) for v in values)
