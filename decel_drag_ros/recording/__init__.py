"""
Recordings: fixed-layout CDR codecs, MCAP reading and writing, CSV field logs.

Holds ``cdr`` (the contract's messages as bytes), ``bag`` (the MCAP recording contract, its
own streaming reader and writer) and ``field_log`` (CSV logs mapped onto the contract). May
import the core, :mod:`decel_drag_ros.physics` and :mod:`decel_drag_ros.estimation`; never
rclpy.
"""
