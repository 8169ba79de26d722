# Double chain (30) from 40 random starts uniform in the ball of radius 25 (the paper's start has
# |x0| = 25.6).
#   ros2 run gradnmpc_ros sweep run double_chain_random_starts -o double_chain_random_starts.csv
description: double chain, random starts in a ball of radius 25
model: double_chain
seed: 0
tolerance: 1.0e-3
settle_time: 0.5
max_time: 300.0
axes:
  horizon: 100
  u_max: 1.0
  x0: {ball: {center: [0, 0, 0, 0, 0], radius: 25.0}, count: 40}
