name: table2-5-11-13-thd44.62
description: >-
  Paper Table II row: harmonic load with 5th, 11th, 13th at 44.62 % current THD (100 kVA fundamental) at 70 ms after the 340 kVA / 0.9 load at 50 ms (the paper's Fig. SimControl shows the 44.62 % case switched at 65 ms; all Table II files use 70 ms).
duration: 0.2
dgs:
  dg1:
    parameters: {}            # Table I defaults (L_f = 100 uH correction)
    uncertainty: {dR_rel: 0.1, dL_rel: 0.2, dC_rel: 0.1}
    # reference omitted: v_d = v_peak = V_base sqrt(2/3) = 489.9 V, v_q = 0
loads:
  - name: z1
    type: constant_impedance
    bus: dg1
    t_on: 0.05
    S: 340.0e+3
    pf: 0.9
    topology: series
  - name: nl1
    type: harmonic
    bus: dg1
    t_on: 0.07
    S1: 100.0e+3
    pf: 1.0
    orders: [5, 11, 13]
    thd: 44.62
    distribution: inverse
    phases: rectifier
    fundamental: current

measurement_noise: {variance: 0.01, unit: SI}
metrics:
  thd_window: [0.1, 0.2]      # 6 cycles at 60 Hz = 4000 samples at 40 kHz
  thd_max_order: 50
