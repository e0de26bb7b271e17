name: vstand_yaw_setpoints
description: >
  Two Dzul, Lozano & Castillo VARIO helicopters on vertical stands (altitude z, yaw psi) in a
  serial chain: the leader climbs 0.2 m at t = 1 s and turns 30 deg at t = 8 s, the second
  stand follows the first. LQ trackers with integral action on the eqs 8-9 model.
fleet:
  - {id: stand1, type: vstand_yaw}
  - {id: stand2, type: vstand_yaw}
topology: serial
design:
  strategies: [serial, decentralized, centralized]
  # states: altitude, yaw, altitude_rate, yaw_rate, int_e_altitude, int_e_yaw
  Q: [50, 20, 5, 1, 20, 5]
  R: [1, 1]
reference:
  altitude:
    - step: {time: 1.0, magnitude: 0.2}
  yaw:
    - step: {time: 8.0, magnitude: 30.0}
plant:
  model: nonlinear
  seed: 2
run:
  duration: 40  # every yaw within 2 % by 21.4 s (13.4 s after the turn); 20 s cut stand2 short
  control_rate: 200
  integration_step: 0.001
