"""
The drop simulator: the two-body drop with its sensors, and the paper's drops as presets.

Holds ``simulator`` (drop, sensors, faults, written as a recording) and ``presets`` (the
paper's drops by name). May import the core, physics, estimation and
:mod:`decel_drag_ros.recording`; never rclpy.
"""
