name: two-dg-droop
description: >-
  Paper Sec. "Droop Control for Power Sharing" (Figs. Droop, VF): two DGs (Table I) in
  parallel through their 600/13 800 V transformers and lines Z = 0.35 + j1.16 ohm (13.8 kV
  side) to a common load bus; a 340 kVA / 0.9 constant impedance at 350 ms and a 500 kVA
  constant-power load (PF 1) at 700 ms. Droop: Table I gains plus the virtual resistance of
  config/droop.yaml (docs/multi_dg.md: the droop of eq. (droop) alone is unstable on this
  network).
duration: 1.2
dgs:
  dg1:
    parameters: {}            # Table I defaults (L_f = 100 uH correction)
    uncertainty: {dR_rel: 0.1, dL_rel: 0.2, dC_rel: 0.1}
    droop: {m: 0.6, n: 0.5}   # Table I (Hz/MW, kV/MVAr at 13.8 kV); R_v: config/droop.yaml
  dg2:
    parameters: {}
    uncertainty: {dR_rel: 0.1, dL_rel: 0.2, dC_rel: 0.1}
    droop: {m: 0.9, n: 0.87}
network:
  buses:
    pcc: {shunt_Q: 10.0e+3}   # load bus: 10 kvar shunt capacitance (73.7 uF at 600 V)
  lines:
    - {name: line1, from: dg1, to: pcc, R: 0.35, X: 1.16, side: hv}
    - {name: line2, from: dg2, to: pcc, R: 0.35, X: 1.16, side: hv}
loads:
  - name: z1
    type: constant_impedance
    bus: pcc
    t_on: 0.35
    S: 340.0e+3
    pf: 0.9
    topology: series
  - name: cpl1
    type: constant_power
    bus: pcc
    t_on: 0.7
    P: 500.0e+3
    Q: 0.0
    tau: 1.0e-3
    v_min_pu: 0.5
measurement_noise: {variance: 0.01, unit: SI}
metrics:
  thd_window: auto            # [0.9, 1.2): 18 cycles, from 200 ms after the last event
  thd_max_order: 50
  settle_time: 0.2
