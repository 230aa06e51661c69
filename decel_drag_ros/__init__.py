"""
decel_drag_ros: real-time decelerating-parachute drag and riser-load prediction.

Implements Potvin et al., "New Model of Decelerating Bluff-Body Drag". The physics and
estimation core (``model``, ``inflation``, ``forecast``, ``estimator``, ...) imports no rclpy;
``node`` is the thin ROS 2 shell around it.
"""

__version__ = '0.1.0'
