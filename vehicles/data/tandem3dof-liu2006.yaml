# Liu & Nowotny, "Coordinated Tracking Control of Multiple Laboratory Helicopters: Centralized and
# De-Centralized Design Approaches", Table 1. Its text drops the digit before the decimal point
# (".87", ".44", ".65", ".36", ".47", ".625"); m_w = 1.87, m_h = 1.44 and K_f = 0.625 reproduce its
# Table 2 (eqs 5-7: 0.398, 2.44, -0.526; these values give -0.524), and so does l_h = 0.178 m
# (7 in, Quanser's value), not the printed ".36".
vehicle: tandem3dof
description: 3-DOF helicopter model of Liu & Nowotny (UTIAS), Table 1
params:
  g: 9.8        # m/s^2
  m_h: 1.44     # kg, both motor/propeller units
  m_w: 1.87     # kg, counterweight
  l_a: 0.65     # m, elevation axis to body
  l_h: 0.178    # m, pitch axis to each motor
  l_w: 0.47     # m, elevation axis to counterweight
  K_f: 0.625    # N/V
  V_min: -5.0   # V, command range of the amplifier input
  V_max: 5.0    # V
