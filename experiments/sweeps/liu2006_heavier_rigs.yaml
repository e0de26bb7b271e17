# Monte Carlo robustness of the elevation-step gains: the followers' rigs are heavier and their
# motors weaker than the design model says (fleet sweep experiments/liu2006_elevation_step.yaml
# --over experiments/sweeps/liu2006_heavier_rigs.yaml --out runs/heavier).
mode: random
samples: 40
seed: 0
parameters:
  m_h:                      # factor on the truth m_h of heli2 and heli3 (design model unchanged)
    target: params.m_h
    vehicles: [heli2, heli3]
    distribution: uniform
    low: 1.0
    high: 1.15
    relative: true
  K_f:                      # factor on the motor constant of every vehicle
    target: params.K_f
    distribution: normal
    mean: 1.0
    std: 0.05
    relative: true
  delay:                    # s, measurement transport delay (fleet-wide)
    target: plant.delay
    values: [0.0, 0.005, 0.01]
