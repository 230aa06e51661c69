"""
The benchmarks of ``decel-drag bench``: the node and the replay against rclpy and mcap.

Holds ``bench`` (the subcommand), ``bench_offline`` (replay and forecast against bare mcap and
solve_ivp), ``bench_live`` (the node over DDS), ``bench_publisher`` and ``bench_counter`` (the
processes it starts). The top layer: may import every other layer and rclpy.
"""
