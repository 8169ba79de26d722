# Unicycle (29) from random starts: the paper's remark that any start converges. 30 starts uniform
# in [-5, 5] m x [-5, 5] m x [-pi, pi] rad, 3 seeds of the random initial sequence each.
#   ros2 run gradnmpc_ros sweep run unicycle_random_starts -o unicycle_random_starts.csv
description: unicycle, random starts in a box, 3 seeds each
model: unicycle
seed: 0
tolerance: 1.0e-3
settle_time: 0.5
max_time: 120.0
axes:
  horizon: 100
  u_max: 1.0
  initial_sequence: random
  x0: {box: [[-5.0, 5.0], [-5.0, 5.0], [-3.14159, 3.14159]], count: 30}
  seed: {range: [0, 3]}
