"""
Launch the ``decel_drag`` node (``decel-drag-node``) with a parameters file.

The launch arguments:

- ``config``: parameters file (default: the package's ``config/half_scale_c9.yaml``; the
  package's files are keyed ``/**``, so they apply in any namespace);
- ``namespace``: the node's namespace (default: the root; under ``t1`` the node reads
  ``/t1/drop/...`` and publishes ``/t1/decel_drag/*`` and ``/t1/diagnostics``);
- ``use_sim_time``: ``true`` to follow ``/clock`` (e.g. ``decel-drag play --clock``);
- ``riser_load_topics``: comma-separated load-cell topics (default: empty, every
  ``drop/riser_load/*`` topic of the namespace found on the graph).

Example: ``ros2 launch decel_drag_ros decel_drag.launch.py namespace:=t1
config:=/path/to/drop.yaml use_sim_time:=true``.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'decel_drag_ros'
EXECUTABLE = 'decel-drag-node'
NODE_NAME = 'decel_drag'
DEFAULT_CONFIG = 'half_scale_c9.yaml'


def _true(text: str) -> bool:
    return text.strip().lower() in ('true', '1', 'yes', 'on')


def _node(context):
    """Return the node, its parameters taken from the arguments' values."""
    config = LaunchConfiguration('config').perform(context)
    topics = [topic.strip() for topic in
              LaunchConfiguration('riser_load_topics').perform(context).split(',')
              if topic.strip()]
    overrides = {'use_sim_time': _true(LaunchConfiguration('use_sim_time').perform(context))}
    if topics:
        overrides['riser_load_topics'] = topics
    return [Node(package=PACKAGE, executable=EXECUTABLE, name=NODE_NAME,
                 namespace=LaunchConfiguration('namespace'),
                 parameters=[config, overrides], output='screen', emulate_tty=True)]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument(
            'config',
            default_value=PathJoinSubstitution([FindPackageShare(PACKAGE), 'config',
                                                DEFAULT_CONFIG]),
            description='parameters file of the drop (keyed /** or <namespace>/decel_drag)'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the node and of its topics'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='true: follow /clock (decel-drag play --clock)'),
        DeclareLaunchArgument('riser_load_topics', default_value='',
                              description='comma-separated load-cell topics; empty: every '
                                          'drop/riser_load/* topic of the namespace'),
        OpaqueFunction(function=_node),
    ])
