name: single-dg-rl-only
description: Constant-impedance load only (340 kVA, PF 0.9 at 20 ms); for offset-free tracking tests.
duration: 0.1
dgs:
  dg1:
    parameters: {}
    uncertainty: {dR_rel: 0.1, dL_rel: 0.2, dC_rel: 0.1}
loads:
  - name: z1
    type: constant_impedance
    bus: dg1
    t_on: 0.02
    S: 340.0e+3
    pf: 0.9
    topology: series
measurement_noise: {variance: 0.01, unit: SI}
metrics:
  thd_window: [0.05, 0.1]
  thd_max_order: 50
