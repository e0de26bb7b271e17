name: identify_tandem3dof
description: >
  Closed-loop identification flight of one 3-DOF helicopter (issue 15, part 1). The stabilising
  tracker is designed on the book model (Liu & Nowotny Table 1, design_params); the excitation is
  added to its reference: a Schroeder-phased multisine on elevation (0.05-0.5 Hz, 6 deg peak) and a
  PRBS on travel (+-12 deg, 1.5 s clock). The truth rig is heavier, has a stronger propeller constant,
  a 30 ms motor lag, 4096-count encoders and rate noise - the rig `fleet identify` recovers
  (see README, "Identification workflow"). Over the bus it is the same reference: the rig's own
  safety supervisor lands the rig if the flight leaves the envelope.
fleet:
  - id: heli2
    type: tandem3dof
    design_params: tandem3dof-liu2006
    params: {set: tandem3dof-liu2006, m_h: 1.55, K_f: 0.66}
topology: serial
design:
  strategies: [serial]
  Q: [100, 10, 100, 1, 1, 1, 50, 10]
  R: [1, 1]
reference:
  elevation:
    - multisine: {amplitude: 6.0, band: [0.05, 0.5], period: 20.0, start: 1.0}
  travel:
    - prbs: {amplitude: 12.0, clock: 1.5, order: 7, seed: 4, start: 1.0}
plant:
  model: nonlinear
  motor_lag: 0.03
  encoder_counts: 4096
  noise: {elevation_rate: 0.05, pitch_rate: 0.05, travel_rate: 0.05}
  seed: 11
run:
  duration: 60
  control_rate: 500
