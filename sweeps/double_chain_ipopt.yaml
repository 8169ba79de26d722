# double_chain: Algorithm 1 beside the CasADi + IPOPT NMPC (quadratic stage and terminal cost, the same
# horizon, ts and box bound, warm-started) on the paper's start, bound 1.0; capped at 30 s.
#   ros2 run gradnmpc_ros sweep run double_chain_ipopt -o double_chain_ipopt.csv
description: double_chain, Algorithm 1 vs IPOPT NMPC, the paper's start
model: double_chain
tolerance: 1.0e-3
settle_time: 0.5
max_time: 30.0
ipopt: {state_weight: 1.0, input_weight: 1.0e-4, terminal_weight: 1000.0, max_iter: 100}
axes:
  controller: [gradient, ipopt]
  horizon: [10, 30]
  u_max: 1.0
  x0: paper
