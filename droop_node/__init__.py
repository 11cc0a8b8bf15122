"""Droop power-sharing layer: the ROS-free core (droop.py, config.py) and its node.

    from droop_node.droop import DroopConfig, DroopController
    ctl = DroopController(DroopConfig(m=0.6, n=0.5))      # Table I, DG 1
    out = ctl.make_step(v_dq, i_o_dq)                       # every T_s
    out.f_hz, out.v_ref, out.p_filtered, out.q_filtered

See docs/multi_dg.md.
"""
