"""
The ``decel_drag`` ROS 2 node (console script ``decel-drag-node``).

A thin rclpy shell around :class:`ros_messages.TelemetryPipeline`, the code path the offline
replay runs too: raw CDR subscriptions (``raw=True``, decoded by ``cdr.decode_stamped6``) on the
airspeed topic and on every riser load cell feed the estimator, whose outputs are published on
``decel_drag/drag``, ``decel_drag/forecast``, ``decel_drag/trajectory`` and ``diagnostics``.
Every topic name, inputs (``drop/airspeed``, ``drop/riser_load/*`` by default) and outputs, is
relative to the node's namespace: at the root namespace they are ``/drop/...``,
``/decel_drag/...`` and ``/diagnostics``; under ``-r __ns:=/t1``, ``/t1/drop/...`` and so on,
so instances in different namespaces run side by side. Remappings apply as usual.
Each ``/diagnostics`` array also carries one status per input topic
(``InputMonitor.topic_statuses``: ``hardware_id`` = the topic, STALE while it is silent).

The physics uses message stamps only (never wall or ROS time), so the node gives the same
numbers live, under ``use_sim_time`` with ``decel-drag play --clock``, and offline. Wall-clock
(steady) timers poll the ROS graph for riser-load topics and keep ``/diagnostics`` alive when
inputs stop; without new input, ``/diagnostics`` is stamped with the input time of the last
message plus the wall-clock time since it arrived, so staleness compares input time with input
time. Parameters (:mod:`parameters`) are validated at start-up (a bad one, a missing or
malformed ``--params-file`` included, stops the node with one line naming it, exit status 2)
and on every ``set_parameters``: a bad value, or a topic parameter naming a topic published
with another type, is refused with the reason and nothing changes; a good change of reporting
parameters only (``parameters.REPORTING_ONLY``) keeps the estimate, any other rebuilds the
estimator. The service ``~/reset`` (``std_srvs/srv/Trigger``) re-arms the estimator for the
next drop on demand (it re-arms by itself after terminal descent or ``rearm_timeout`` s of
quiet loads); it answers success with what it did. ``decel-drag-node --lifecycle`` runs the
same node as a managed lifecycle node (configure validates the parameters, activate subscribes
and publishes), for stacks driven by a lifecycle manager.
"""
import gc
import math
import os
import sys
import time
from typing import Dict

import rclpy
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterUninitializedException)
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_policy_name_from_kind)
from rclpy.task import Future

from geometry_msgs.msg import TwistStamped, WrenchStamped
from sensor_msgs.msg import Imu
from std_srvs.srv import Trigger

from ..estimation.estimator import REARMED
from ..events import ERROR, WARN
from .parameters import (AIRSPEED_TYPE, IMU_TYPE, NODE_NAME, PARAMETERS, REPORTING_ONLY,
                         RISER_LOAD_TYPE, Settings, applies_to, check_params_file, check_value,
                         node_sections, read_params_document, resolve, split_known)
from .ros_messages import (ESTIMATE_TOPIC, FORECAST_POINTS_TOPIC, FORECAST_SAMPLES_TOPIC,
                           FORECAST_TOPIC, MAX_FORECAST_SAMPLES, OUTPUT_TYPES, TRAJECTORY_TOPIC,
                           TelemetryPipeline)

#: a contract topic of the wrong type seen within this many wall-clock seconds of start-up
#: stops the node (DDS discovery may take one 3 s announcement period); later it is a
#: diagnostics ERROR
STARTUP_CHECK = 5.0
#: output queue depth of the small outputs (drag, diagnostics)
OUTPUT_DEPTH = 100
#: output queue depth of the large ones (forecast, trajectory: up to thousands of points each;
#: every sample kept in the DDS writer history holds its payload, so a deep queue grows the RSS)
LARGE_OUTPUT_DEPTH = 5
LARGE_OUTPUTS = (FORECAST_TOPIC, TRAJECTORY_TOPIC, FORECAST_POINTS_TOPIC)
#: output queue depth of the forecast samples: two whole bursts (a burst is published at once,
#: so a shallower keep-last history would drop its first points before a subscriber takes
#: them; a sample is about 150 bytes, two bursts about 60 kB)
FORECAST_SAMPLES_DEPTH = 2 * MAX_FORECAST_SAMPLES
#: the estimate is latched: a subscriber joining later gets the latest one
LATCHED = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: command-line flag: run as a managed lifecycle node
LIFECYCLE_FLAG = '--lifecycle'
#: further messages an input callback takes straight from its subscription's queue (bounded,
#: so the other inputs and the timers still get their turn)
DRAIN = 64
_MESSAGE_CLASSES = {AIRSPEED_TYPE: TwistStamped, RISER_LOAD_TYPE: WrenchStamped, IMU_TYPE: Imu}
_SUBSCRIPTION_KEYS = ('airspeed_topic', 'riser_load_topics', 'input_reliability',
                      'input_queue_depth')


