"""
Live (DDS) part of ``decel-drag bench``: lossless input rate, latency and memory of the node.

Every measurement runs separate processes on loopback DDS (``ROS_AUTOMATIC_DISCOVERY_RANGE=
LOCALHOST``, the bench's own ``ROS_DOMAIN_ID``):

- a publisher (:mod:`bench_publisher`) replaying a drop's inputs at a chosen total rate;
- the subscriber under test: the ``decel_drag`` node, or the bare counting subscriber
  (:mod:`bench_counter`) with the node's QoS and executor, the limit it is compared with;
- a probe in this process (own rclpy context, background thread) receiving ``/decel_drag/drag``
  (raw) and ``/diagnostics`` from the node.

A trial at rate R is *lossless* when the subscriber received every message published (the
counter's own counts; the node's ``<topic> received`` values of its ``decel_drag: inputs``
diagnostics) and kept up, i.e. its backlog at the end of the run is at most
:data:`BACKLOG_GRACE`: for the counter, its last arrival after the last publication; for the
node, the median lag of its last :data:`TAIL_OUTPUTS` outputs made during the run, a lag being
an output's arrival minus the publication time of the input stamp it was made at (drag outputs
carry their airspeed sample's stamp; ``/diagnostics``, emitted every ``diagnostics_period`` of
input time in every phase, the stamp of the input that triggered them). A subscriber slower
than R by more than GRACE / duration builds up a backlog that fails this.
"""
import os
import subprocess
import sys
import tempfile
import threading
import time
from statistics import median
from typing import Callable, Dict, List, NamedTuple, Optional

import numpy as np

#: the largest end-of-run backlog a lossless trial may have, s
BACKLOG_GRACE = 0.25
#: the node's last in-run outputs whose median lag is its end-of-run backlog
TAIL_OUTPUTS = 5
#: how long to wait for a process to come up, match, or report, s
START_TIMEOUT = 30.0
#: how long the node may take to publish its final input counts after the stream stops, s
COUNTS_TIMEOUT = 5.0


def ros_environment(domain_id: int) -> Dict[str, str]:
    """
    Return the environment of every process the bench starts.

    Loopback discovery, its own domain, and this very package first on the path (the processes run
    the code the bench runs).
    """
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(domain_id)
    package_root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env['PYTHONPATH'] = os.pathsep.join(p for p in (package_root, env.get('PYTHONPATH')) if p)
    return env


def search_max_rate(trial: Callable[[float], 'Trial'], start: float, cap: float, bisections: int,
                    on_trial: Callable[['Trial'], None] = lambda t: None,
                    attempts: int = 2) -> float:
    """
    Highest lossless rate (the achieved msg/s of the best lossless trial).

    Doubles from ``start`` while ``trial(rate)`` is lossless and ``rate <= cap``, then bisects
    ``bisections`` times between the last lossless and the first lossy rate (from 0 when
    ``start`` already loses). A rate counts as lossy only when ``attempts`` trials in a row at
    it lose: one stall of a shared machine must not end the search. Returns 0 when no trial
    was lossless.
    """
    def lossless(rate):
        for _ in range(max(attempts, 1)):
            result = trial(rate)
            on_trial(result)
            if result.lossless:
                return result
        return None

    good, bad, best = 0.0, None, 0.0
    rate = start
    while rate <= cap:
        result = lossless(rate)
        if result is None:
            bad = rate
            break
        good, best = rate, max(best, result.achieved)
        rate *= 2.0
    if bad is None:
        return best
    for _ in range(bisections):
        rate = 0.5 * (good + bad)
        result = lossless(rate)
        if result is not None:
            good, best = rate, max(best, result.achieved)
        else:
            bad = rate
    return best


def _python_command(module: str) -> List[str]:
    """``python -c`` running ``module``'s ``main()`` with this interpreter (and its sys.path)."""
    return [sys.executable, '-c', f'import sys; from {module} import main; sys.exit(main())']


