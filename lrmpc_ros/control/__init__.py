"""The controllers of one DG behind one interface (no ROS): one ``make_step`` per sample.

* :mod:`.base` - the ``Controller`` protocol (``step(ControllerInput) ->
  ControllerOutput``, ``reset()``), its input and output records, ``check_finite_vector``.
* :mod:`.tube_controller` - ``MicrogridTubeController``: mpc, rmpc and lrmpc on
  :class:`lrmpc_ros.tube.TubeMPC` with the delay-augmented LC model;
  ``TubeControllerConfig`` (the ``mpc.*`` parameters), the W_2 bound L_2 over the
  operating envelope, the state box and the input polygon.
* :mod:`.pi` - ``PIController``, the cascaded dq PI baseline (the paper's
  "Conventional PI"), ``PIConfig``.
* :mod:`.factory` - ``make_controller`` / ``make_estimator`` from a DG's flat node
  parameters, so in-process runs and the ROS nodes build the same objects.
* :mod:`.record_row` - ``controller_row``, the recorded row of one step (both modes).
"""
