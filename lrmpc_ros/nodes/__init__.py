"""Layer 4: the controller side's node adapters, ``lrmpc`` and ``gp_estimator``.

Thin rclpy shells over the cores (:mod:`lrmpc_node`, :mod:`gp_node`), and the ROS-free
logic they run: the controller's per-step join (:mod:`step_join`) and the GP estimate's
channel layout (:mod:`estimate_codec`); docs/architecture.md.
"""
