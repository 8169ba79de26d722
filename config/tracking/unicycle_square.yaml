# Unicycle (29) following a 1 m square path with corners (issue 20), twice: 0.5 m/s on the
# sides (accelerating and braking at 0.5 m/s^2), stopping to turn in place at 1.6 rad/s
# (0.8 of |omega| <= 2) at each corner; |v| <= 1, M = 10.
# The reference section is data for gradnmpc_ros.core.tracks.reference_from_config (no node
# reads it): `experiment` sends it on plan or reference. Measured by benchmarks/tracking.py.
/**/sim:
  ros__parameters:
    model: unicycle
    ts: 0.01
    x0: [0.0, 0.0, 0.0]
    integrator: euler
    process_noise: 0.0
    seed: 0
    lockstep: false
/**/controller:
  ros__parameters:
    model: unicycle
    ts: 0.01
    horizon: 10
    u_max: [1.0, 2.0]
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
    max_time: 60.0
reference:
  ros__parameters:
    kind: path
    poses: [0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 1.0, 0.0, 0.0]
    speed: 0.5
    accel: 0.5
    laps: 2
