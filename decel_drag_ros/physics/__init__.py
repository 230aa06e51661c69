"""
The physics: the paper's closed forms, the inflation and the Eq. 19-20 trajectory.

Holds ``model`` (Eqs. 1-16, Tables 1-2, ISA density, validity checks; its public face is
:mod:`decel_drag_ros.model`), ``inflation_law`` and ``inflation`` (Eqs. 17-19 and their fit),
``forecast`` with ``_dopri.c`` (the Dormand-Prince integrator of Eqs. 19-20) and
``trajectory`` (the chained ideal drop). May import the core (``drop``, ``events``, ...) and
numpy/scipy; never rclpy, mcap or a higher layer.
"""
