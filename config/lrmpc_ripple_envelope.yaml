# Overlay for config/lrmpc.yaml (give it after that file: --params-file config/lrmpc.yaml
# --params-file config/lrmpc_ripple_envelope.yaml --params-file config/gp_estimator.yaml):
# rmpc's design W_2 for the harmonic loads' ripple (docs/robustness.md "The envelope of
# W_2"). The shipped envelope assumes deviations of 1 % from the steady state; rmpc at
# 51 % current THD deviates by up to 9.1 % (v) and 5.7 % (u), and its realised w leaves
# W on up to 11 % of the steps. This envelope covers it (rmpc w_coverage 1.000 on every
# Table II / III row), K is still searched on the 1 % envelope (mpc.ancillary_w2_*), so
# its harmonic rejection stays, and X is sized for the larger tube (464 V on v_d).
# Measured cost: rmpc THD +0.1 to +1.7 %, lrmpc +0.1 to +1.0 % on the single-DG
# scenarios, but lrmpc on four-dg-droop unstable (THD 0.08 -> 0.53 %, oscillation from
# 0.85 s) and on eight-dg-droop twice the THD: not the default.
/**/lrmpc:
  ros__parameters:
    mpc:
      w2_dv_pu: 0.10     # v within 10 % of v_peak of its steady state (measured 5.3 / 9.1 %)
      w2_du_pu: 0.06     # u within 6 % (measured 3.3 / 5.7 %)
      v_max_pu: 2.05     # X: the smallest box on a 0.05 pu grid leaving 5 % of v_peak
