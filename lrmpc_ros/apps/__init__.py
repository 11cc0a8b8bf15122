"""Layer 5: the applications, free to use every layer below.

``orchestrator`` (lrmpc-launch: in-process or as ROS 2 nodes), ``monitor``
(lrmpc-monitor), ``report`` (lrmpc-report: a run's outputs from its rosbag2),
``results`` (what every mode produces: RunRecord, summary.json, report.md, figures),
``analysis`` (power sharing of multi-DG runs).
"""
