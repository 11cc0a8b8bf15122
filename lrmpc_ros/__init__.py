"""lrmpc_ros: learning-based tube RMPC for voltage control of islanded AC microgrids.

The package is layered (docs/architecture.md; ``make lint`` enforces it), bottom to top:

* ``common``      ROS-free definitions every part shares: DG parameters (Table I), topic
                  names, signals and channel layouts, status codes, row codecs, config
                  paths, params files, THD metrics, the time grid.
* ``ros_common``  rclpy plumbing of every node: QoS, parameters, diagnostics, node main,
                  the JointState wire format.
* cores           ``model``, ``gp``, ``tube``, ``control``: the controller side (plain
                  Python, never rclpy). The plant core is the top-level ``plant_sim_node``
                  package, the droop core ``droop_node``; the three never import each other.
* ``nodes``       the controller side's node adapters (lrmpc, gp_estimator).
* ``apps``        orchestrator (lrmpc-launch), monitor, report, analysis.
"""

import os as _os

# One BLAS thread: numpy/scipy's OpenBLAS otherwise spins 2 threads per process, which on
# a 2-core machine made GP fits up to 20x slower next to the control loop (results are
# bit-identical either way). Set before numpy is imported by any sub-package.
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__version__ = "0.1.0"
