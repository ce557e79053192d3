# Five strawberries hanging over a tabletop gutter in front of the Z1, as in the paper's simulation
# trials. Lengths in m, forces in N. Every key not given here takes its default (uncle_exec/world/scenario.py).
name: greenhouse
description: five ripe strawberries in three loose clusters over a tabletop gutter, camera on a mast above the arm base looking down at the fruit
seed: 0
robot:
  base_position: [0.0, 0.0, 0.75]
gutter:
  front_x: 0.50
  top_z: 1.00
  width: 0.20
  depth: 0.15
  length: 1.20
plants:
  count: 3
  spacing: 0.15
fruit:
  count: 5
  clusters: 3
  gap: [0.02, 0.05]
  y_span: 0.26
  drop: [0.04, 0.10]
  break_force: [6.0, 9.0]
leaves:
  per_plant: 4
camera:
  mount: base
  position_base: [0.0, 0.0, 0.35]
  target_base: [0.45, 0.0, 0.16]
  noise: false
occlusion:
  alpha: 0.0
