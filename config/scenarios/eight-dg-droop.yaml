name: eight-dg-droop
description: >-
  Eight DGs (Table I filters) with unequal droop gains and unequal lines (13.8 kV side) to a
  common load bus: four-dg-droop doubled, each load twice as large so that every DG carries
  about what it carries there: 680 kVA / 0.9 constant impedance at 100 ms, a 200 kVA
  5th+7th harmonic load (38 % current THD) at 250 ms, a 1 MW constant-power load at 400 ms
  and a 400 kVA / 0.8 constant impedance at 550 ms. Virtual resistance by config/droop.yaml's
  rule R_v,i = 0.25 pu per Hz/MW * m_i, as in two-dg-droop (docs/multi_dg.md). The scaling
  benchmark's largest case (docs/realtime.md).
duration: 0.9
dgs:
  dg1:
    parameters: {}
    uncertainty: {dR_rel: 0.1, dL_rel: 0.2, dC_rel: 0.1}
    droop: {m: 0.6, n: 0.5}
  dg2:
    parameters: {}
    uncertainty: {dR_rel: 0.1, dL_rel: 0.2, dC_rel: 0.1}
    droop: {m: 0.9, n: 0.87}
  dg3:
    parameters: {}
    uncertainty: {dR_rel: 0.1, dL_rel: 0.2, dC_rel: 0.1}
    droop: {m: 0.75, n: 0.65}
  dg4:
    parameters: {}
    uncertainty: {dR_rel: 0.1, dL_rel: 0.2, dC_rel: 0.1}
    droop: {m: 1.2, n: 1.0}
  dg5:
    parameters: {}
    uncertainty: {dR_rel: 0.1, dL_rel: 0.2, dC_rel: 0.1}
    droop: {m: 0.7, n: 0.6}
  dg6:
    parameters: {}
    uncertainty: {dR_rel: 0.1, dL_rel: 0.2, dC_rel: 0.1}
    droop: {m: 1.0, n: 0.9}
  dg7:
    parameters: {}
    uncertainty: {dR_rel: 0.1, dL_rel: 0.2, dC_rel: 0.1}
    droop: {m: 0.8, n: 0.7}
  dg8:
    parameters: {}
    uncertainty: {dR_rel: 0.1, dL_rel: 0.2, dC_rel: 0.1}
    droop: {m: 1.1, n: 0.95}
network:
  buses:
    pcc: {shunt_Q: 20.0e+3}
  lines:
    - {name: line1, from: dg1, to: pcc, R: 0.35, X: 1.16, side: hv}
    - {name: line2, from: dg2, to: pcc, R: 0.50, X: 1.60, side: hv}
    - {name: line3, from: dg3, to: pcc, R: 0.25, X: 0.90, side: hv}
    - {name: line4, from: dg4, to: pcc, R: 0.45, X: 1.40, side: hv}
    - {name: line5, from: dg5, to: pcc, R: 0.30, X: 1.00, side: hv}
    - {name: line6, from: dg6, to: pcc, R: 0.55, X: 1.70, side: hv}
    - {name: line7, from: dg7, to: pcc, R: 0.40, X: 1.25, side: hv}
    - {name: line8, from: dg8, to: pcc, R: 0.28, X: 0.95, side: hv}
loads:
  - {name: z1, type: constant_impedance, bus: pcc, t_on: 0.1, S: 680.0e+3, pf: 0.9}
  - {name: nl1, type: harmonic, bus: pcc, t_on: 0.25, S1: 200.0e+3, pf: 1.0, orders: [5, 7],
     thd: 38.0}
  - {name: cpl1, type: constant_power, bus: pcc, t_on: 0.4, P: 1.0e+6, Q: 0.0}
  - {name: z2, type: constant_impedance, bus: pcc, t_on: 0.55, S: 400.0e+3, pf: 0.8}
measurement_noise: {variance: 0.01, unit: SI}
metrics:
  thd_window: auto            # [0.75, 0.9): 9 cycles, from 200 ms after the last event
  thd_max_order: 50
  settle_time: 0.2
