name: hull_section
description: >
  3 m of the starboard side of a 17 m Wigley-form lifeboat hull toward the bow, standing on
  keel blocks and yacht supports in a dry dock. Two port holes, five QR codes, two back-drilled
  regions (thesis ch. 6), three robot stations on a 1.25 m platform along the side.
part:
  kind: wigley_hull
  params: {length: 17.0, beam: 5.5, draft: 2.0, x_start: 3.5, x_end: 6.5}
  pose: {xyz: [0.0, 0.0, 2.4]}          # T_cell_part: waterline 2.4 m, keel 0.4 m above the floor
  paint_rgb: [0.80, 0.36, 0.18]         # RNLI orange-ish antifouling
  speckle: 0.08
holes:                                  # port holes (part frame)
  - {at: [4.25, 1.9, -0.80], radius: 0.09}
  - {at: [5.75, 1.4, -0.80], radius: 0.09}
defects:
  - {kind: back_drilled, at: [5.0, 1.6, -0.80], size: [0.10, 0.10], depth: 0.002}
  - {kind: back_drilled, at: [6.0, 1.2, -0.75], size: [0.10, 0.10], depth: 0.005}
  - {kind: delamination, at: [4.0, 1.9, -0.60], size: [0.08, 0.06], depth: 0.004}
markers:
  - {payload: "hullscan:hull_section:M1", at: [4.22, 2.0, -0.50], size: 0.16}
  - {payload: "hullscan:hull_section:M2", at: [4.50, 1.9, -0.40], size: 0.16}
  - {payload: "hullscan:hull_section:M3", at: [5.22, 1.6, -0.50], size: 0.16}
  - {payload: "hullscan:hull_section:M4", at: [5.50, 1.5, -0.40], size: 0.16}
  - {payload: "hullscan:hull_section:M5", at: [6.22, 1.2, -0.50], size: 0.16}
specular:
  - {at: [6.35, 1.1, -1.0], size: [0.25, 0.25]}   # a freshly varnished repair
obstacles:                              # the dry dock's yacht supports (cell frame)
  - {name: keel_block_aft, type: box, size: [0.5, 0.3, 0.4], pose: {xyz: [3.9, 0.0, 0.2]}}
  - {name: keel_block_fwd, type: box, size: [0.5, 0.3, 0.4], pose: {xyz: [6.1, 0.0, 0.2]}}
  - {name: stand_aft, type: cylinder, radius: 0.04, height: 0.85, pose: {xyz: [3.7, 0.85, 0.425]}}
  - {name: stand_aft_pad, type: box, size: [0.25, 0.06, 0.25], pose: {xyz: [3.7, 0.84, 0.88], rpy: [0.9, 0.0, 0.0]}}
  - {name: stand_fwd, type: cylinder, radius: 0.04, height: 0.85, pose: {xyz: [6.3, 0.50, 0.425]}}
  - {name: stand_fwd_pad, type: box, size: [0.25, 0.06, 0.25], pose: {xyz: [6.3, 0.48, 0.88], rpy: [1.1, 0.0, 0.0]}}
floor: {enabled: true, z: 0.0, size: 14.0}
stations:                               # T_part_base: x of the base faces the hull
  - {name: s0, pose: {xyz: [4.227, 2.767, -1.15], rpy: [0.0, 0.0, -1.8411]}, look_at: [4.1, 2.0, -0.62], distance: 0.7}
  - {name: s1, pose: {xyz: [5.278, 2.440, -1.15], rpy: [0.0, 0.0, -1.9042]}, look_at: [5.1, 1.6, -0.62], distance: 0.7}
  - {name: s2, pose: {xyz: [6.326, 2.040, -1.15], rpy: [0.0, 0.0, -1.9647]}, look_at: [6.0, 1.25, -0.62], distance: 0.7}
camera: {seed: 0, noise_model: stereo, subpixel: 0.08}
