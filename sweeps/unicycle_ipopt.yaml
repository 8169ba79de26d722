# unicycle: Algorithm 1 beside the CasADi + IPOPT NMPC (quadratic stage and terminal cost, the same
# horizon, ts and model, the box bound, warm-started) from the paper's start, bounds 1 and unbounded;
# capped at 60 s simulated (IPOPT ticks cost 5-20 ms here).
#   ros2 run gradnmpc_ros sweep run unicycle_ipopt -o unicycle_ipopt.csv
description: unicycle, Algorithm 1 vs IPOPT NMPC, the paper's start
model: unicycle
settle_time: 0.5
max_time: 60.0
ipopt: {state_weight: 1.0, input_weight: 1.0e-4, terminal_weight: 1000.0, max_iter: 100}
axes:
  controller: [gradient, ipopt]
  horizon: [10, 30]
  u_max: [1.0, null]
  x0: paper
  tolerance: [1.0e-2, 1.0e-3]   # |x - x_d| that counts as converged
