# Grid: elevation step size against the followers' motor constant (fleet sweep ... --over this file).
mode: grid
parameters:
  step:
    target: reference.elevation[0].step.magnitude   # deg
    values: [5.0, 10.0, 15.0]
  K_f:
    target: params.K_f
    vehicles: [heli2, heli3]
    low: 0.9
    high: 1.1
    steps: 3
    relative: true
