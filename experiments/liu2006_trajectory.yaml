name: liu2006_trajectory
description: >
  Three Liu & Nowotny 3-DOF helicopters in a serial chain flying a complete trajectory with
  several elevation and travel changes (the paper's Table 11 scenario), smoothed waypoints;
  the truth plant has travel-hinge stick-slip friction, 4096-count encoders and a little noise.
  Timed for the closed loop: the slowest design time constants are 3.2-7.1 s and a serial chain
  adds each follower's lag, so every plateau is held 21-30 s and every ramp takes 4-15 s (the
  earlier 10-11 s plateaus after 2-3 s ramps were left before the leader got there: travel peaked
  at 29 deg for 30, and the chain's end at 21-25 deg). The peak inputs stay below 1 V of the 5 V limits.
fleet:
  - {id: heli1, type: tandem3dof, params: tandem3dof-liu2006}
  - {id: heli2, type: tandem3dof, params: tandem3dof-liu2006}
  - {id: heli3, type: tandem3dof, params: tandem3dof-liu2006}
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
  noise: {elevation_rate: 0.05, pitch_rate: 0.05, travel_rate: 0.05}
  seed: 7
run:
  duration: 130
  control_rate: 500  # 2 ms ZOH: the same L2 errors as 1 kHz to 0.1 %, at half the cost of 130 s
