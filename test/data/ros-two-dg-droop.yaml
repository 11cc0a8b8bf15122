# Two DGs with droop on a shared load bus (config/scenarios/two-dg-droop.yaml, shortened
# for the ROS-mode tests: ROS == in-process bit for bit, a DG in another network namespace).
name: ros-two-dg-droop
description: ROS-mode test scenario (two DGs, droop, network; short)
duration: 0.06
dgs:
  dg1:
    parameters: {}
    uncertainty: {dR_rel: 0.1, dL_rel: 0.2, dC_rel: 0.1}
    droop: {m: 0.6, n: 0.5}
  dg2:
    parameters: {}
    uncertainty: {dR_rel: 0.1, dL_rel: 0.2, dC_rel: 0.1}
    droop: {m: 0.9, n: 0.87}
network:
  buses:
    pcc: {shunt_Q: 10.0e+3}
  lines:
    - {name: line1, from: dg1, to: pcc, R: 0.35, X: 1.16, side: hv}
    - {name: line2, from: dg2, to: pcc, R: 0.35, X: 1.16, side: hv}
loads:
  - {name: z1, type: constant_impedance, bus: pcc, t_on: 0.01, S: 340.0e+3, pf: 0.9,
     topology: series}
  - {name: cpl1, type: constant_power, bus: pcc, t_on: 0.03, P: 200.0e+3, Q: 0.0, tau: 1.0e-3,
     v_min_pu: 0.5}
measurement_noise: {variance: 0.01, unit: SI}
metrics:
  thd_window: [0.01, 0.06]
  thd_max_order: 50
  settle_time: 0.01
