"""Layer 1, ROS-free: what the plant, the controllers, the nodes and the apps all share.

One definition each: DG parameters (:mod:`dg`), topic names (:mod:`topics`), the signals
of a control step and their channel layouts (:mod:`signals`), status codes
(:mod:`status`), row and block codecs (:mod:`codec`), where config/ is
(:mod:`config_paths`), params-file reading (:mod:`params_file`), THD and other metrics
(:mod:`metrics`), the time grids (:mod:`timegrid`). Imports nothing of the project above
it and nothing of ROS.
"""