def _output_class(msgtype: str):
    package, _, name = msgtype.split('/')
    return getattr(__import__(f'{package}.msg', fromlist=[name]), name)


def _descriptor(name: str) -> ParameterDescriptor:
    spec = PARAMETERS[name]
    descriptor = ParameterDescriptor(name=name, description=spec.description)
    if spec.kind == 'double':
        descriptor.dynamic_typing = True   # accept 45 as well as 45.0 (validated by parameters)
        low, high = spec.limits
        descriptor.floating_point_range = [FloatingPointRange(from_value=float(low),
                                                              to_value=float(high))]
    elif spec.kind == 'int':
        low, high = spec.limits
        descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high))]
    elif spec.kind == 'double_array':
        descriptor.dynamic_typing = True   # accept [4, 0, 0] as well as [4.0, 0.0, 0.0]
    return descriptor


_KINDS = {'int': Parameter.Type.INTEGER, 'string': Parameter.Type.STRING,
          'string_array': Parameter.Type.STRING_ARRAY,
          'double_array': Parameter.Type.DOUBLE_ARRAY}


class _DecelDrag:
    """
    What the plain and the managed (lifecycle) node share.

    Parameters, inputs, outputs, timers and the reset service, set up in three steps
    (:meth:`_declare`, :meth:`_configure`, :meth:`_activate`) and torn down by :meth:`_deactivate`.
    """

    def _declare(self) -> None:
        """Declare the parameters (warning about unknown ones); nothing runs yet."""
        self._declare_parameters()
        _, unknown = split_known({name: None for name in self._parameter_overrides})
        unknown = [name for name in unknown if name != 'use_sim_time']
        if unknown:
            self.get_logger().warning(f'unknown parameter(s) ignored: {", ".join(unknown)}')
        #: completed (with a one-line message) when a start-up check fails
        self.fatal = Future()
        self._inputs: Dict[str, object] = {}
        self._timers = []
        self._publishers_by_topic = {}
        self._parameters_callback = None
        self._reset_service = None

    def _configure(self) -> None:
        """
        Validate the parameters and build the pipeline.

        Raises
        ------
        ValueError
            Naming the first missing or non-physical parameter and its range.

        """
        try:
            self.settings: Settings = self._resolve(self._values())
        except ValueError as exc:
            raise ValueError(f'{exc}{self._params_file_hint(str(exc))}') from None
        self._check_topic_types(self.settings)
        self.pipeline = TelemetryPipeline(self.settings)

    def _activate(self) -> None:
        """Create the publishers, subscriptions, timers, parameter callback, ``~/reset``."""
        self._started = time.monotonic()
        # no QoS event handlers on the outputs: every handler is one more entity the executor
        # rebuilds its wait set with for every input message
        quiet = PublisherEventCallbacks(use_default_callbacks=False)
        # the pipeline names its outputs at the root (/decel_drag/drag, /diagnostics); each is
        # published relative to the node's namespace
        self._publishers_by_topic = {
            topic: self.create_publisher(
                _output_class(msgtype), topic.lstrip('/'),
                LATCHED if topic == ESTIMATE_TOPIC else
                FORECAST_SAMPLES_DEPTH if topic == FORECAST_SAMPLES_TOPIC else
                LARGE_OUTPUT_DEPTH if topic in LARGE_OUTPUTS else OUTPUT_DEPTH,
                event_callbacks=quiet)
            for topic, msgtype in OUTPUT_TYPES.items()}
        self.pipeline.sink = self._publish
        self.pipeline.samples_wanted = self._samples_wanted
        self._wrong_types = set()   # topics flagged by the graph poll
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._subscribe_all()
        self._start_timers()
        self._parameters_callback = self.add_on_set_parameters_callback(self._on_set_parameters)
        self._reset_service = self.create_service(Trigger, '~/reset', self._on_reset)

    def _deactivate(self) -> None:
        """
        Undo :meth:`_activate`.

        No input is taken, nothing is published (the pipeline and its estimate are kept).
        """
        for subscription in self._inputs.values():
            self.destroy_subscription(subscription)
        self._inputs = {}
        for timer in self._timers:
            self.destroy_timer(timer)
        self._timers = []
        for publisher in self._publishers_by_topic.values():
            self.destroy_publisher(publisher)
        self._publishers_by_topic = {}
        if self._parameters_callback is not None:
            self.remove_on_set_parameters_callback(self._parameters_callback)
            self._parameters_callback = None
        if self._reset_service is not None:
            self.destroy_service(self._reset_service)
            self._reset_service = None

    # -- parameters ----------------------------------------------------------------------
    def _resolve(self, values) -> Settings:
        """:func:`parameters.resolve` with topic names in the node's namespace (remapped)."""
        return resolve(values, resolve_topic=self.resolve_topic_name)

    def _params_file_hint(self, message: str) -> str:
        """For a missing parameter: which ``--params-file`` sections apply to this node."""
        if not message.startswith('missing parameter'):
            return ''
        fqn = self.get_fully_qualified_name()
        for path in _params_files(sys.argv if self._argv is None else self._argv):
            try:
                sections = [name for name, _ in node_sections(read_params_document(path))]
            except ValueError:
                continue
            if not any(applies_to(name, fqn) for name in sections):
                return (f' (no section of {path} applies to node {fqn}: it has '
                        f'{", ".join(sections) or "none"}; key it "/**:" or "{fqn}:")')
        return ''

    _argv = None

    def _declare_parameters(self) -> None:
        for name, spec in PARAMETERS.items():
            descriptor = _descriptor(name)
            try:
                if spec.default is None and spec.kind in ('double', 'double_array'):
                    self.declare_parameter(name, descriptor=descriptor)
                elif spec.default is None:
                    self.declare_parameter(name, _KINDS[spec.kind], descriptor)
                else:
                    self.declare_parameter(name, spec.default, descriptor)
            except (InvalidParameterValueException, InvalidParameterTypeException) as exc:
                override = self._parameter_overrides.get(name)
                if override is not None:
                    check_value(name, override.value)   # raises the uniform message
                raise ValueError(f'{name}: {exc}') from None

    def _values(self, changes=()) -> Dict[str, object]:
        values = {}
        for name in PARAMETERS:
            try:
                value = self.get_parameter(name).value
            except ParameterUninitializedException:
                value = None
            values[name] = value
        for parameter in changes:
            if parameter.name in PARAMETERS:
                values[parameter.name] = parameter.value
        return values

    def _check_topic_types(self, settings: Settings, previous: Settings = None) -> None:
        """
        Raise ValueError when a topic parameter names a topic the graph shows with another type.

        Only topics not named by ``previous`` are checked, when it is given.
        """
        def inputs(s: Settings):
            return [('airspeed_topic', s.airspeed_topic, AIRSPEED_TYPE)] + [
                ('riser_load_topics', topic, s.input_type(topic)) for topic in s.riser_load_topics]
        before = set() if previous is None else {inp[1:] for inp in inputs(previous)}
        for name, topic, expected in inputs(settings):
            if (topic, expected) in before:
                continue
            types = sorted({info.topic_type for info in self.get_publishers_info_by_topic(topic)}
                           - {expected})
            if types:
                raise ValueError(f'{name}: topic {topic} has type {", ".join(types)}, '
                                 f'expected {expected}')

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        """
        Refuse a bad value with its reason (nothing changes); apply a good set atomically.

        Reporting parameters in place (the estimate is kept), any other by a new estimator.
        """
        if not any(p.name in PARAMETERS for p in parameters):
            return SetParametersResult(successful=True)
        current = self._values()
        values = self._values(parameters)
        changed = {name for name in PARAMETERS if values[name] != current[name]}
        try:
            settings = self._resolve(values)
            self._check_topic_types(settings, self.settings)
            if changed <= REPORTING_ONLY:
                self.pipeline.retune(settings)
            else:
                self.pipeline.configure(settings)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        previous, self.settings = self.settings, settings
        if any(getattr(previous, key) != getattr(settings, key) for key in _SUBSCRIPTION_KEYS):
            self._subscribe_all()   # auto-discovered cells come back at the next graph poll
        else:
            for topic in self._inputs:
                if topic != settings.airspeed_topic:
                    self.pipeline.add_riser_topic(topic)
        if (previous.config.diagnostics_period != settings.config.diagnostics_period
                or previous.topic_poll_period != settings.topic_poll_period):
            self._start_timers()
        self.get_logger().info('parameters changed: ' + (
            'estimate kept' if changed <= REPORTING_ONLY else 'estimator rebuilt'))
        return SetParametersResult(successful=True)

    def _on_reset(self, request, response):
        """
        Serve ``~/reset``: re-arm the estimator for the next drop and say so in the diagnostics.

        The drop's summary is kept.
        """
        try:
            estimator = self.pipeline.estimator
            phase = estimator.estimate.phase
            self.pipeline.rearm('reset service')
            response.success = True
            response.message = (f'{REARMED} (was {phase}; re-arms so far: {estimator.rearms})')
            self.get_logger().info(response.message)
        except Exception as exc:  # a service callback never raises
            response.success = False
            response.message = f'internal error: {type(exc).__name__}: {exc}'
            self._callback_error('reset', exc)
        return response

    # -- subscriptions -------------------------------------------------------------------
    def _qos(self) -> QoSProfile:
        reliability = (ReliabilityPolicy.BEST_EFFORT
                       if self.settings.input_reliability == 'best_effort'
                       else ReliabilityPolicy.RELIABLE)
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.settings.input_queue_depth,
                          reliability=reliability)

    def _subscribe_all(self) -> None:
        for subscription in self._inputs.values():
            self.destroy_subscription(subscription)
        self._inputs = {}
        self._subscribe(self.settings.airspeed_topic)
        for topic in self.settings.riser_load_topics:
            self._subscribe(topic)

    def _subscribe(self, topic: str) -> None:
        msgtype = self.settings.input_type(topic)
        if msgtype != AIRSPEED_TYPE:
            self.pipeline.add_riser_topic(topic)
        handle = self.pipeline.handle
        monotonic = time.monotonic
        inputs = self._inputs

        def callback(raw, topic=topic):
            try:
                handle(topic, raw, monotonic())   # outputs go out through the sink, _publish
                # drain the queue: each executor round (wait set rebuilt, task made) costs
                # several times what handling one message does
                subscription = inputs.get(topic)
                if subscription is None:
                    return
                source, msg_type = subscription.handle, subscription.msg_type
                with source:
                    for _ in range(DRAIN):
                        taken = source.take_message(msg_type, True)
                        if taken is None:
                            break
                        handle(topic, taken[0], monotonic())
            except Exception as exc:  # a callback never raises
                self._callback_error(topic, exc)
        events = SubscriptionEventCallbacks(
            incompatible_qos=lambda event, topic=topic: self._incompatible_qos(topic, event),
            use_default_callbacks=False)
        self._inputs[topic] = self.create_subscription(
            _MESSAGE_CLASSES[msgtype], topic, callback, self._qos(), raw=True,
            event_callbacks=events)

    def _publish(self, topic: str, msg) -> None:
        self._publishers_by_topic[topic].publish(msg)

    def _samples_wanted(self) -> bool:
        """
        Return whether ``/decel_drag/forecast_samples`` has a subscriber.

        A burst of up to 200 messages per forecast is built and published only then.
        """
        publisher = self._publishers_by_topic.get(FORECAST_SAMPLES_TOPIC)
        return publisher is not None and publisher.get_subscription_count() > 0

    def _incompatible_qos(self, topic: str, event) -> None:
        policy = qos_policy_name_from_kind(event.last_policy_kind)
        reason = (f'a publisher offers incompatible QoS ({policy}); the node requests '
                  f'{self.settings.input_reliability} (parameter input_reliability)')
        self.pipeline.flag(topic, ERROR, reason)
        self.get_logger().error(f'{topic}: {reason}', throttle_duration_sec=5.0)

    def _callback_error(self, topic: str, exc: Exception) -> None:
        self.pipeline.flag(topic, ERROR, f'internal error ({type(exc).__name__}: {exc})')
        self.get_logger().error(f'{topic}: {type(exc).__name__}: {exc}', throttle_duration_sec=5.0)

    # -- timers --------------------------------------------------------------------------
    def _start_timers(self) -> None:
        for timer in self._timers:
            self.destroy_timer(timer)
        self._timers = [
            self.create_timer(self.settings.topic_poll_period,
                              self._poll_graph, clock=self._steady),
            self.create_timer(self.settings.config.diagnostics_period, self._keep_diagnostics,
                              clock=self._steady)]
        self._poll_graph()

    def _poll_graph(self) -> None:
        """
        Subscribe to new riser-load topics.

        Check the types the contract topics are published with.
        """
        try:
            auto = not self.settings.riser_load_topics
            prefix = self.settings.riser_load_prefix
            contract = [self.settings.airspeed_topic, *self.settings.riser_load_topics]
            if auto:
                contract += [t for t, _ in self.get_topic_names_and_types()
                             if t.startswith(prefix) and t not in contract]
            for topic in contract:
                types = sorted(
                    {info.topic_type for info in self.get_publishers_info_by_topic(topic)})
                if not types:
                    continue
                expected = self.settings.input_type(topic)
                if types != [expected]:
                    self._wrong_type(topic, [t for t in types if t != expected], expected)
                    continue
                if topic in self._wrong_types:
                    self._wrong_types.discard(topic)
                    self.pipeline.clear_flag(topic)
                if topic not in self._inputs:
                    self._subscribe(topic)
            if auto and not any(t.startswith(prefix) for t in self._inputs):
                self.pipeline.flag('riser_load_topics', WARN,
                                   f'no {prefix}* topic on the graph yet')
            else:
                self.pipeline.clear_flag('riser_load_topics')
        except Exception as exc:  # a timer callback never raises
            self._callback_error('graph', exc)

    def _wrong_type(self, topic: str, types, expected: str) -> None:
        reason = f'has type {", ".join(types)}, expected {expected}'
        self._wrong_types.add(topic)
        if time.monotonic() - self._started < STARTUP_CHECK and not self.fatal.done():
            self.fatal.set_result(f'topic {topic} {reason}')
        self.pipeline.flag(topic, ERROR, reason)

    def _keep_diagnostics(self) -> None:
        """
        When no input came for a period.

        Publish ``/diagnostics`` (the estimator publishes it only as inputs arrive); when none came
        for ``input_order_window`` and at least two periods (the input has ended or paused, not the
        node: a node resumed after a stall first runs this overdue timer, then the backlog), also
        release the samples held for ordering.
        """
        try:
            seen = self.pipeline.counts_total()
            if seen == self._seen_at_last_tick:
                self._idle_ticks += 1
                period = self.settings.config.diagnostics_period
                if self._idle_ticks >= max(2, math.ceil(self.settings.input_order_window
                                                        / period)):
                    self.pipeline.flush()
                self.pipeline.diagnostics(self._idle_stamp())
            else:
                self._idle_ticks = 0
            self._seen_at_last_tick = seen
        except Exception as exc:
            self._callback_error('diagnostics', exc)

    _seen_at_last_tick = -1
    _idle_ticks = 0

    def _idle_stamp(self) -> float:
        """
        Input time now, while no input comes.

        The newest accepted input time plus the wall time since the last message arrived (the
        estimator compares it with input stamps, so never the wall or ROS clock itself: a
        recording's stamps may be years old). Before any input, the ROS time.
        """
        latest = self.pipeline.estimator.monitor.latest_stamp()
        arrival = self.pipeline.last_arrival
        if latest is not None and math.isfinite(latest) and arrival is not None:
            return latest + max(0.0, time.monotonic() - arrival)
        now = self.get_clock().now().nanoseconds * 1e-9
        return now if now > 0 else 0.0


