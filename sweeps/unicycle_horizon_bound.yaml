# Unicycle (29) from the paper's start (0, 5, 0): time to |x| < 1e-3 against the horizon M for
# each input bound (null: unbounded). Random initial sequence, as the paper's Fig. 2.
#   ros2 run gradnmpc_ros sweep run unicycle_horizon_bound -o unicycle_horizon_bound.csv
# Slow cases are capped at max_time (400 s simulated) and reported as not converged.
description: unicycle, horizon M x input bound, the paper's start
model: unicycle
ts: 0.01
tolerance: 1.0e-3
settle_time: 0.5
max_time: 400.0
axes:
  horizon: [10, 30, 100, 300]
  u_max: [0.3, 1.0, null]
  x0: paper
  initial_sequence: random
