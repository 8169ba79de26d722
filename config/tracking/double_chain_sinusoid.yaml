# Double chain (30) following a sinusoid (issue 20), the chained form of a car on a wave:
# x1 = 0.5 t, x3 = 0.2 sin(pi x1 / 2) with its slope x2 = dx3/dx1, x5 = 0.1 cos(pi x1 / 2) with
# x4 = dx5/dx1; two periods (16 s), inputs by least squares on g(x) (feedforward: model), M = 10.
# The reference section is data for gradnmpc_ros.core.tracks.reference_from_config (no node
# reads it): `experiment` sends it on plan or reference. Measured by benchmarks/tracking.py.
/**/sim:
  ros__parameters:
    model: double_chain
    ts: 0.01
    x0: [0.0, 0.3141592653589793, 0.0, 0.0, 0.1]
    integrator: euler
    process_noise: 0.0
    seed: 0
    lockstep: false
/**/controller:
  ros__parameters:
    model: double_chain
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
    tolerance: 0.01
    settle_time: 0.5
    max_time: 60.0
reference:
  ros__parameters:
    kind: sinusoid
    duration: 16.0
    frequency: 0.125
    rate: [0.5, 0.0, 0.0, 0.0, 0.0]
    amplitude: [0.0, 0.3141592653589793, 0.2, 0.15707963267948966, 0.1]
    phase: [0.0, 1.5707963267948966, 0.0, 3.141592653589793, 1.5707963267948966]
    feedforward: model
