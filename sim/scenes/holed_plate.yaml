name: holed_plate
description: A flat GFRP plate with three port holes on a table (ROI with holes, Fig. 4.6).
part:
  kind: holed_plate
  params: {width: 1.0, depth: 0.7, thickness: 0.006}
  pose: {xyz: [0.0, 0.0, 0.75]}
  paint_rgb: [0.88, 0.88, 0.84]
holes:
  - {at: [-0.25, 0.05, 0.0], radius: 0.08}
  - {at: [0.05, 0.05, 0.0], radius: 0.10}
  - {at: [0.32, 0.05, 0.0], radius: 0.06}
markers:
  - {payload: "hullscan:holed_plate:M1", at: [-0.30, -0.22, 0.0], size: 0.11}
  - {payload: "hullscan:holed_plate:M2", at: [0.30, -0.22, 0.0], size: 0.11}
obstacles:
  - {name: table, type: box, size: [1.1, 0.8, 0.74], pose: {xyz: [0.0, 0.0, 0.37]}}
stations:
  - {name: front, pose: {xyz: [0.0, -0.85, -0.05], rpy: [0.0, 0.0, 1.5708]}, look_at: [0.0, -0.05, 0.0], distance: 0.7}
camera: {seed: 2}
