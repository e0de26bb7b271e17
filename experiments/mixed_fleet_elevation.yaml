name: mixed_fleet_elevation
description: >
  A mixed fleet in a serial chain: a Liu & Nowotny 3-DOF helicopter leads, a Dzul vertical
  stand follows a scaled copy of its elevation (1 m of altitude per rad of elevation) and of
  its travel (as yaw), a second stand follows the first. One augmented system, designed with
  all three strategies; each vehicle type has its own weights.
fleet:
  - {id: heli, type: tandem3dof}
  - {id: stand1, type: vstand_yaw}
  - {id: stand2, type: vstand_yaw}
topology:
  edges:
    - {follower: heli, source: reference}
    - {follower: stand1, source: heli, scale: [1.0, 1.0]}
    - {follower: stand2, source: stand1}
design:
  strategies: [serial, decentralized, centralized]
  Q:
    tandem3dof: [100, 10, 100, 1, 1, 1, 50, 10]   # as liu2006_travel_step
    vstand_yaw: [50, 20, 5, 1, 20, 5]          # altitude, yaw, their rates, integrals
  R:
    tandem3dof: [1, 1]
    vstand_yaw: [1, 1]
reference:
  elevation:
    - step: {time: 1.0, magnitude: 10.0}
  travel:
    - step: {time: 10.0, magnitude: 20.0}
plant:
  model: nonlinear
  seed: 6
run:
  duration: 50  # every travel within 2 % by 33 s (23 s after the step); 30 s cut stand1 short
  control_rate: 1000
