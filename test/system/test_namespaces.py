"""
Namespaces: topic names relative to the node's namespace, parameters files by rclpy's rules.

Parameters files are read by rclpy's rules (``/**``, namespaced node names, wildcards) in the node
and in ``replay --params-file``, and two nodes in two namespaces on one domain estimating two drops
played at once.
"""
import json
import threading

import pytest
import yaml

import ros_helpers
from conftest import BAGS, CONFIG
from decel_drag_ros.recording.bag import Recording
from decel_drag_ros.drop import DropParameters
from decel_drag_ros.ros.parameters import (AIRSPEED_TOPIC, RISER_LOAD_PREFIX, applies_to,
                                           expand_topic_name, load_params_file, resolve)
from decel_drag_ros.sim.presets import BAG_PRESETS, write_params_file
from decel_drag_ros.commands.simulate import simulate_drop

pytestmark = pytest.mark.system

DROP = {'payload_mass': 45.4, 'canopy_area': 9.6, 'canopy_diameter': 3.5,
        'chute_air_volume': 3.0, 'cd_steady': 0.8, 'air_density': 1.1868}

#: parameters files (as dicts) in the forms rcl accepts, with the namespace of the node
FILES = {
    'wildcard': {'/**': {'ros__parameters': {'payload_mass': 1.0}}},
    'bare name': {'decel_drag': {'ros__parameters': {'payload_mass': 2.0}}},
    'namespaced': {'/t1/decel_drag': {'ros__parameters': {'payload_mass': 3.0}}},
    'nested namespace': {'t1': {'decel_drag': {'ros__parameters': {'payload_mass': 4.0}}}},
    'one-token wildcard': {'/*/decel_drag': {'ros__parameters': {'payload_mass': 5.0}}},
    'namespace wildcard': {'/t1/*': {'ros__parameters': {'payload_mass': 6.0}}},
    'deep wildcard': {'/t1/**': {'ros__parameters': {'payload_mass': 7.0}}},
    'override order': {'/**': {'ros__parameters': {'payload_mass': 1.0, 'canopy_area': 9.0}},
                       '/t1/decel_drag': {'ros__parameters': {'payload_mass': 8.0}},
                       'other_node': {'ros__parameters': {'canopy_area': 5.0}}},
    'wildcard last': {'/t1/decel_drag': {'ros__parameters': {'payload_mass': 8.0}},
                      '/**': {'ros__parameters': {'payload_mass': 9.0}}},
    'nested values': {'/**': {'ros__parameters': {'group': {'a': 1.5, 'b': 'x'}}}},
}
NAMESPACES = ['/', '/t1', '/t2', '/t1/sub']
#: the two drops are played at half speed: two players and two nodes at once on a loaded test
#: machine must not starve each other (the live estimate equals the replay's only when every
#: input is taken in its time)
PLAY_RATE = 0.5
#: the live estimates against the replay's: the node re-sequences the inputs into stamp order,
#: so its estimate is the replay's unless a topic arrives later than input_order_window (then a
#: WARN says so); the two drops' estimates differ by 40 %
LIVE_TOLERANCE = 0.05


def rclpy_overrides(path, namespace):
    """
    Return the parameter values rclpy itself gives a node ``decel_drag`` in ``namespace``.

    From ``--params-file path``, in its own context.
    """
    import rclpy
    context = rclpy.Context()
    rclpy.init(context=context, args=['--ros-args', '--params-file', str(path)])
    try:
        node = rclpy.create_node('decel_drag', namespace=namespace, context=context,
                                 start_parameter_services=False)
        try:
            return {name: p.value for name, p in node._parameter_overrides.items()
                    if name != 'use_sim_time'}
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


@pytest.mark.parametrize('form', sorted(FILES))
def test_params_file_rules_are_rclpys(tmp_path, form):
    path = tmp_path / 'params.yaml'
    path.write_text(yaml.safe_dump(FILES[form], sort_keys=False))
    for namespace in NAMESPACES:
        expected = rclpy_overrides(path, namespace)
        try:
            ours = load_params_file(path, namespace=namespace)
        except ValueError:
            ours = {}
        assert ours == expected, (form, namespace)


