# Unicycle (29) tracking a figure-8 (issue 20): Gerono's lemniscate 2 m x 1 m, twice, at
# 0.5 m/s peak, |v| <= 1, |omega| <= 2, M = 10, from the path's start (the centre, heading
# pi / 4). The lobes' curvature reaches 4.8 /m, where 0.5 m/s would need 2.4 rad/s: the
# reference slows there to 0.8 * 2 / 4.8 = 0.33 m/s (0.8: bound_fraction).
# The reference section is data for gradnmpc_ros.core.tracks.reference_from_config (no node
# reads it): `experiment` sends it on plan or reference. Measured by benchmarks/tracking.py.
/**/sim:
  ros__parameters:
    model: unicycle
    ts: 0.01
    x0: [0.0, 0.0, 0.7853981633974483]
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
    kind: lemniscate
    width: 2.0
    height: 1.0
    points: 2001
    speed: 0.5
    laps: 2
