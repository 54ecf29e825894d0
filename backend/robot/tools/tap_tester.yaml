# Instrumented tap tester tool (thesis ch. 6), poses in the UR flange frame.
# Same sensor head as the CW probe tool; the sprung element is the square-faced tapper tip.
name: tap_tester
description: >-
  OnRobot HEX-E F/T sensor, instrumented tapper with a 12 mm square face on the tool axis,
  Intel D415 on the +y side, three HG-C1030 lasers at 120 deg, radius 45 mm.
mass: 1.3
com: [0.0, 0.010, 0.080]
ft:
  xyz: [0.0, 0.0, 0.050]
tcp:                 # tapper face centre at the nominal hold force
  xyz: [0.0, 0.0, 0.200]
camera:
  xyz: [0.0, 0.085, 0.110]
  rpy: [0.16839744, 0.0, 0.0]
lasers:
  - {xyz: [0.0, -0.045, 0.170], rpy: [0.0, 0.0, -1.5707963267948966]}
  - {xyz: [0.03897114317029974, 0.0225, 0.170], rpy: [0.0, 0.0, 0.5235987755982988]}
  - {xyz: [-0.03897114317029974, 0.0225, 0.170], rpy: [0.0, 0.0, 2.6179938779914944]}
laser:
  range: 0.030
  range_tolerance: 0.005
  accuracy: 1.0e-5
probe:
  face_size: [0.012, 0.012]
  height: 0.050
  mass: 0.20
  stiffness: 20000.0
  damping: 80.0
  travel: 0.006
  rest_offset: 0.0025
bodies:
  - {name: ft_sensor, pose: {xyz: [0, 0, 0.025]}, half_extents: [0.036, 0.036, 0.025], rgba: [0.3, 0.3, 0.35, 1]}
  - {name: tool_plate, parent: ft, pose: {xyz: [0, 0, 0.005]}, half_extents: [0.070, 0.070, 0.005]}
  - {name: tapper_housing, pose: {xyz: [0, 0, 0.105]}, half_extents: [0.030, 0.030, 0.045], rgba: [0.7, 0.2, 0.2, 1]}
  - {name: camera_bracket, pose: {xyz: [0, 0.070, 0.080]}, half_extents: [0.020, 0.012, 0.020]}
  - {name: camera_body, parent: camera, pose: {xyz: [0, 0, -0.010]}, half_extents: [0.0495, 0.0115, 0.010], rgba: [0.15, 0.15, 0.15, 1]}
  - {name: laser_0_body, parent: laser_0, pose: {xyz: [0, 0, -0.023]}, half_extents: [0.0125, 0.010, 0.022], rgba: [0.1, 0.3, 0.8, 1]}
  - {name: laser_1_body, parent: laser_1, pose: {xyz: [0, 0, -0.023]}, half_extents: [0.0125, 0.010, 0.022], rgba: [0.1, 0.3, 0.8, 1]}
  - {name: laser_2_body, parent: laser_2, pose: {xyz: [0, 0, -0.023]}, half_extents: [0.0125, 0.010, 0.022], rgba: [0.1, 0.3, 0.8, 1]}
  - {name: laser_0_bracket, parent: laser_0, pose: {xyz: [0.0185, 0, -0.0665]}, half_extents: [0.006, 0.008, 0.0435]}
  - {name: laser_1_bracket, parent: laser_1, pose: {xyz: [0.0185, 0, -0.0665]}, half_extents: [0.006, 0.008, 0.0435]}
  - {name: laser_2_bracket, parent: laser_2, pose: {xyz: [0.0185, 0, -0.0665]}, half_extents: [0.006, 0.008, 0.0435]}
