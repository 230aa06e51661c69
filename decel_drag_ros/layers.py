"""The package's layers, lowest first: the one table the layering test enforces.

A module may import modules of its own layer and of the layers listed before it, never one of
a layer listed after it, and no two modules may import each other, directly or through others
(imports inside functions count). The core, physics and estimation import neither rclpy, mcap
nor a command-line module; only the ROS shell imports rclpy. ``docs/development.md`` shows
the same table (``test/test_layers.py`` keeps the two in step). This module imports nothing.
"""

#: layer -> its modules (``decel_drag_ros.<name>``), lowest layer first
LAYERS = {
    'core': ('__init__', 'errors', 'contract', 'drop', 'events', 'layers'),
    'physics': ('model', 'inflation_law', 'trajectory', 'inflation', 'forecast', '_dopri'),
    'estimation': ('input_monitor', 'input_gate', 'phases', 'scheduler', 'drag_law',
                   'estimate_status', 'fusion', 'identification', 'estimator_config',
                   'estimator', 'record_fit', 'opening'),
    'recording': ('cdr', 'bag', 'field_log'),
    'simulation': ('simulator', 'presets'),
    'ros': ('parameters', 'ros_messages', 'node', 'play', 'record', 'bench_publisher',
            'bench_live', 'bench_counter'),
    'commands': ('replay', 'figures', 'report', 'demo', 'campaign', 'simulate', 'bench_offline',
                 'bench', 'import_log', 'fit', 'cli', 'opening_score'),
}

#: layers whose modules import neither rclpy, mcap nor a module of the ``commands`` layer
PURE_LAYERS = ('core', 'physics', 'estimation')
#: the only layer whose modules may import rclpy
RCLPY_LAYERS = ('ros',)
