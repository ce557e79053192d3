# A dense truss: eight strawberries in two clusters whose neighbours nearly touch (2 mm, about the
# contact margin of the simulator) or hang up to 1 cm apart.
name: dense_cluster
description: eight strawberries in two tight clusters (2-10 mm gaps), mast camera above the arm base
seed: 0
robot:
  base_position: [0.0, 0.0, 0.75]
plants:
  count: 2
  spacing: 0.16
fruit:
  count: 8
  clusters: 2
  gap: [0.002, 0.010]
  y_span: 0.16
  drop: [0.035, 0.09]
  x_offset: [0.003, 0.03]
  break_force: [5.0, 8.0]
leaves:
  per_plant: 5
camera:
  mount: base
  position_base: [0.0, 0.0, 0.35]
  target_base: [0.45, 0.0, 0.16]
occlusion:
  alpha: 0.0
