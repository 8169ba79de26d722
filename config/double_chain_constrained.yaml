# Double chain (30), Fig. 4: u_max = [1, 1, 1], M = 10.
#   ros2 launch gradnmpc_ros double_chain.launch.py config:=double_chain_constrained.yaml
#   ros2 run gradnmpc_ros experiment config/double_chain_constrained.yaml [--lockstep]
# Measured with `experiment` (2-core machine), to the tolerance below: real time 133 s (before
#   reseed: auto); lockstep 120-200 s (depending on rounding).
/**/sim:
  ros__parameters:
    model: double_chain
    ts: 0.01
    x0: [-5.0, 5.0, 10.0, -20.0, 8.0]
    integrator: euler
    process_noise: 0.0
    seed: 0
    lockstep: false
/**/controller:
  ros__parameters:
    model: double_chain
    ts: 0.01
    horizon: 10
    u_max: [1.0, 1.0, 1.0]
    initial_sequence: zeros
    seed: 0
    h0: 1.0
    h_min: 1.0e-6
    refinement: newton
    state_timeout: 1.0
    tick_on_state: false
experiment:
  ros__parameters:
    tolerance: 0.05
    settle_time: 1.0
    max_time: 300.0
