name: liu2006_trajectory
description: >
  Three Liu & Nowotny 3-DOF helicopters in a serial chain flying a complete trajectory with
  several elevation and travel changes (the paper's Table 11 scenario), smoothed waypoints;
  the truth plant has travel-hinge stick-slip friction, 4096-count encoders and a little noise.
  Every plateau is held 21-30 s and every ramp takes 4-15 s: timed for the former hand-picked
  weights, whose slowest time constants were 3.2-7.1 s (the earlier 10-11 s plateaus after 2-3 s
  ramps were left before the leader got there). The tuned weights below (slowest time constants
  0.71 / 1.32 / 0.83 s, dominant damping 0.47 / 0.31 / 0.32 serial / decentralized / centralized)
  reach every plateau within 0.3 deg and end within 0.04 deg; peak inputs 0.93 / 1.94 / 2.41 V of
  the +-5 V limits. Followers' L2 error (e_12 + e_23 over elevation and travel, deg s^0.5):
  48.3 serial > 34.8 decentralized > 2.4 centralized. Price: the decentralized and centralized
  gains are high (R 0.042, 0.012) and pass sensor noise to the motors (input noise rms 0.21 and
  0.25 V against 0.045 V serial; README).
fleet:
  - {id: heli1, type: tandem3dof, params: tandem3dof-liu2006}
  - {id: heli2, type: tandem3dof, params: tandem3dof-liu2006}
  - {id: heli3, type: tandem3dof, params: tandem3dof-liu2006}
topology: serial
design:
  # Weights per helicopter on [elevation, pitch, travel, elevation_rate, pitch_rate, travel_rate,
  # int_e_elevation, int_e_travel] (SI: rad, rad/s, rad s) and on [V_f, V_b] (V), from fleet tune
  # (docs/sweeps-tuning.md "The shipped weights" has the two commands; objective total_l2, constraints:
  # dominant damping >= 0.3, peak input <= 80 % of +-5 V): serial and decentralized were first tuned with
  # one shared set (the one serial keeps), centralized on its own; then decentralized on its own.
  # On the (preliminary, 240-trial) fronts of docs/fair-comparison.md the decentralized and centralized
  # weights are still their strategy's best points; serial's own front point (trial 166: 55.7 against
  # 72.4 deg s^0.5 on every vehicle) is not taken, so that serial stays the paper's baseline of
  # decentralized's first, shared tuning; the page shows what separate serial weights change.
  Q: [0.0158, 0.00299, 0.0547, 11.1, 0.164, 426.0, 2110.0, 9960.0]
  R: [1.66, 1.66]
  X0: identity
  strategies:
    serial:
    decentralized:
      Q: [0.00353, 0.00117, 0.0134, 2.72, 0.358, 74.4, 3720.0, 8300.0]
      R: [0.0418, 0.0418]
    centralized:
      Q: [0.00424, 0.00899, 0.00335, 0.743, 0.00201, 0.541, 9820.0, 9790.0]
      R: [0.0116, 0.0116]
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
  noise: {elevation_rate: 0.05, pitch_rate: 0.05, travel_rate: 0.05}
  seed: 7
run:
  duration: 130
  control_rate: 500  # 2 ms ZOH: the same L2 errors as 1 kHz to 0.1 %, at half the cost of 130 s
