"""Droop power-sharing layer of one DG (plain numpy; only ``node`` imports rclpy). Module map:

* ``droop``  the core: DroopConfig (gains, units, virtual impedance rule), DroopController
             (P, Q -> LPF -> f_i, v*; ``make_step`` per sample), FirstOrderLowPass
* ``config`` a DG's DroopConfig from the params files (config/droop.yaml) and the scenario
* ``node``   the ``droop`` ROS adapter

    from droop_node.droop import DroopConfig, DroopController
    ctl = DroopController(DroopConfig(m=0.6, n=0.5))      # Table I, DG 1
    out = ctl.make_step(v_dq, i_o_dq)                       # every T_s
    out.f_hz, out.v_ref, out.p_filtered, out.q_filtered

See docs/multi_dg.md.
"""
