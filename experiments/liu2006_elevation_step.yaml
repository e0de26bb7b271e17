name: liu2006_elevation_step
description: >
  Three Liu & Nowotny 3-DOF helicopters in a serial chain (helicopter i tracks helicopter i-1),
  a 10 deg elevation step for the leader at t = 1 s; serial, decentralized and centralized LQ gains.
fleet:
  - {id: heli1, type: tandem3dof, params: tandem3dof-liu2006}
  - {id: heli2, type: tandem3dof, params: tandem3dof-liu2006}
  - {id: heli3, type: tandem3dof, params: tandem3dof-liu2006}
topology: serial
design:
  # Weights per helicopter on [elevation, pitch, travel, elevation_rate, pitch_rate, travel_rate,
  # int_e_elevation, int_e_travel] (SI: rad, rad/s, rad s) and on [V_f, V_b] (V). Found by
  #   fleet tune experiments/liu2006_elevation_step.yaml --out runs/tune --group serial,decentralized \
  #       --trials 1000 --scalar-r --X0 identity --dominant-rate 2 --max-input 0.8 --seed 0
  # (Optuna TPE; objective: the followers' summed L2 elevation error; constraints: dominant
  # closed-loop damping >= 0.3, 2 % settling inside the run, peak input within 80 % of +-5 V).
  # Serial and decentralized share Q and R, so J_dec <= J_ser is guaranteed and checked; the
  # centralized weights were tuned on their own, as the paper did for its final design (Table 10).
  # X0 = identity: with X0 = step (as its ridge was then, 1e-3) the decentralized optimum kept a pair of damping 0.07.
  # On the Pareto fronts of docs/fair-comparison.md (500 trials per strategy, fleet tune --pareto) these
  # weights are each strategy's least-error feasible point: followers 7.51 / 5.50 / 1.25 deg s^0.5
  # (serial / decentralized / centralized) at dominant damping 0.52 / 0.51 / 0.71 and peak |u - u_trim|
  # 3.31 / 3.02 / 3.31 V. Kept over the better-damped front points (serial trial 391: damping 0.71, +1 %
  # error; decentralized trial 480: 0.89, +6 %) because damping >= 0.5 is already well damped and
  # separate serial/decentralized weights would lose the shared Q, R that guarantee J_dec <= J_ser.
  Q: [0.00718, 209.0, 4.69, 11.9, 35.4, 0.00291, 9760.0, 5.32]
  R: [0.0105, 0.0105]
  X0: identity
  strategies:
    serial:
    decentralized:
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
  integration_step: 0.001
