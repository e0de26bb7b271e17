"""Pallett & Ahmad's two hover regulators for ``vstand_rotor``: the paper's design data.

Pallett & Ahmad, "Real-Time Helicopter Flight Control: Modelling and Control by Linearization
and Neural Networks", Purdue TR-EE 91-35, 1991, section 4.1, on the linearisation of
``vstand_rotor`` (eq 4.1.26; states [z, z', Omega, theta_c, theta_c'], inputs [u_th, u_tc] in us).
The algorithms are generic and live in :mod:`designs.regulators`; this module holds what is
specific to the paper's helicopter:

* pole placement, section 4.1.2.1: closed-loop poles -2, -2, -20, -20, -20 (:data:`PALLETT_POLES`)
  with the throttle (``VStandRotor.throttle_input``) acting on rotor speed only: five gains fixed
  (the throttle row), the five collective gains from the five characteristic-polynomial
  equations. The paper does not print its throttle gain in the extracted text, but two
  independent recoveries give 20 us/(rad/s) (our sign, :data:`PALLETT_THROTTLE_GAINS`): with it
  the collective gain on pitch is 1606.7 us/rad against the paper's "1607.1213" (section 4.1.2.1,
  last paragraph), and the decoupled flight-test controller of section 4.1.2.3
  (:data:`PALLETT_DECOUPLED_K`) then has exactly the paper's eigenvalues. The design is
  ``pole_placement_gain(model, PALLETT_POLES, ["rotor_speed"], throttle_gains=PALLETT_THROTTLE_GAINS)``;
* LQ, section 4.1.3.1: LQR of the plant alone with Q = 500 I5 and R = 0.25 I2 (:data:`PALLETT_Q`,
  :data:`PALLETT_R`); the paper's closed-loop poles are -1.1022, -2.3708, -5.4129, -15.6686,
  -49.9868 (:data:`PALLETT_LQ_POLES`; its gain matrix, eq 4.1.56, is lost in the text extraction).

Sign convention: helilab writes ``u = u0 - K (x - x0)`` (closed loop A - B K); the paper writes
``du = K_paper dx`` (closed loop A + B K_paper, and the rig code of Appendix B adds
``K_paper (x - x_eq)`` to the trim pulse widths), so ``K = -K_paper``. K is in us per state unit.

On the rig both laws run in a digital loop: state sampled every 20 ms, u held (ZOH) and sent as
integer microseconds (the rig code truncates with ``(int)`` after clipping to 1100-2200 us
throttle and 1150-2200 us collective); the paper notes (4.1.2.2) that this rounding may leave a
small steady-state error. Height commands (sections 4.1.2.2, 4.1.3.2, and ``ctlisr.c`` of
Appendix B, where ``xeq[1]`` is the desired height) use :func:`designs.regulators.setpoint_feedforward`.
"""

from __future__ import annotations

import numpy as np

#: requested closed-loop poles of the pole-placement design, 1/s (section 4.1.2.1)
PALLETT_POLES = (-2.0, -2.0, -20.0, -20.0, -20.0)
#: the pole-placement design's throttle feedback on rotor speed, us/(rad/s), helilab sign
#: (recovered, see module docstring; the paper's K13 = -20 in its own sign)
PALLETT_THROTTLE_GAINS = (20.0,)
#: the LQ weights of section 4.1.3.1 (state, input)
PALLETT_Q = 500.0
PALLETT_R = 0.25
#: the LQ closed-loop poles stated in section 4.1.3.1, 1/s
PALLETT_LQ_POLES = (-1.1022, -2.3708, -5.4129, -15.6686, -49.9868)
#: the decoupled controller flown in section 4.1.2.3 (throttle on rotor speed, collective on
#: height and climb rate), helilab sign: gains recovered from the stated eigenvalues
#: -2.65 +/- 11.17j, -3.74, -6.84, -53.05, which these round values reproduce to the printed digits
PALLETT_DECOUPLED_K = np.array([[0.0, 0.0, 20.0, 0.0, 0.0],
                                [-1000.0, -200.0, 0.0, 0.0, 0.0]])
