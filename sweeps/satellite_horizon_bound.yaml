# Satellite (31) from the paper's start (0.1, 0.1, 0.707): time to |x| < 1e-3 against the horizon
# M for each input bound (null: unbounded).
#   ros2 run gradnmpc_ros sweep run satellite_horizon_bound -o satellite_horizon_bound.csv
description: satellite, horizon M x input bound, the paper's start
model: satellite
ts: 0.01
tolerance: 1.0e-3
settle_time: 0.5
max_time: 60.0
axes:
  horizon: [10, 30, 100, 300]
  u_max: [5.0, 20.0, null]
  x0: paper
