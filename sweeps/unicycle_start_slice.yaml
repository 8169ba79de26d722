# Unicycle (29): success and time to |x| < 1e-3 over a slice of starts, (x, y) on a 9 x 9 grid at
# heading 0 (the heat maps of docs/sweeps.md).
#   ros2 run gradnmpc_ros sweep run unicycle_start_slice -o unicycle_start_slice.csv
description: unicycle, starts on an (x, y) grid at theta = 0
model: unicycle
tolerance: 1.0e-3
settle_time: 0.5
max_time: 120.0
axes:
  horizon: 100
  u_max: 1.0
  initial_sequence: random
  x0: {grid: [{linspace: [-4.0, 4.0, 9]}, {linspace: [-4.0, 4.0, 9]}, 0.0]}
