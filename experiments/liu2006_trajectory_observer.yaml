name: liu2006_trajectory_observer
description: >
  The liu2006_trajectory flight (three Liu & Nowotny 3-DOF helicopters in a serial chain, stick-slip
  friction, 4096-count encoders) with rate measurements as poor as first-order differences of those
  encoders at 1 kHz: the difference of two roundings has sigma sqrt(2) (2 pi / 4096) / sqrt(12) / Ts
  = 0.626 rad/s = 35.9 deg/s (simulated as white Gaussian noise of that sigma on the rates). Every
  controller runs a steady-state Kalman filter on its design model, corrected by the encoder angles
  only, and feeds back the filter's rates. Process noise: 0.05 V on each motor (unmodelled thrust)
  and 0.3 deg/s per sqrt(s) on the travel rate (the stick-slip friction the design model lacks),
  chosen for tracking as with clean rates at the clean-rate input noise (README).
  benchmarks/bench_estimator.py flies it with and without the filters.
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
        points: [[0, 0], [2, 0], [4, 10], [14, 10], [16, 5], [26, 5], [28, 12], [38, 12], [40, 0]]
        smoothing: 0.5
  travel:
    - waypoints:
        points: [[0, 0], [6, 0], [9, 30], [20, 30], [23, -10], [32, -10], [35, 0]]
        smoothing: 0.5
plant:
  model: nonlinear
  saturation: true
  friction: {static: 0.02, coulomb: 0.015, viscous: 0.005}
  encoder_counts: 4096
  noise: {elevation_rate: 35.9, pitch_rate: 35.9, travel_rate: 35.9}
  seed: 7
run:
  duration: 45
  control_rate: 1000
