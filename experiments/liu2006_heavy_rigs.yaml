name: liu2006_heavy_rigs
description: >
  The paper's hardware observation: the real rigs hovered at about 2 V where the model needs
  0.69 V, i.e. they were heavier than modelled. The gains are designed on the nominal Table 1
  model (design_params) while the truth plants carry heavier bodies (m_h 1.6 to 1.7 kg, hover
  about 2 V), a 20 ms motor lag and a 10 ms measurement delay; the integrators absorb the trim
  mismatch, but not the dynamic one. None of the three nominal gains is stable on these rigs: a
  pitch oscillation at about 0.66 Hz (4.1-4.2 rad/s) grows slowly, at about +0.06 / +0.07 / +0.05
  1/s (serial / decentralized / centralized, from heli3's pitch swing in the log: 0.12 / 0.27 / 6.5
  deg peak to peak at 60-70 s, 0.39 / 1.14 / 17.3 deg at 80-90 s). Centralized heli3's travel
  leaves its 2 % band again (settling_time null); serial and decentralized still report a 2 %
  settling time only because the growing swing has not yet reached the travel band. The design
  model's closed loops are well damped (dominant damping 0.70 / 0.55 / 0.70): the damping is lost in
  the mismatch. The robust design of liu2006_heavy_rigs_robust.yaml on the same rigs settles.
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
  duration: 90  # s: the robust counterpart settles by 50 s; the nominal gains' growing swing shows
  control_rate: 1000
