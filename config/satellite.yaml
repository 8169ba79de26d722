# Under-actuated satellite (31), Fig. 5: x0 = (0.1, 0.1, 0.707), M = 10, unconstrained.
#   ros2 launch gradnmpc_ros satellite.launch.py config:=satellite.yaml
#   ros2 run gradnmpc_ros experiment config/satellite.yaml [--lockstep]
# Measured with `experiment` (2-core machine), to the tolerance below: real time 0.17 s;
#   lockstep 0.14 s.
/**/sim:
  ros__parameters:
    model: satellite
    ts: 0.01
    x0: [0.1, 0.1, 0.707]
    integrator: euler
    process_noise: 0.0
    seed: 0
    lockstep: false
/**/controller:
  ros__parameters:
    model: satellite
    ts: 0.01
    horizon: 10
    u_max: []
    initial_sequence: zeros
    seed: 0
    h0: 1.0
    h_min: 1.0e-6
    refinement: newton
    state_timeout: 1.0
    tick_on_state: false
experiment:
  ros__parameters:
    tolerance: 0.001
    settle_time: 0.5
    max_time: 20.0
