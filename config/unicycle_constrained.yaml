# Unicycle (29), Fig. 3: u_max = [0.3, 0.3]; M = 100 instead of the paper's 10
#   (M = 10 takes thousands of simulated seconds to park).
#   ros2 launch gradnmpc_ros unicycle.launch.py config:=unicycle_constrained.yaml
#   ros2 run gradnmpc_ros experiment config/unicycle_constrained.yaml [--lockstep]
# Measured with `experiment` (2-core machine), to the tolerance below: real time 40.7 s;
#   lockstep 25-50 s (depending on rounding).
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
    horizon: 100
    u_max: [0.3, 0.3]
    initial_sequence: random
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
