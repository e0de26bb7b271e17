name: liu2006_travel_step
description: >
  Three Liu & Nowotny 3-DOF helicopters in a serial chain, a 20 deg travel step for the leader
  at t = 1 s (the paper's travel scenario); serial, decentralized and centralized LQ gains.
fleet:
  - {id: heli1, type: tandem3dof, params: tandem3dof-liu2006}
  - {id: heli2, type: tandem3dof, params: tandem3dof-liu2006}
  - {id: heli3, type: tandem3dof, params: tandem3dof-liu2006}
topology: serial
design:
  # One hand-picked Q for all three strategies on purpose: the paper's initial design step (Table 9),
  # so the three strategies differ only in their gain structure. It is far from the Pareto fronts of
  # docs/fair-comparison.md (tuning takes 31 / 48 / 74 % off the followers' error): the tuned protocol
  # is experiments/liu2006_protocol_travel.yaml; front points are in its front.csv.
  strategies: [serial, decentralized, centralized]
  Q: [100, 10, 100, 1, 1, 1, 50, 10]
  R: [1, 1]
  X0: identity
reference:
  travel:
    - step: {time: 1.0, magnitude: 20.0}
plant:
  model: nonlinear
  seed: 1
run:
  duration: 60  # every vehicle within 2 % by 38.4 s (decentralized heli3: 37.4 s after the step); 30 s cut the chain short
  control_rate: 1000
