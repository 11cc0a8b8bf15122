"""Topic-level monitoring of a running system: ``lrmpc-monitor`` (list, nodes, echo, hz,
dashboard, record) and the rosbag2 writer reused by ``lrmpc-launch --record``.

See docs/monitoring.md. Only rclpy, standard messages and rosbags are used.
"""
