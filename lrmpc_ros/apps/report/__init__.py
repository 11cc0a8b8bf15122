"""lrmpc-report (:mod:`cli`): a run's outputs from its rosbag2 (read by :mod:`bag`)."""
