# Short scenario for the ROS-mode tests (200 steps of 250 us): load step at 10 ms,
# harmonic load at 20 ms; THD over the whole 50 ms (3 cycles at 60 Hz, 2000 fine samples).
name: ros-short
description: ROS-mode test scenario (short)
duration: 0.05
dgs:
  dg1:
    parameters: {}
    uncertainty: {dR_rel: 0.1, dL_rel: 0.2, dC_rel: 0.1}
loads:
  - {name: z1, type: constant_impedance, bus: dg1, t_on: 0.01, S: 340.0e+3, pf: 0.9}
  - {name: nl1, type: harmonic, bus: dg1, t_on: 0.02, S1: 100.0e+3, orders: [5, 7], thd: 38.0}
measurement_noise: {variance: 0.01, unit: SI}
metrics:
  thd_window: [0.0, 0.05]
  thd_max_order: 50
