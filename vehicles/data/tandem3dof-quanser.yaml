# Quanser 3-DOF Helicopter manual values (K_f = 0.1188 N/V refers to the manual's amplifier set-up).
# Note: the set m_h = 1.308 kg, m_w = 1.924 kg quoted in some lab handouts has m_w l_w > m_h l_a,
# so the body would rise with zero thrust; helilab refuses it. Here m_h is two 0.713 kg
# motor/propeller assemblies and m_w the manual's 1.87 kg counterweight.
vehicle: tandem3dof
description: Quanser 3-DOF Helicopter, manual values
params:
  g: 9.81
  m_h: 1.426
  m_w: 1.87
  l_a: 0.660
  l_h: 0.178
  l_w: 0.470
  K_f: 0.1188
  # V at the motors. Quanser's own set-up for this rig (setup_lab_heli_3d.m: VoltPAQ amplifier at gain
  # K_AMP = 3, its maximum output VMAX_AMP = 24 V, a Q4/Q8 DAC of VMAX_DAC = 10 V) limits the motors to the
  # amplifier's +-24 V, which the DAC reaches at +-8 V (the rig configuration: amplifier_gain: 3,
  # dac_limits: [-8, 8]). Hover needs about 3.9 V per motor with these values. The rig's commanded-input
  # envelope defaults to these limits (vehicles/tandem3dof.py safety_defaults) and the limits chain
  # (fleet/limits.py) refuses a rig whose DAC range times amplifier gain cannot deliver them.
  V_min: -24.0
  V_max: 24.0