class DecelDragNode(_DecelDrag, Node):
    """
    Node ``decel_drag``.

    Telemetry in, drag law, forecast and diagnostics out; running from construction.

    Raises
    ------
    ValueError
        At construction, naming the first missing or non-physical parameter and its range.

    """

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self._declare()
        self._configure()
        self._activate()


class DecelDragLifecycleNode(_DecelDrag, LifecycleNode):
    """
    The same node as a managed lifecycle node (``decel-drag-node --lifecycle``).

    Unconfigured at start (parameters declared, nothing subscribed); *configure* validates
    the parameters and builds the estimator (a bad value fails the transition with its reason
    logged, the node stays unconfigured); *activate* subscribes and publishes; *deactivate*
    stops both, keeping the estimate; *cleanup* drops the estimator.
    """

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self._declare()

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self._configure()
        except ValueError as exc:
            self.get_logger().error(f'configure failed: {exc}')
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._activate()
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._deactivate()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.pipeline = None
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._deactivate()
        return TransitionCallbackReturn.SUCCESS


#: longest wait of the executor between two looks at rclpy.ok(), s: a shutdown whose wake-up
#: the executor misses (a SIGINT between two waits) still ends the node within this time
SHUTDOWN_POLL = 0.5


def _params_files(argv) -> list:
    """Return the ``--params-file`` arguments among the ``--ros-args`` of ``argv``."""
    files, ros_args = [], False
    for i, arg in enumerate(argv):
        if arg == '--ros-args':
            ros_args = True
        elif arg == '--':
            ros_args = False
        elif ros_args and arg == '--params-file':
            if i + 1 == len(argv):
                raise ValueError('--params-file needs a file name')
            files.append(argv[i + 1])
    return files


