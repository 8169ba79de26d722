# Satellite (31) from 40 random attitudes: vector quaternions uniform in the ball of radius 0.95.
#   ros2 run gradnmpc_ros sweep run satellite_random_starts -o satellite_random_starts.csv
description: satellite, random starts in the ball of radius 0.95
model: satellite
seed: 0
tolerance: 1.0e-3
settle_time: 0.5
max_time: 60.0
axes:
  horizon: [10, 100]
  u_max: 20.0
  x0: {ball: {center: [0, 0, 0], radius: 0.95}, count: 40}
