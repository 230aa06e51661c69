"""
The online estimator and its parts: input gate, phases, fusion, identification, drag law.

Holds the parts (``input_monitor``, ``input_gate``, ``phases``, ``scheduler``, ``drag_law``,
``estimate_status``, ``fusion``, ``identification``), their composition
(``estimator_config``, ``estimator``) and the whole-record fit (``record_fit``). May import
the core and :mod:`decel_drag_ros.physics`; never rclpy, mcap or a higher layer.
"""
