# Example of Grimm et al. (32) from (5, 10): the horizon M against the state-noise level, 5 noise
# seeds each, h0 = 1 and 0.5. The paper says other horizons behave like M = 1.
#   ros2 run gradnmpc_ros sweep run grimm_horizon_noise -o grimm_horizon_noise.csv
description: Grimm's example, horizon M x noise level x h0, 5 seeds
model: grimm
tolerance: 0.1
settle_time: 0.5
max_time: 20.0
axes:
  horizon: [1, 2, 3, 5, 10]
  h0: [1.0, 0.5]
  process_noise: [0.0, 0.001, 0.01, 0.1]
  seed: {range: [0, 5]}
