# Unicycle (29), Fig. 2: parallel parking from (0, 5, 0), M = 10, unconstrained, random u_{0,M}.
#   ros2 launch gradnmpc_ros unicycle.launch.py config:=unicycle.yaml
#   ros2 run gradnmpc_ros experiment config/unicycle.yaml [--lockstep]
# Measured with `experiment` (2-core machine), to the tolerance below: real time 0.24-0.83 s
#   (the command reaches the simulator up to a tick late, which slows the first manoeuvre);
#   lockstep 0.12 s (tick 12).
/**/sim:
  ros__parameters:
    model: unicycle
    ts: 0.01
    x0: [0.0, 5.0, 0.0]
    integrator: euler
    process_noise: 0.0
    seed: 0
    lockstep: false
/**/controller:
  ros__parameters:
    model: unicycle
    ts: 0.01
    horizon: 10
    u_max: []
    initial_sequence: random
    seed: 0
    h0: 1.0
    h_min: 1.0e-6
    refinement: newton
    state_timeout: 1.0
    tick_on_state: false
experiment:
  ros__parameters:
    tolerance: 0.01
    settle_time: 0.5
    max_time: 20.0
