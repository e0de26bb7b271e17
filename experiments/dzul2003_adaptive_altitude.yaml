name: dzul2003_adaptive_altitude
description: >
  Dzul, Lozano & Castillo: two identical VARIO helicopters on vertical stands fly the same
  altitude and yaw set-point changes, one with the adaptive altitude law, one with the
  non-adaptive pole-placement law (both with yaw pole placement after cancelling the
  coupling). The real stand's k1 is below the identified 6.208 (here 6.05), so the hover
  collective k2/k1 = 1.62 differs from the controllers' initial estimate 1.6; its known
  interval is 1.6 +- 0.22. Expected (paper section IV): the non-adaptive law settles with a
  steady-state altitude error, the adaptive one does not.
  Start from hover: u1 = theta0 - alpha2 (z - z_d) equals the true hover collective k2/k1 only
  at z - z_d = (theta0 - k2/k1) / alpha2 = (1.6 - 9.8/6.05) / 0.08 = -0.24793 m, the altitude at
  which the non-adaptive law holds the helicopter. Both stands start there at rest (zero
  acceleration at t = 0); the adaptive law then integrates the error away, the fixed one keeps it.
  Yaw: eq 16 with the paper's k7 = k8 = 0.1 is psi'' = -0.1 psi' - 0.1 (psi - psi_d), damping
  0.16 (61 % overshoot, 80 s to settle); helilab keeps k8 = 0.1 and uses k7 = 0.45 (damping 0.71).
fleet:
  - id: adaptive
    type: vstand_yaw
    params: {set: vstand_yaw-dzul2003, k1: 6.05}
    design_params: vstand_yaw-dzul2003
    initial: {altitude: -0.24793}  # m below trim: the hover point of theta0 (see description)
    controller: {type: dzul, adaptive: true, k7: 0.45}
  - id: fixed
    type: vstand_yaw
    params: {set: vstand_yaw-dzul2003, k1: 6.05}
    design_params: vstand_yaw-dzul2003
    initial: {altitude: -0.24793}
    controller: {type: dzul, adaptive: false, k7: 0.45}
topology:
  edges:
    - {follower: adaptive, source: reference}
    - {follower: fixed, source: reference}
reference:
  altitude:
    - step: {time: 5.0, magnitude: 0.2}
  yaw:
    - step: {time: 60.0, magnitude: 30.0}
plant:
  model: nonlinear
  seed: 5
run:
  duration: 150
  control_rate: 100
  integration_step: 0.001
