"""
The ``decel-drag`` command line and its offline subcommands.

Holds ``cli`` (the entry point; it imports each subcommand's module by name when it runs),
``replay``, ``figures``, ``report``, ``demo``, ``campaign``, ``simulate``, ``import_log`` and
``fit``. May import every lower layer up to :mod:`decel_drag_ros.ros`; never rclpy itself,
nor :mod:`decel_drag_ros.bench`.
"""
