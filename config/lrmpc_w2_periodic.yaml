# Overlay for config/lrmpc.yaml (give it after that file: --params-file config/lrmpc.yaml
# --params-file config/lrmpc_w2_periodic.yaml --params-file config/gp_estimator.yaml):
# lrmpc previews its model error w_2 one ripple period back and feeds half of it to the
# nominal model; its W_2 is then the bound of what the preview leaves (docs/preview.md
# section 8, benchmarks/w2_preview.py). Measured on the single-DG scenarios at the
# shipped plant: THD 0.258 -> 0.125 % (single-dg-harmonic), 0.78-1.95 -> 0.44-1.04 % on
# the Table II / III rows, the mean v_d tightening over the THD window 0.15-0.24 of
# rmpc's, every vertex of the box ok. Off on a DG under droop (previewed on the droop
# networks it degraded them: two-dg-droop 0.03 -> 0.29 %). Not the default: at the box's
# vertices with a smaller L_f the THD is higher (up to +0.14 point), and a command costs
# 50-80 us more.
/**/lrmpc:
  ros__parameters:
    mpc:
      lrmpc_w2: periodic
      lrmpc_w2_preview_gain: 0.5
