# GP load-current estimator, one node per DG (/dg1/gp_estimator, ...).
# Keys are GPConfig fields (lrmpc_ros/gp/config.py); docs/gp.md says what each does.
# The paper's plain SE kernel is GPConfig's default (kernel: se); this file selects the
# harmonic kernel (SE + periodic components at 6 and 12 f_0 in dq), which measured better
# in closed loop (README "GP estimator"), with cheap fits on recent data only: a 384-sample
# fit window that straddles the load switching events gave poor hyperparameters in closed
# loop (README), and the cheap fits measured as good as 36 ms ones on every shipped
# scenario (docs/gp.md "Timing").
# T_s (the DG's sampling period, also the estimate's stamp t_k + T_s) is set by lrmpc-launch
# from the scenario's DG parameters; f_0 (fundamental of the harmonic kernel, Hz) keeps
# GPConfig's 60.0 unless given here.
/**/gp_estimator:
  ros__parameters:
    kernel: harmonic
    window: 48                 # samples in the sliding training window (12 ms)
    horizon: 7                 # offsets predicted: N + 2 for the MPC horizon N = 5 (the estimate
                               # is from k-1; the preview's cubic needs one sample past k+N)
    refit_interval: 250        # steps between hyperparameter fits (62.5 ms)
    refit_latency: 100         # a fit started at k is adopted at k + 100 (deterministic)
    refit_mode: process        # fits in a spawned worker process, never a thread of this one
    fit_window: 48             # samples used by a fit (12 ms), warm-started from the last fit
    n_restarts: 0              # ... without random restarts
    max_iter: 5                # ... and at most 5 L-BFGS-B iterations: ~5 ms of CPU per fit,
                               # < 10 % of a core at real time (docs/gp.md "Timing")
    changepoint_sigma: 10.0    # restart the window on a sample 10 sigma outside the band
