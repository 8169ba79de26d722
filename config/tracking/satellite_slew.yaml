# Under-actuated satellite (31) slewing through three attitudes (issue 20): from identity to
# q = (0.2, 0, 0) in 2 s, hold 1 s, to (0.2, 0.2, 0) in 2 s, hold, to (0, 0, 0.2) in 2 s, hold;
# the vector quaternion interpolated linearly, inputs by least squares on g(x) (the third
# axis has no actuator: g(x) reaches q3 only through q1, q2), M = 10, |w| <= 20.
# The reference section is data for gradnmpc_ros.core.tracks.reference_from_config (no node
# reads it): `experiment` sends it on plan or reference. Measured by benchmarks/tracking.py.
/**/sim:
  ros__parameters:
    model: satellite
    ts: 0.01
    x0: [0.0, 0.0, 0.0]
    integrator: euler
    process_noise: 0.0
    seed: 0
    lockstep: false
/**/controller:
  ros__parameters:
    model: satellite
    ts: 0.01
    horizon: 10
    u_max: [20.0, 20.0]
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
    max_time: 60.0
reference:
  ros__parameters:
    kind: states
    times: [0.0, 2.0, 3.0, 5.0, 6.0, 8.0, 9.0]
    states: [0.0, 0.0, 0.0, 0.2, 0.0, 0.0, 0.2, 0.0, 0.0, 0.2, 0.2, 0.0, 0.2, 0.2, 0.0,
             0.0, 0.0, 0.2, 0.0, 0.0, 0.2]
    feedforward: model
