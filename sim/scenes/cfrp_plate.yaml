name: cfrp_plate
description: >
  The flat 7 mm CFRP plate of thesis ch. 5 with five bonded support struts underneath, two
  delaminations and three QR codes, lying on two trestles.
part:
  kind: cfrp_plate
  params: {width: 1.2, depth: 0.8, thickness: 0.007, n_struts: 5}
  pose: {xyz: [0.0, 0.0, 0.8]}
  paint_rgb: [0.22, 0.22, 0.24]
  speckle: 0.12
defects:
  - {kind: delamination, at: [-0.25, 0.1, 0.0], size: [0.06, 0.06], depth: 0.0025, shape: disk}
  - {kind: delamination, at: [0.26, -0.05, 0.0], size: [0.08, 0.05], depth: 0.0045}
markers:
  - {payload: "hullscan:cfrp_plate:M1", at: [-0.42, -0.25, 0.0], size: 0.12}
  - {payload: "hullscan:cfrp_plate:M2", at: [0.0, 0.25, 0.0], size: 0.12}
  - {payload: "hullscan:cfrp_plate:M3", at: [0.42, -0.25, 0.0], size: 0.12}
specular:
  - {at: [0.1, -0.2, 0.0], size: [0.2, 0.15]}
obstacles:
  - {name: trestle_left, type: box, size: [0.08, 0.9, 0.727], pose: {xyz: [-0.45, 0.0, 0.3635]}}
  - {name: trestle_right, type: box, size: [0.08, 0.9, 0.727], pose: {xyz: [0.45, 0.0, 0.3635]}}
stations:
  - {name: left, pose: {xyz: [-0.3, -0.85, -0.1], rpy: [0.0, 0.0, 1.5708]}, look_at: [-0.3, -0.1, 0.0], distance: 0.65}
  - {name: right, pose: {xyz: [0.3, -0.85, -0.1], rpy: [0.0, 0.0, 1.5708]}, look_at: [0.3, -0.1, 0.0], distance: 0.65}
camera: {seed: 5}
