name: single-dg-cpl
description: >-
  Paper Sec. V-B (Fig. LRMPCCP): 340 kVA / 0.9 constant impedance at 50 ms; 500 kVA constant power load (PF 1) in parallel with a 5th+7th harmonic load (100 kVA, 38 % current THD) at 70 ms.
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
    orders: [5, 7]
    thd: 38.0
    distribution: inverse
    phases: rectifier
    fundamental: current
  - name: cpl1
    type: constant_power
    bus: dg1
    t_on: 0.07
    P: 500.0e+3
    Q: 0.0
    tau: 1.0e-3
    v_min_pu: 0.5
measurement_noise: {variance: 0.01, unit: SI}
metrics:
  thd_window: [0.1, 0.2]      # 6 cycles at 60 Hz = 4000 samples at 40 kHz
  thd_max_order: 50
