# Example of Grimm et al. (32), Fig. 6 nominal: x0 = (5, 10), M = 1.
#   ros2 launch gradnmpc_ros grimm.launch.py config:=grimm.yaml
#   ros2 run gradnmpc_ros experiment config/grimm.yaml [--lockstep]
# Measured with `experiment` (2-core machine), to the tolerance below: real time 0.14 s;
#   lockstep 0.14 s.
/**/sim:
  ros__parameters:
    model: grimm
    ts: 0.01
    x0: [5.0, 10.0]
    integrator: euler
    process_noise: 0.0
    seed: 0
    lockstep: false
/**/controller:
  ros__parameters:
    model: grimm
    ts: 0.01
    horizon: 1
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
    tolerance: 0.01
    settle_time: 0.5
    max_time: 20.0
