"""lrmpc_ros: learning-based tube RMPC for voltage control of islanded AC microgrids.

Sub-packages (none of them imports rclpy, except ``lrmpc_ros.nodes``):

* ``model``        DG parameters (Table I) and the LC-filter model, eq. (4), discretised.
* ``gp``           Gaussian-process load-current estimator (w_1 prediction).
* ``tube``         generic tube-based robust MPC (LQR gain K, S_K, tightened sets, QP).
* ``control``      the microgrid controllers: pi, mpc, rmpc, lrmpc (one ``step`` each).
* ``orchestrator`` ``lrmpc-launch``: scenario runs in-process or as ROS 2 nodes.
* ``nodes``        thin rclpy adapters over the cores above.
"""

import os as _os

# One BLAS thread: numpy/scipy's OpenBLAS otherwise spins 2 threads per process, which on
# a 2-core machine made GP fits up to 20x slower next to the control loop (results are
# bit-identical either way). Set before numpy is imported by any sub-package.
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__version__ = "0.1.0"