def test_node_name_patterns():
    assert applies_to('/**', '/decel_drag') and applies_to('/**', '/a/b/decel_drag')
    assert applies_to('decel_drag', '/decel_drag')
    assert not applies_to('decel_drag', '/t1/decel_drag')
    assert applies_to('/*/decel_drag', '/t1/decel_drag')
    assert not applies_to('/*/decel_drag', '/a/b/decel_drag')
    assert applies_to('/t1/*', '/t1/decel_drag') and not applies_to('/t1/*', '/t2/decel_drag')


def test_replay_loader_without_a_namespace(tmp_path):
    """
    ``replay --params-file`` (no namespace given).

    The root when a section applies there, else the single namespace the file names; several
    namespaces and no root is an error.
    """
    one = tmp_path / 'one.yaml'
    one.write_text(yaml.safe_dump({'/t1/decel_drag': {'ros__parameters': DROP}}))
    assert load_params_file(one) == DROP
    two = tmp_path / 'two.yaml'
    two.write_text(yaml.safe_dump({'/t1/decel_drag': {'ros__parameters': DROP},
                                   '/t2/decel_drag': {'ros__parameters': DROP}}))
    with pytest.raises(ValueError, match='several namespaces'):
        load_params_file(two)
    assert load_params_file(two, namespace='/t2') == DROP
    run = ros_helpers.run('decel-drag', 'replay', BAGS / 'half_scale_c9.mcap', '--params-file',
                          one, '--json')
    assert run.returncode == 0, run.stderr


def test_topic_names_resolve_in_the_namespace():
    settings = resolve(DROP)
    assert settings.airspeed_topic == AIRSPEED_TOPIC == '/drop/airspeed'
    assert settings.riser_load_prefix == RISER_LOAD_PREFIX == '/drop/riser_load/'

    def in_t1(name):
        return expand_topic_name(name, '/t1')
    settings = resolve({**DROP, 'riser_load_topics': ['drop/riser_load/a', '/abs/b']},
                       resolve_topic=in_t1)
    assert settings.airspeed_topic == '/t1/drop/airspeed'
    assert settings.riser_load_prefix == '/t1/drop/riser_load/'
    assert settings.riser_load_topics == ('/t1/drop/riser_load/a', '/abs/b')
    assert expand_topic_name('~/x', '/t1') == '/t1/decel_drag/x'
    with pytest.raises(ValueError, match='riser-load topic'):
        resolve({**DROP, 'airspeed_topic': 'drop/riser_load/x'}, resolve_topic=in_t1)
    with pytest.raises(ValueError, match='not a ROS topic name'):
        resolve({**DROP, 'airspeed_topic': 'drop//x'})


def test_config_files_are_the_presets_written_for_any_namespace(tmp_path):
    for path in sorted(CONFIG.glob('*.yaml')):
        inputs = simulate_drop(path.stem).field_parameters()
        written = write_params_file(BAG_PRESETS[path.stem].drop, tmp_path / path.name, inputs)
        assert written.read_text() == path.read_text(), path.name
        assert list(yaml.safe_load(path.read_text())) == ['/**'], path.name
        values = load_params_file(path, namespace='/t1')
        assert DropParameters.from_mapping(values) == BAG_PRESETS[path.stem].drop
        assert {key: values[key] for key in inputs} == inputs, path.name


def test_node_under_a_namespace_takes_the_config(tmp_path):
    """
    ``-r __ns:=/t1`` with a config file.

    The node starts (a missing parameter would stop it with exit status 2 at once); a file for
    another node says which sections it has.
    """
    params = CONFIG / 'half_scale_c9.yaml'
    node = ros_helpers.start('decel-drag-node', '--ros-args', '-r', '__ns:=/t1',
                             '--params-file', params)
    try:
        with pytest.raises(Exception):
            node.wait(timeout=3.0)
    finally:
        returncode, _, err = ros_helpers.stop(node)
    assert returncode == 0, err
    other = tmp_path / 'other.yaml'
    other.write_text(yaml.safe_dump({'decel_drag': {'ros__parameters': DROP}}))
    run = ros_helpers.run('decel-drag-node', '--ros-args', '-r', '__ns:=/t1', '--params-file',
                          other, timeout=60)
    assert run.returncode == 2
    assert 'missing parameter' in run.stderr and '/t1/decel_drag' in run.stderr


