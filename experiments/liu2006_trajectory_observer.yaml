name: liu2006_trajectory_observer
description: >
  The liu2006_trajectory flight (three Liu & Nowotny 3-DOF helicopters in a serial chain, stick-slip
  friction, 4096-count encoders; the same waypoints, 130 s and 500 Hz) with rate measurements as poor
  as first-order differences of those encoders at the 500 Hz control rate: the difference of two
  roundings has sigma sqrt(2) (2 pi / 4096) / sqrt(12) / Ts = 0.313 rad/s = 17.9 deg/s (simulated as
  white Gaussian noise of that sigma on the rates). Every controller runs a steady-state Kalman
  filter on its design model, corrected by the encoder angles only, and feeds back the filter's
  rates. Process noise: 0.05 V on each motor (unmodelled thrust) and 0.3 deg/s per sqrt(s) on the
  travel rate (the stick-slip friction the design model lacks), chosen for tracking as with clean
  rates at the clean-rate input noise (README). benchmarks/bench_estimator.py flies it with and
  without the filters. Weights: the hand-picked ones the README names (not liu2006_trajectory's).
fleet:
  - id: heli1
    type: tandem3dof
    params: tandem3dof-liu2006
    estimator: {type: kalman, input_noise: {V_f: 0.05, V_b: 0.05}, state_noise: {travel_rate: 0.3}}
  - id: heli2
    type: tandem3dof
    params: tandem3dof-liu2006
    estimator: {type: kalman, input_noise: {V_f: 0.05, V_b: 0.05}, state_noise: {travel_rate: 0.3}}
  - id: heli3
    type: tandem3dof
    params: tandem3dof-liu2006
    estimator: {type: kalman, input_noise: {V_f: 0.05, V_b: 0.05}, state_noise: {travel_rate: 0.3}}
topology: serial
design:
  strategies: [serial, decentralized, centralized]
  Q: [100, 10, 100, 1, 1, 1, 50, 10]
  R: [1, 1]
  X0: identity
reference:
  elevation:
    - waypoints:
        points: [[0, 0], [2, 0], [6, 10], [30, 10], [34, 5], [55, 5], [59, 12], [85, 12], [90, 0]]
        smoothing: 0.5
  travel:
    - waypoints:
        points: [[0, 0], [5, 0], [15, 30], [45, 30], [60, -10], [90, -10], [100, 0]]
        smoothing: 0.5
plant:
  model: nonlinear
  saturation: true
  friction: {static: 0.02, coulomb: 0.015, viscous: 0.005}
  encoder_counts: 4096
  noise: {elevation_rate: 17.9, pitch_rate: 17.9, travel_rate: 17.9}  # deg/s, see description
  seed: 7
run:
  duration: 130
  control_rate: 500  # as liu2006_trajectory.yaml
