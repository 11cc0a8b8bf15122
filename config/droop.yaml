# Per-DG droop node (/dg1/droop, ...): paper eq. (droop) with Table I's gains.
# Readings and departures: docs/multi_dg.md (paper README item 8).
/**/droop:
  ros__parameters:
    f_n: 60.0                    # Hz, no-load frequency
    V_n: 489.8979485566356       # V, no-load d-axis voltage (dq peak phase, 600 V LL)
    cutoff_hz: 10.0              # first-order LPF on P and Q (paper)
    m_unit: Hz/MW                # literal Table I unit
    n_unit: kV/MVAr_hv           # kV (LL rms, 13.8 kV side) per MVAr; V/MVAr = literal reading
    # Departure: a virtual resistance R_v,i = 0.25 pu per Hz/MW * m_i for every DG (0.15 pu at
    # Table I's m_1 = 0.6, 18 mOhm); without it the droop of eq. (droop) is unstable on Table
    # I's network (docs/multi_dg.md). A DG's own section gives only its gains m and n.
    virtual_resistance_pu_per_m: 0.25
    virtual_impedance_cutoff_hz: 0.0   # 0: the virtual impedance acts on the sampled i_o
/dg1/droop:
  ros__parameters:
    m: 0.6
    n: 0.5
/dg2/droop:
  ros__parameters:
    m: 0.9
    n: 0.87
