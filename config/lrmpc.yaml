# Per-DG controller node (/dg1/lrmpc, ...). Defaults: paper Table I with the documented
# corrections (README "Departures from the paper").
/**/lrmpc:
  ros__parameters:
    controller: lrmpc            # lrmpc | rmpc | mpc | pi
    reference:
      v_d: 489.8979485566356     # V: rated peak phase voltage of 600 V line-to-line (amplitude-invariant dq)
      v_q: 0.0                   # V
    pi:                          # one setting for every scenario: control/pi_design.py, docs/robustness.md
      f_current_hz: 876.8        # inner current-loop crossover (on the delay-compensated state)
      f_voltage_hz: 412.4        # outer voltage-loop crossover
      integral_ratio_current: 24.67  # omega_c / omega_i of the current loop
      integral_ratio_voltage: 2.109  # omega_c / omega_i of the voltage loop
      active_damping_ohm: -0.5091    # ohm: u -= R_ad i_c (capacitor current); negative: the
                                     # one-step prediction inverts the sign near Nyquist
      load_feedforward_hz: 1469.0    # Hz: first-order low-pass of the i_o feed-forward (0: none)
      voltage_feedforward_gain: 0.3479  # k_v: share of the predicted capacitor voltage fed forward
    mpc:
      # lrmpc's stage cost tracks the nominal trajectory under the previewed load current
      # (lrmpc_ros/tube/stage_reference.py, docs/tube.md section 6); steady: the steady
      # state of each stage (the paper's references; mpc / rmpc, which hold i_o)
      stage_reference: trajectory  # trajectory | steady
      reference_input_weight: 0.001 # rho: input weight of that fit relative to R
      # lrmpc's load-current preview (lrmpc_ros/control/preview.py, docs/preview.md)
      lrmpc_preview: auto          # auto | ar | periodic | gp | hold: the mean of i_o; auto
                                   # (periodic, gp, hold; the AR only when chosen)
                                   # picks by realised 1..N+1-step errors, else the hold
      lrmpc_w1: calibrated         # calibrated: W-hat_1 from the realised errors of the mean
                                   # used | gp: the paper's chi-square radius + Delta mu
      lrmpc_w1_floor_a: 10.0       # A: smallest W-hat_1 half-width (keeps the tube, where the
                                   # law is the robust K, from shrinking: docs/robustness.md)
      lrmpc_w1_window: 200         # steps of realised errors kept (2 x min_errors: a
                                   # transient's errors leave the bound after 200 steps)
      lrmpc_w1_min_errors: 99      # errors before the learned set is used (99 % confidence)
      lrmpc_use_revision_dmu: true # lrmpc_w1 gp: Delta mu of the per-offset means
      lrmpc_ripple_order: 6        # the dq current repeats at 6 f (harmonics 6n +- 1)
      lrmpc_change_sigma: 8.0      # a load change: innovation beyond 8 running rms ...
      lrmpc_change_floor_a: 5.0    # ... and beyond 5 A
      lrmpc_min_skill: 0.5         # auto: a prediction only if its rms error <= 0.5 x hold's
      # lrmpc's learned W_2 (lrmpc_ros/control/model_error.py, docs/preview.md section 4)
      lrmpc_w2: learned            # learned: L2 from the realised model error | periodic: and
                                   # w_2 previewed one period back (opt-in, single DGs:
                                   # config/lrmpc_w2_periodic.yaml) | design: rmpc's
      lrmpc_w2_window: 200         # steps of realised model errors kept (as W-hat_1)
      lrmpc_w2_min_errors: 99      # errors before the learned L2 is used (99 % confidence)
      lrmpc_w2_floor: 0.02         # smallest learned L2, as a fraction of the design L2
      lrmpc_w2_cap: 2.0            # largest learned L2, as a multiple of the design L2
      lrmpc_w2_preview_gain: 0.5   # lrmpc_w2 periodic: the share of w_2 one period back
                                   # fed to the nominal model (docs/preview.md section 8)
      # lrmpc's estimate of the true L_f, C_f from the same realised periods
      # (lrmpc_ros/control/parameter_estimate.py, docs/preview.md section 6): a recorded
      # diagnostic (filter_theta in run.npz, filter_estimate in summary.json), not used by
      # the law; off: each estimate takes 4-14 ms after its step's command
      lrmpc_filter_estimate: false
      lrmpc_filter_estimate_window: 400  # realised periods fitted
      lrmpc_filter_estimate_every: 200   # steps between two estimates
      # the filter of the mpc / rmpc / lrmpc model relative to the DG's nominal R_f, L_f,
      # C_f (0: the nominal, the paper's); e.g. the filter_estimate of an earlier run
      # (commissioning, docs/preview.md section 7: check the tube's room in X)
      model_dR_rel: 0.0
      model_dL_rel: 0.0
      model_dC_rel: 0.0
      # learned ripple input u_h at +-6 f and +-12 f (the 5th/7th and 11th/13th harmonics;
      # lrmpc_ros/control/harmonic_compensation.py, docs/harmonics.md); beyond the paper
      harmonic_compensation: lrmpc # none | lrmpc | tube (rmpc and lrmpc)
      harmonic_multiples: 2        # orders +-lrmpc_ripple_order n, n = 1..2
      harmonic_gain: 0.005         # gamma per step; 4x this diverged on four-dg-droop
      harmonic_cap_pu: 0.1         # |u_h| <= 0.1 v_peak; the QP plans inside U shrunk by it
