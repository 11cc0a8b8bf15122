"""Layer 4: the controller side's node adapters, ``lrmpc`` and ``gp_estimator``.

Thin rclpy shells over the cores; docs/architecture.md.
"""
