"""``lrmpc-launch``: a scenario in-process or as ROS 2 nodes; summary.json, report.md, figures."""
