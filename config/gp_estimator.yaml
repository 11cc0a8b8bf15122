# GP load-current estimator, one node per DG (/dg1/gp_estimator, ...).
# Keys are GPConfig fields (lrmpc_ros/gp); see docs/gp.md for what each does.
/**/gp_estimator:
  ros__parameters: {}