class NamespacedListener(ros_helpers.Listener):
    """The outputs of the nodes in ``namespaces``: {namespace: {key: [messages]}}."""

    def __init__(self, namespaces):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('decel_drag_test_ns_listener', context=self.context)
        self.lock = threading.Lock()
        self.by_namespace = {}
        for ns in namespaces:
            self.by_namespace[ns] = {'drag': [], 'diagnostics': []}
            for key, msgtype, topic in (('drag', WrenchStamped, f'{ns}/decel_drag/drag'),
                                        ('diagnostics', DiagnosticArray, f'{ns}/diagnostics')):
                self.node.create_subscription(msgtype, topic, self._keep_ns(ns, key), 1000)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _keep_ns(self, ns, key):
        def callback(msg):
            with self.lock:
                self.by_namespace[ns][key].append(msg)
        return callback

    def ns_status(self, ns, name):
        with self.lock:
            arrays = list(self.by_namespace[ns]['diagnostics'])
        for array in reversed(arrays):
            for status in array.status:
                if status.name == name:
                    return {kv.key: kv.value for kv in status.values}
        return None


def test_two_namespaced_nodes_estimate_two_drops_at_once():
    drops = {'/t1': 'half_scale_c9', '/t2': 'half_scale_cross'}
    expected, counts = {}, {}
    for ns, name in drops.items():
        counts[ns] = {t: n for t, n in Recording(BAGS / f'{name}.mcap').message_counts().items()
                      if t.startswith('/drop/')}
        replay = ros_helpers.run('decel-drag', 'replay', BAGS / f'{name}.mcap', '--params-file',
                                 CONFIG / f'{name}.yaml', '--json')
        assert replay.returncode == 0, replay.stderr
        expected[ns] = json.loads(replay.stdout)
    listener = NamespacedListener(list(drops))
    nodes = {ns: ros_helpers.start('decel-drag-node', '--ros-args', '-r', f'__ns:={ns}',
                                   '--params-file', CONFIG / f'{name}.yaml',
                                   '-p', 'input_queue_depth:=20000',
                                   '-p', f'input_order_window:={ros_helpers.ORDER_WINDOW}')
             for ns, name in drops.items()}
    try:
        for ns in drops:
            assert listener.wait_for(lambda: listener.ns_status(ns, 'decel_drag: inputs'), 20.0), \
                f'the node in {ns} published no {ns}/diagnostics'
        players = {ns: ros_helpers.start('decel-drag', 'play', BAGS / f'{name}.mcap',
                                         '--namespace', ns, '--rate', PLAY_RATE)
                   for ns, name in drops.items()}
        for ns, player in players.items():
            out, err = player.communicate(timeout=90)
            assert player.returncode == 0, err

        def all_received(ns):
            values = listener.ns_status(ns, 'decel_drag: inputs') or {}
            return all(values.get(f'{ns}{t} received') == str(n) for t, n in counts[ns].items())
        for ns in drops:
            assert listener.wait_for(lambda: all_received(ns), 30.0), ns
        estimates = {ns: listener.ns_status(ns, 'decel_drag: estimate') for ns in drops}
        inputs = {ns: listener.ns_status(ns, 'decel_drag: inputs') for ns in drops}
        with listener.lock:
            drags = {ns: len(listener.by_namespace[ns]['drag']) for ns in drops}
    finally:
        results = {ns: ros_helpers.stop(node) for ns, node in nodes.items()}
        listener.close()
    for ns, (returncode, _, err) in results.items():
        assert returncode == 0, err
    for ns in drops:
        # each node subscribed to its own namespace's inputs only
        received = {k[:-len(' received')] for k in inputs[ns] if k.endswith(' received')}
        assert received and all(t.startswith(f'{ns}/drop/') for t in received), received
        assert drags[ns] > 0
        for key in ('c_init', 'beta', 'v_i'):
            assert expected[ns][key] is not None, key
            assert float(estimates[ns][key]) == pytest.approx(
                expected[ns][key], rel=LIVE_TOLERANCE), (ns, key)
    # two drops, two different estimates (not one node's numbers seen twice)
    assert float(estimates['/t1']['c_init']) != pytest.approx(
        float(estimates['/t2']['c_init']), rel=0.01)
