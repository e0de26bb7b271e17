name: liu2006_protocol_travel
description: >
  The paper's protocol (Liu & Nowotny, section V.B, Table 10) for the travel step, the companion of
  liu2006_protocol_elevation.yaml (docs/fair-comparison.md): three Liu & Nowotny 3-DOF helicopters in
  a serial chain, a 20 deg travel step for the leader at t = 1 s, every strategy with its OWN weights
  (serial = the single-helicopter LQ design of its own Q and R; decentralized and centralized each
  tuned individually). The weights below are the starting point of each study: the hand-picked ones
  of liu2006_travel_step.yaml. The run is 40 s (that example's 60 s cut to what its slowest follower
  needs, 37.4 s after the step): with settling required inside the run, slower designs are infeasible.
fleet:
  - {id: heli1, type: tandem3dof, params: tandem3dof-liu2006}
  - {id: heli2, type: tandem3dof, params: tandem3dof-liu2006}
  - {id: heli3, type: tandem3dof, params: tandem3dof-liu2006}
topology: serial
design:
  # Weights per helicopter on [elevation, pitch, travel, elevation_rate, pitch_rate, travel_rate,
  # int_e_elevation, int_e_travel] (SI: rad, rad/s, rad s) and on [V_f, V_b] (V); tuned by
  #   fleet tune experiments/liu2006_protocol_travel.yaml --pareto --out runs/protocol_travel \
  #       --trials 120 --scalar-r --X0 identity --dominant-rate 2 --max-input 0.8 --engine local --workers 2
  Q: [100, 10, 100, 1, 1, 1, 50, 10]  # default: each strategy below has its own
  R: [1, 1]
  X0: identity
  strategies:
    serial:
      Q: [100, 10, 100, 1, 1, 1, 50, 10]
      R: [1, 1]
    decentralized:
      Q: [100, 10, 100, 1, 1, 1, 50, 10]
      R: [1, 1]
    centralized:
      Q: [100, 10, 100, 1, 1, 1, 50, 10]
      R: [1, 1]
reference:
  travel:
    - step: {time: 1.0, magnitude: 20.0}
plant:
  model: nonlinear
  saturation: true
  seed: 1
run:
  duration: 40
  control_rate: 1000
