name: bowl
description: A spherical GFRP bowl (concave, R = 0.35 m, rim radius 0.25 m) on a table.
part:
  kind: bowl
  params: {rim_radius: 0.25, curvature_radius: 0.35}
  pose: {xyz: [0.0, 0.0, 0.75]}
  paint_rgb: [0.70, 0.78, 0.86]
markers:
  - {payload: "hullscan:bowl:M1", at: [0.0, -0.12, 0.0], size: 0.08}
specular:
  - {at: [0.08, 0.08, 0.0], size: [0.12, 0.12], shape: disk}
obstacles:
  - {name: table, type: box, size: [0.7, 0.7, 0.74], pose: {xyz: [0.0, 0.0, 0.37]}}
stations:
  - {name: front, pose: {xyz: [0.0, -0.75, -0.05], rpy: [0.0, 0.0, 1.5708]}, look_at: [0.0, -0.05, 0.0], distance: 0.55}
camera: {seed: 3}
