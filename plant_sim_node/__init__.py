"""Microgrid plant simulator core (plain numpy/scipy; never imports rclpy). Module map:

* ``scenario``   the scenario files (config/scenarios/*.yaml): dataclasses, strict parsing
* ``loads``      load models (constant impedance, harmonic, constant power) in dq
* ``network``    the one linear model: DGs, buses, lines, loads; matrices, exact
                 discretisation, phasor steady state and initial state
* ``frames``     each DG's own (droop) frame and the bus PLLs against the common frame
* ``log``        the record of a run (per-step samples, fine grid, abc waveforms)
* ``simulator``  ``make_simulator(scenario, seed)`` -> ``MicrogridSimulator``
                 (``measure()`` / ``make_step()``)
* ``transforms`` Clarke / Park transforms
* ``node``       the ``plant_sim`` ROS adapter (the only module that imports rclpy)

    from plant_sim_node.simulator import make_simulator
    sim = make_simulator("single-dg-harmonic", seed=0)

See docs/plant.md (single DG) and docs/multi_dg.md (networks).
"""
