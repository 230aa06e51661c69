"""
The package's layers, lowest first: the one table the layering test enforces.

Each layer but the core is a sub-package, ``decel_drag_ros.<layer>``, holding the modules
listed for it; the core is the package's top-level modules. A top-level module in
:data:`FACES` is the public face of a layer's module (``decel_drag_ros.model`` re-exports
``decel_drag_ros.physics.model``) and belongs to that layer. A module may import modules of
its own layer and of the layers listed before it, never one of a layer listed after it, and
no two modules may import each other, directly or through others (imports inside functions
count). The core, physics and estimation import neither rclpy, mcap nor a module of the
commands; only the ROS shell and the benchmarks import rclpy. ``docs/development.md`` shows
the same table (``test/unit/test_layers.py`` keeps the two in step). This module imports
nothing.
"""

#: layer -> its modules, lowest layer first: ``decel_drag_ros.<name>`` for the core,
#: ``decel_drag_ros.<layer>.<name>`` for the others (each also has its ``__init__``)
LAYERS = {
    'core': ('__init__', 'errors', 'contract', 'drop', 'events', 'layers'),
    'physics': ('model', 'inflation_law', 'trajectory', 'inflation', 'forecast', '_dopri'),
    'estimation': ('input_monitor', 'input_gate', 'phases', 'scheduler', 'drag_law',
                   'estimate_status', 'fusion', 'identification', 'uncertainty',
                   'estimator_config',
                   'estimator', 'record_fit', 'opening'),
    'recording': ('cdr', 'bag', 'field_log'),
    'sim': ('simulator', 'presets'),
    'ros': ('parameters', 'ros_messages', 'node', 'play', 'record'),
    'commands': ('replay', 'figures', 'report', 'demo', 'campaign', 'simulate', 'import_log',
                 'fit', 'cli', 'opening_score'),
    'bench': ('bench', 'bench_offline', 'bench_publisher', 'bench_live', 'bench_counter'),
}

#: top-level module -> the layer whose module of the same name it re-exports
FACES = {'model': 'physics'}

#: layers whose modules import neither rclpy, mcap nor a module of the ``commands`` layer
PURE_LAYERS = ('core', 'physics', 'estimation')
#: the only layers whose modules may import rclpy
RCLPY_LAYERS = ('ros', 'bench')
