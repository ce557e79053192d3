# The scenes of the fruit-aware planning comparison (`uncle-exec compare fruit-aware`): six strawberries in
# two trusses whose neighbour gaps are drawn uniformly from 4 mm (nearly touching) to 35 mm (a finger fits
# easily), so every scene mixes tight and loose neighbours. Not tuned for either planner.
name: clustered
description: six strawberries in two trusses, neighbour gaps uniform in 4-35 mm, mast camera above the arm base
seed: 0
robot:
  base_position: [0.0, 0.0, 0.75]
plants:
  count: 2
  spacing: 0.16
fruit:
  count: 6
  clusters: 2
  gap: [0.004, 0.035]
  y_span: 0.22
  drop: [0.035, 0.10]
  x_offset: [0.003, 0.03]
  break_force: [5.0, 9.0]
leaves:
  per_plant: 4
camera:
  mount: base
  position_base: [0.0, 0.0, 0.35]
  target_base: [0.45, 0.0, 0.16]
occlusion:
  alpha: 0.0
