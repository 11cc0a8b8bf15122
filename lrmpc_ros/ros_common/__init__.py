"""Layer 2: the rclpy plumbing every node stands on (no project core imported here).

QoS profiles (:mod:`qos`), parameter declaration with descriptors (:mod:`params`),
/diagnostics health (:mod:`diagnostics`), the node main, readiness and the one set-up
call of every node (:mod:`node`), and the JointState wire format (:mod:`wire`).
"""
