name: liu2006_heavy_rigs
description: >
  The paper's hardware observation: the real rigs hovered at about 2 V where the model needs
  0.69 V, i.e. they were heavier than modelled. The gains are designed on the nominal Table 1
  model (design_params) while the truth plants carry heavier bodies (m_h 1.6 to 1.7 kg, hover
  about 2 V), a 20 ms motor lag and a 10 ms measurement delay; the integrators absorb the trim
  mismatch, but not the dynamic one. None of the three nominal gains is stable on these rigs: a
  pitch oscillation at about 0.66 Hz (4.1-4.2 rad/s) grows slowly, by e every 15-25 s (the truth
  plant linearised with the motor lag and a first-order Pade delay puts that pair at Re s =
  +0.056 serial, +0.065 decentralized, +0.040 centralized, 1/s; without lag and delay it is
  marginal, Re s -0.005 / +0.001 / -0.018). The 90 s run shows it: heli3's pitch swings by 0.5 /
  1.2 / 10 deg peak to peak at the end, centralized heli3's travel leaves its 2 % band again after
  about 80 s (settling_time null); serial and decentralized still report a 2 % settling time only
  because the growing swing has not yet reached the travel band. The design model's closed loops
  are well damped (0.67 / 0.49 / 0.65): the damping is lost in the mismatch. The robust design of
  liu2006_heavy_rigs_robust.yaml on the same rigs settles.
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
