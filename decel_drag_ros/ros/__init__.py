"""
The ROS 2 shell: the parameter table, the telemetry pipeline, the node, play and record.

Holds ``parameters`` (the parameter table of node and replay), ``ros_messages`` (raw CDR in,
estimator, ROS output messages out), ``node`` (``decel-drag-node``), ``play`` and ``record``.
May import every lower layer (core, physics, estimation, recording, sim) and rclpy; never
:mod:`decel_drag_ros.commands` or :mod:`decel_drag_ros.bench`.
"""