def _init_quietly(args) -> None:
    """
    ``rclpy.init(args=args)`` with what rcl writes to stderr held back.

    Shown when it succeeds, dropped when it fails (the caller reports the failure in one line).
    """
    import tempfile
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as held:
        os.dup2(held.fileno(), 2)
        try:
            rclpy.init(args=args)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        held.seek(0)
        text = held.read()
    if text:
        sys.stderr.buffer.write(text)
        sys.stderr.flush()


def _one_line(exc: Exception) -> str:
    """Return an rcl error as one line, without its C source locations."""
    text = ' '.join(str(exc).split())
    return text.split(', at /')[0]


def main(args=None) -> int:
    """
    Run the node until Ctrl-C / shutdown; returns the exit status (2: bad configuration).

    With ``--lifecycle`` (before any ``--ros-args``) it is a managed lifecycle node
    (:class:`DecelDragLifecycleNode`), waiting unconfigured for its transitions.
    """
    argv = sys.argv if args is None else args
    try:
        for path in _params_files(argv):
            check_params_file(path)
        _init_quietly(args)
    except ValueError as exc:
        print(f'decel-drag-node: error: {exc}', file=sys.stderr)
        return 2
    except Exception as exc:   # rcl refusing the arguments (RCLError): one line, no traceback
        print(f'decel-drag-node: error: {_one_line(exc)}', file=sys.stderr)
        return 2
    node = None
    status = 0
    try:
        _DecelDrag._argv = argv
        managed = LIFECYCLE_FLAG in argv[:argv.index('--ros-args')] if '--ros-args' in argv \
            else LIFECYCLE_FLAG in argv
        node = DecelDragLifecycleNode() if managed else DecelDragNode()
        # SingleThreadedExecutor: rclpy 7.1.6's EventsExecutor does not return on SIGINT.
        # Not spin_until_future_complete: it adds a done-callback to the (normally never
        # completed) fatal future on every iteration, a steady memory leak.
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        # everything alive now (modules, rclpy, the node) lives to the end: out of the cyclic
        # collector's way, so that a full collection does not pause an input callback for tens
        # of ms (measured: 30 ms in a replay process) - the steady state allocates only
        # short-lived objects
        gc.freeze()
        while rclpy.ok() and not node.fatal.done():
            executor.spin_once(timeout_sec=SHUTDOWN_POLL)
        if node.fatal.done():
            print(f'decel-drag-node: error: {node.fatal.result()}', file=sys.stderr)
            status = 2
    except ValueError as exc:
        print(f'decel-drag-node: error: {exc}', file=sys.stderr)
        status = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    sys.exit(main())
