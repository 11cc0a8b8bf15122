"""Layer 5: the applications, free to use every layer below.

``orchestrator`` (lrmpc-launch: in-process or as ROS 2 nodes), ``monitor``
(lrmpc-monitor), ``report`` (report.md and figures; lrmpc-report from a rosbag2),
``analysis`` (power sharing of multi-DG runs).
"""
