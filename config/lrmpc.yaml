# Per-DG controller node (/dg1/lrmpc, ...). Defaults: paper Table I with the documented
# corrections (README "Departures from the paper").
/**/lrmpc:
  ros__parameters:
    controller: lrmpc            # lrmpc | rmpc | mpc | pi
    reference:
      v_d: 489.8979485566356     # V: rated peak phase voltage of 600 V line-to-line (amplitude-invariant dq)
      v_q: 0.0                   # V
    pi:
      f_current_hz: 1500.0       # inner current-loop crossover (on the delay-compensated state)
      f_voltage_hz: 450.0        # outer voltage-loop crossover