def stop_process(process: subprocess.Popen, timeout: float = 5.0) -> None:
    """SIGINT, then SIGKILL if ``process`` has not exited within ``timeout`` s."""
    if process.poll() is None:
        process.send_signal(2)
        try:
            process.wait(timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def rss_mb(pid: int) -> float:
    """Resident set size of process ``pid`` (``VmRSS`` of /proc/<pid>/status), MiB."""
    with open(f'/proc/{pid}/status') as f:
        for line in f:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    raise ValueError(f'no VmRSS in /proc/{pid}/status')


class Trial(NamedTuple):
    """
    One fixed-rate run.

    Target and achieved total input rate (msg/s), messages published and lost, end-of-run backlog
    (s; None when unknown) and the verdict.
    """

    rate: float
    achieved: float
    published: int
    lost: int
    backlog: Optional[float]
    lossless: bool


class Probe:
    """
    The bench's own rclpy node (own context, background executor thread).

    Receives ``/decel_drag/drag`` raw and records each arrival (``time.monotonic_ns``) by its
    stamp in microseconds; records each ``/diagnostics`` arrival with its stamp (s) and the
    values of its ``decel_drag: inputs`` status.
    """

    def __init__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from ..recording.cdr import decode_stamped6
        from ..ros.ros_messages import DIAGNOSTICS_TOPIC, DRAG_TOPIC, INPUTS_STATUS
        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context)
        self.node = rclpy.create_node('decel_drag_bench_probe', context=self.context)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                         reliability=ReliabilityPolicy.RELIABLE)
        self.drag_arrivals: Dict[int, int] = {}
        #: (arrival_ns, header stamp s, inputs status values) of each /diagnostics
        self.diagnostics_arrivals: List[tuple] = []
        monotonic_ns = time.monotonic_ns

        def on_drag(raw):
            self.drag_arrivals[round(decode_stamped6(raw)[0] * 1e6)] = monotonic_ns()

        def on_diagnostics(msg):
            arrived = monotonic_ns()
            for status in msg.status:
                if status.name == INPUTS_STATUS:
                    values = {kv.key: kv.value for kv in status.values}
                    stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
                    self.diagnostics_arrivals.append((arrived, stamp, values))

        self.drag = self.node.create_subscription(
            WrenchStamped, DRAG_TOPIC, on_drag, qos, raw=True)
        self.diagnostics = self.node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                                         on_diagnostics, qos)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException
        try:
            self.executor.spin()
        except ExternalShutdownException:
            pass

    def reset(self) -> None:
        """Forget what was received (before a new node process)."""
        self.drag_arrivals = {}
        self.diagnostics_arrivals = []

    def received(self, topics) -> Optional[Dict[str, int]]:
        """Return the node's latest ``<topic> received`` counts for ``topics``; None before any."""
        if not self.diagnostics_arrivals:
            return None
        values = self.diagnostics_arrivals[-1][2]
        try:
            return {topic: int(values[f'{topic} received']) for topic in topics}
        except (KeyError, ValueError):
            return None

    def wait_for_node(self, process: subprocess.Popen, timeout: float = START_TIMEOUT) -> None:
        """
        Block until the node publishes ``/decel_drag/drag`` and ``/diagnostics`` to the probe.

        Raises
        ------
        RuntimeError
            The node exited, or did not appear within ``timeout`` s.

        """
        deadline = time.monotonic() + timeout
        while self.drag.get_publisher_count() < 1 or self.diagnostics.get_publisher_count() < 1:
            if process.poll() is not None:
                raise RuntimeError(f'the node exited with status {process.returncode} at start-up')
            if time.monotonic() > deadline:
                raise RuntimeError(f'the node did not appear on the graph within {timeout:g} s')
            time.sleep(0.05)

    def close(self) -> None:
        """Shut the probe's context down and join its thread."""
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)
        self._thread.join(2.0)


