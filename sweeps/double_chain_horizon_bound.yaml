# Double chain (30) from the paper's start (-5, 5, 10, -20, 8): time to |x| < 1e-3 against the
# horizon M for each input bound (null: unbounded).
#   ros2 run gradnmpc_ros sweep run double_chain_horizon_bound -o double_chain_horizon_bound.csv
description: double chain, horizon M x input bound, the paper's start
model: double_chain
ts: 0.01
tolerance: 1.0e-3
settle_time: 0.5
max_time: 300.0
axes:
  horizon: [10, 30, 100, 300]
  u_max: [1.0, 3.0, null]
  x0: paper
