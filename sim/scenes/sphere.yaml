name: sphere
description: A 150 mm radius GFRP sphere on a pedestal (the calibration artefact shape).
part:
  kind: sphere
  params: {radius: 0.15, pedestal_height: 0.6}
  pose: {xyz: [0.0, 0.0, 0.745]}
  paint_rgb: [0.90, 0.90, 0.90]
markers:
  - {payload: "hullscan:sphere:M1", at: [0.0, -0.15, 0.03], size: 0.07}
stations:
  - {name: front, pose: {xyz: [0.0, -0.75, -0.5], rpy: [0.0, 0.0, 1.5708]}, look_at: [0.0, -0.1, 0.1], distance: 0.5}
camera: {seed: 4}