class LiveBench:
    """
    Runs the live measurements against one drop recording.

    Parameters
    ----------
    bag : str or Path
        Drop recording whose inputs are published (and whose ``drop`` metadata configures the
        node).
    domain_id : int
        ROS_DOMAIN_ID of every process.
    queue_depth : int
        Input queue depth of the node and of the counting subscriber.
    progress : callable
        ``progress(text)`` for one-line progress reports.

    """

    def __init__(self, bag, domain_id: int, queue_depth: int,
                 progress: Callable[[str], None]):
        from ..recording.bag import Recording
        from .bench_publisher import load_input_stream
        self.bag = str(bag)
        self.stream = load_input_stream(bag)
        self.topics = [topic for topic, _ in self.stream.topics]
        self.queue_depth = queue_depth
        self.drop = Recording(bag).drop_parameters().to_metadata()
        self.env = ros_environment(domain_id)
        self.progress = progress
        self.probe = Probe()

    def close(self) -> None:
        """Stop the probe."""
        self.probe.close()

    # -- processes -------------------------------------------------------------------------
    def _publish(self, rate: float, duration: float, record_airspeed: bool = False,
                 while_running: Optional[Callable[[], None]] = None) -> dict:
        """
        Run the publisher process to completion; returns its JSON report.

        ``while_running()`` is called about every 0.5 s while it publishes.
        """
        import json
        command = _python_command('decel_drag_ros.bench.bench_publisher') + [
            self.bag, '--rate', repr(rate), '--duration', repr(duration)]
        if record_airspeed:
            command.append('--record-airspeed')
        # files, not pipes: the report (every airspeed publication time) outgrows a pipe buffer
        with tempfile.TemporaryFile('w+') as out, tempfile.TemporaryFile('w+') as err:
            process = subprocess.Popen(command, env=self.env, stdout=out, stderr=err, text=True)
            limit = START_TIMEOUT + duration + 15.0
            deadline = time.monotonic() + limit
            while process.poll() is None:
                if time.monotonic() > deadline:
                    stop_process(process)
                    raise RuntimeError(f'the publisher did not finish within {limit:g} s')
                if while_running is not None:
                    while_running()
                time.sleep(0.5)
            out.seek(0)
            err.seek(0)
            if process.returncode != 0:
                raise RuntimeError(f'the publisher failed (status {process.returncode}): '
                                   f'{err.read().strip()[-500:]}')
            return json.loads(out.read().strip().splitlines()[-1])

    def _start_node(self) -> subprocess.Popen:
        riser_topics = '[' + ','.join(f"'{t}'" for t in self.topics[1:]) + ']'
        parameters = dict(self.drop, riser_load_topics=riser_topics,
                          input_queue_depth=str(self.queue_depth))
        command = _python_command('decel_drag_ros.ros.node') + ['--ros-args']
        for name, value in parameters.items():
            command += ['-p', f'{name}:={value}']
        self.probe.reset()
        process = subprocess.Popen(command, env=self.env, stdout=subprocess.DEVNULL,
                                   stderr=subprocess.PIPE, text=True)
        try:
            self.probe.wait_for_node(process)
        except RuntimeError as exc:
            stop_process(process)
            raise RuntimeError(f'{exc}: {process.stderr.read().strip()[-500:]}') from None
        return process

    def _start_counter(self) -> subprocess.Popen:
        command = _python_command('decel_drag_ros.bench.bench_counter') + [
            f'{topic}:{msgtype}' for topic, msgtype in self.stream.topics] + [
            '--depth', str(self.queue_depth)]
        process = subprocess.Popen(command, env=self.env, stdin=subprocess.PIPE,
                                   stdout=subprocess.PIPE, text=True)
        if process.stdout.readline().strip() != 'ready':
            stop_process(process)
            raise RuntimeError('the counting subscriber did not start')
        return process

    # -- trials ----------------------------------------------------------------------------
    def raw_trial(self, rate: float, duration: float) -> Trial:
        """Return the bare counting subscriber fed at ``rate`` msg/s for ``duration`` s."""
        import json
        counter = self._start_counter()
        try:
            report = self._publish(rate, duration)
            time.sleep(BACKLOG_GRACE)
            counter.stdin.write('\n')
            counter.stdin.flush()
            result = json.loads(counter.stdout.readline())
            counter.wait(5.0)   # it exits by itself once it has reported
        finally:
            stop_process(counter)
        lost = sum(max(report['counts'][t] - result['counts'].get(t, 0), 0) for t in self.topics)
        backlog = (result['last_ns'] - report['end_ns']) * 1e-9 if result['last_ns'] else None
        return self._verdict(rate, report, lost, backlog)

    def node_trial(self, rate: float, duration: float) -> Trial:
        """Return the ``decel_drag`` node fed at ``rate`` msg/s for ``duration`` s."""
        node = self._start_node()
        try:
            report = self._publish(rate, duration, record_airspeed=True)
            received = self._final_counts(report)
        finally:
            stop_process(node)
        lost = sum(report['counts'][t] - (received or {}).get(t, 0) for t in self.topics)
        lags = [lag for _, lag in sorted(self._output_lags(report))[-TAIL_OUTPUTS:]]
        return self._verdict(rate, report, max(lost, 0), median(lags) if lags else None)

    def _final_counts(self, report: dict) -> Optional[Dict[str, int]]:
        """
        Return the node's input counts once they equal what was published, or once stable.

        Stable is two ``/diagnostics`` after the end of the run agreeing (nothing more is
        coming); at the latest after :data:`COUNTS_TIMEOUT` s.
        """
        deadline = time.monotonic() + COUNTS_TIMEOUT
        while True:
            received = self.probe.received(self.topics)
            if received is not None and all(received[t] >= report['counts'][t]
                                            for t in self.topics):
                return received
            after = [totals for arrived, _, totals in self.probe.diagnostics_arrivals
                     if arrived > report['end_ns']]
            if (len(after) >= 2 and after[-1] == after[-2]) or time.monotonic() > deadline:
                return received
            time.sleep(0.05)

    @staticmethod
    def _verdict(rate: float, report: dict, lost: int, backlog: Optional[float]) -> Trial:
        ok = lost == 0 and backlog is not None and backlog <= BACKLOG_GRACE
        return Trial(rate, report['achieved_rate'], report['published'], lost, backlog, ok)

    def _output_lags(self, report: dict) -> List[tuple]:
        """
        (stamp s, lag s) of each output made during the run.

        The drag outputs (latency) and each in-run ``/diagnostics`` (arrival minus the publication
        time of its stamp, interpolated between the airspeed messages' stamps and publication
        times).
        """
        lags = [(stamp_ns * 1e-9, latency * 1e-3)
                for stamp_ns, latency in self._latencies(report, stamps=True)]
        times = np.asarray(report['airspeed_times'], dtype=float).reshape(-1, 2) * 1e-9
        if len(times) >= 2:
            lags += [(stamp, arrived * 1e-9 - float(np.interp(stamp, times[:, 0], times[:, 1])))
                     for arrived, stamp, _ in self.probe.diagnostics_arrivals
                     if times[0, 0] <= stamp <= times[-1, 0]]
        return lags

    def _latencies(self, report: dict, stamps: bool = False) -> list:
        """
        Drag-output latencies (ms) of the airspeed messages of ``report`` that got one.

        (with ``stamps``: (stamp ns, latency ms) pairs).
        """
        arrivals = self.probe.drag_arrivals
        out = []
        for stamp_ns, published_ns in report['airspeed_times']:
            key = round(stamp_ns * 1e-3)
            arrived = arrivals.get(key) or arrivals.get(key - 1) or arrivals.get(key + 1)
            if arrived is not None:
                latency = (arrived - published_ns) * 1e-6
                out.append((stamp_ns, latency) if stamps else latency)
        return out

    # -- measurements ----------------------------------------------------------------------
    def max_lossless_rate(self, trial: Callable[[float, float], Trial], duration: float,
                          start: float, cap: float, bisections: int, label: str) -> float:
        """:func:`search_max_rate` over ``trial(rate, duration)``, each trial reported."""
        return search_max_rate(lambda rate: trial(rate, duration), start, cap, bisections,
                               lambda t: self._report_trial(label, t))

    def _report_trial(self, label: str, t: Trial) -> None:
        backlog = 'n/a' if t.backlog is None else f'{t.backlog * 1e3:.0f} ms'
        self.progress(f'  {label} at {t.rate:7.0f} msg/s (achieved {t.achieved:7.0f}): '
                      f'{"lossless" if t.lossless else "LOSSY"}, {t.lost} lost of {t.published}, '
                      f'backlog {backlog}')

    def steady_run(self, duration: float, warmup: float) -> dict:
        """
        Run the node at the recording's own input rate for ``duration`` s.

        The rate is the recording's (4 cells x 500 Hz + airspeed: ~2 kHz). Returns the
        drag-output latency of every airspeed message (ms) and the node's RSS (MiB) after
        ``warmup`` s and at the end.
        """
        node = self._start_node()
        samples = []

        def sample_rss():
            samples.append((time.monotonic(), rss_mb(node.pid)))

        try:
            report = self._publish(self.stream.natural_rate, duration, record_airspeed=True,
                                   while_running=sample_rss)
            time.sleep(BACKLOG_GRACE)
            sample_rss()
        finally:
            stop_process(node)
        latencies = self._latencies(report)
        publish_start = report['start_ns'] * 1e-9
        after_warmup = ([rss for t, rss in samples if t >= publish_start + warmup]
                        or [samples[-1][1]])
        return {
            'latencies_ms': latencies,
            'airspeed_published': len(report['airspeed_times']),
            'rss_start_mb': after_warmup[0],
            'rss_end_mb': samples[-1][1],
            'rate': report['achieved_rate'],
        }
