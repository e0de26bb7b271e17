name: liu2006_heavy_rigs_robust
description: >
  The heavy rigs of liu2006_heavy_rigs.yaml flown with gains designed on a set of models instead of
  the nominal Table 1 model alone (issue 15, part 4): design.models spans m_h = 1.44 kg (book) to
  1.75 kg (hover 0.69 to 1.8 V per motor), and every strategy is its multi-model counterpart
  minimising the average LQ cost over the set (designs/robust.py). Same rigs, motor lag, delay and
  seed as liu2006_heavy_rigs.yaml; docs/identification.md has the comparison. Where the
  nominal gains let a pitch oscillation grow on these rigs, every robust strategy is stable on them
  (no pitch swing left at the end) and settles: the last travel 2 % settling 30 / 39 / 31 s after the
  step at 10 s, inside the 90 s run; dominant damping on the nominal design model 0.41 / 0.34 / 0.42.
fleet:
  - {id: heli1, type: tandem3dof, design_params: tandem3dof-liu2006, params: {set: tandem3dof-liu2006, m_h: 1.60}}
  - {id: heli2, type: tandem3dof, design_params: tandem3dof-liu2006, params: {set: tandem3dof-liu2006, m_h: 1.65}}
  - {id: heli3, type: tandem3dof, design_params: tandem3dof-liu2006, params: {set: tandem3dof-liu2006, m_h: 1.70}}
topology: serial
design:
  strategies: [serial, decentralized, centralized]
  Q: [100, 10, 100, 1, 1, 60, 50, 10]  # travel-rate weight 60: dominant damping >= 0.3 on the design model
  R: [1, 1]
  X0: identity
  models:
    objective: average
    sets: [{m_h: 1.55}, {m_h: 1.65}, {m_h: 1.75}]   # with the nominal (1.44): four fleet models
reference:
  elevation:
    - step: {time: 1.0, magnitude: 10.0}
  travel:
    - step: {time: 10.0, magnitude: 20.0}
plant:
  model: nonlinear
  motor_lag: 0.02
  delay: 0.01
  seed: 3
run:
  duration: 90  # s, as liu2006_heavy_rigs.yaml
  control_rate: 1000
