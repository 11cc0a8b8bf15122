"""Microgrid plant simulator core: scenarios, loads, the dq network, the simulator, metrics.

Plain Python (numpy/scipy); never imports rclpy. Entry points::

    from plant_sim_node.scenario import load_scenario, Scenario
    from plant_sim_node.simulator import MicrogridSimulator, Measurement
    from lrmpc_ros.common import metrics

See docs/plant.md.
"""
