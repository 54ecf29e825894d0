name: aerofoil
description: A doubly curved mock aerofoil panel on a table (thesis ch. 3.5.4, CSFA target).
part:
  kind: aerofoil
  params: {span: 1.2, chord: 0.6, height: 0.12, bow: 0.04}
  pose: {xyz: [-0.6, 0.0, 0.75]}
  paint_rgb: [0.78, 0.80, 0.82]
markers:
  - {payload: "hullscan:aerofoil:M1", at: [0.25, 0.0, 0.2], size: 0.10}
  - {payload: "hullscan:aerofoil:M2", at: [0.95, 0.0, 0.2], size: 0.10}
defects:
  - {kind: delamination, at: [0.6, 0.05, 0.2], size: [0.05, 0.05], depth: 0.002, shape: disk}
obstacles:
  - {name: table, type: box, size: [1.4, 0.8, 0.74], pose: {xyz: [0.0, 0.0, 0.37]}}
stations:
  - {name: front, pose: {xyz: [0.6, -0.8, -0.05], rpy: [0.0, 0.0, 1.5708]}, look_at: [0.6, -0.1, 0.2]}
  - {name: back, pose: {xyz: [0.6, 0.8, -0.05], rpy: [0.0, 0.0, -1.5708]}, look_at: [0.6, 0.1, 0.2]}
camera: {seed: 1}
