# Conformable-wedge (CW) UT probe tool (thesis Fig. 4.10), poses in the UR flange frame.
# Units: metres, radians, kilograms, newtons. Poses: xyz + URDF roll-pitch-yaw relative to
# `parent` (default flange). Flange frame: z out of the flange face.
name: cw_probe
description: >-
  OnRobot HEX-E F/T sensor on the flange, sprung CW probe on the tool axis, Intel D415 on the
  +y side looking along the probe, three Panasonic HG-C1030 lasers at 120 deg, radius 40 mm.
mass: 1.1            # rigid part of the tool [kg]
com: [0.0, 0.012, 0.075]
ft:                  # sensor measuring frame, on the tool-side face of the sensor
  xyz: [0.0, 0.0, 0.050]
tcp:                 # probe face centre at the nominal working compression (50 N)
  xyz: [0.0, 0.0, 0.230]
camera:              # optical frame; axis meets the tool axis 0.5 m in front of the camera
  xyz: [0.0, 0.085, 0.110]
  rpy: [0.16839744, 0.0, 0.0]   # atan(0.085 / 0.5)
lasers:              # beams along +z, 30 mm above the contact plane
  - {xyz: [0.0, -0.040, 0.200], rpy: [0.0, 0.0, -1.5707963267948966]}
  - {xyz: [0.034641016151377546, 0.020, 0.200], rpy: [0.0, 0.0, 0.5235987755982988]}
  - {xyz: [-0.034641016151377546, 0.020, 0.200], rpy: [0.0, 0.0, 2.6179938779914944]}
laser:
  range: 0.030
  range_tolerance: 0.005
  accuracy: 1.0e-5
probe:
  face_size: [0.025, 0.025]
  height: 0.040      # sprung wedge body incl. face
  mass: 0.30
  stiffness: 10000.0 # N/m: 50 N at 5 mm compression
  damping: 80.0      # N s/m, below critical (110) for the sprung mass
  travel: 0.010      # from rest to the hard stop
  rest_offset: 0.005 # uncompressed face stands 5 mm beyond the tcp
bodies:
  - {name: ft_sensor, pose: {xyz: [0, 0, 0.025]}, half_extents: [0.036, 0.036, 0.025], rgba: [0.3, 0.3, 0.35, 1]}
  - {name: tool_plate, parent: ft, pose: {xyz: [0, 0, 0.005]}, half_extents: [0.065, 0.065, 0.005]}
  - {name: probe_holder, pose: {xyz: [0, 0, 0.125]}, half_extents: [0.020, 0.020, 0.065]}
  - {name: camera_bracket, pose: {xyz: [0, 0.070, 0.080]}, half_extents: [0.020, 0.012, 0.020]}
  - {name: camera_body, parent: camera, pose: {xyz: [0, 0, -0.010]}, half_extents: [0.0495, 0.0115, 0.010], rgba: [0.15, 0.15, 0.15, 1]}
  - {name: laser_0_body, parent: laser_0, pose: {xyz: [0, 0, -0.023]}, half_extents: [0.0125, 0.010, 0.022], rgba: [0.1, 0.3, 0.8, 1]}
  - {name: laser_1_body, parent: laser_1, pose: {xyz: [0, 0, -0.023]}, half_extents: [0.0125, 0.010, 0.022], rgba: [0.1, 0.3, 0.8, 1]}
  - {name: laser_2_body, parent: laser_2, pose: {xyz: [0, 0, -0.023]}, half_extents: [0.0125, 0.010, 0.022], rgba: [0.1, 0.3, 0.8, 1]}
  - {name: laser_0_bracket, parent: laser_0, pose: {xyz: [0.0185, 0, -0.0815]}, half_extents: [0.006, 0.008, 0.0585]}
  - {name: laser_1_bracket, parent: laser_1, pose: {xyz: [0.0185, 0, -0.0815]}, half_extents: [0.006, 0.008, 0.0585]}
  - {name: laser_2_bracket, parent: laser_2, pose: {xyz: [0.0185, 0, -0.0815]}, half_extents: [0.006, 0.008, 0.0585]}
