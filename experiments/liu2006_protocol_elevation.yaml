name: liu2006_protocol_elevation
description: >
  The paper's protocol (Liu & Nowotny, section V.B, Table 10) for the elevation step, as an experiment to
  tune with `fleet tune --pareto` (docs/fair-comparison.md): three Liu & Nowotny 3-DOF helicopters in a
  serial chain, a 10 deg elevation step for the leader at t = 1 s, and every strategy with its OWN
  weights: serial = every helicopter flies the single-helicopter LQ design of its own Q and R (the
  paper's Table 3 step), decentralized and centralized each tuned individually (the paper's "Q tuned
  for each controller individually"). Unlike liu2006_elevation_step.yaml, serial and decentralized do
  not share weights. The weights below are the starting point of each study (the shipped example's);
  the fronts replace them by a choice of the user (error against effort and damping).
fleet:
  - {id: heli1, type: tandem3dof, params: tandem3dof-liu2006}
  - {id: heli2, type: tandem3dof, params: tandem3dof-liu2006}
  - {id: heli3, type: tandem3dof, params: tandem3dof-liu2006}
topology: serial
design:
  # Weights per helicopter on [elevation, pitch, travel, elevation_rate, pitch_rate, travel_rate,
  # int_e_elevation, int_e_travel] (SI: rad, rad/s, rad s) and on [V_f, V_b] (V); tuned by
  #   fleet tune experiments/liu2006_protocol_elevation.yaml --pareto --out runs/protocol_elevation \
  #       --trials 120 --scalar-r --X0 identity --dominant-rate 2 --max-input 0.8 --engine local --workers 2
  Q: [0.00718, 209.0, 4.69, 11.9, 35.4, 0.00291, 9760.0, 5.32]  # default: each strategy below has its own
  R: [0.0105, 0.0105]
  X0: identity
  strategies:
    serial:
      Q: [0.00718, 209.0, 4.69, 11.9, 35.4, 0.00291, 9760.0, 5.32]
      R: [0.0105, 0.0105]
    decentralized:
      Q: [0.00718, 209.0, 4.69, 11.9, 35.4, 0.00291, 9760.0, 5.32]
      R: [0.0105, 0.0105]
    centralized:
      Q: [0.00262, 13.9, 1740.0, 0.00327, 0.03, 2.58, 6180.0, 8.73]
      R: [0.0115, 0.0115]
reference:
  elevation:
    - step: {time: 1.0, magnitude: 10.0}
plant:
  model: nonlinear
  saturation: true
  seed: 1
run:
  duration: 20
  control_rate: 1000
