# Two DGs, each with its own load (ROS-mode tests: lockstep over several DGs).
name: ros-two-dg
description: ROS-mode test scenario (two DGs, short)
duration: 0.05
dgs:
  dg1:
    parameters: {}
  dg2:
    parameters: {}
    reference: {v_d: 480.0, v_q: 0.0}
loads:
  - {name: z1, type: constant_impedance, bus: dg1, t_on: 0.01, S: 340.0e+3, pf: 0.9}
  - {name: z2, type: constant_impedance, bus: dg2, t_on: 0.02, S: 200.0e+3, pf: 0.95}
measurement_noise: {variance: 0.01, unit: SI}
metrics:
  thd_window: [0.0, 0.05]
  thd_max_order: 50
