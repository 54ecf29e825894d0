# cell.yaml: what a station knows about its surroundings besides the capture
# (schema: docs/collision.md, model: backend.planning.cell.CellDescription).
# Every coordinate is in the robot base frame (z up), metres and radians.
# Use: hullscan plan --capture DIR --roi ROI.json --out PLAN.json --cell examples/cell.yaml
version: 1
frame: base
mount_z_m: 0.0            # the robot stands on a pedestal whose top is the base plane
floor_z_m: -0.60          # the workshop floor; below it is solid (null: detect it)
unseen: free              # out-of-view space is the guarded work zone (or: occupied)
below_mount: seen_only    # below the pedestal top only what the camera saw is free
continuation_m: 0.3       # seen surfaces continue 0.3 m past the image's edge
continuation_shell_m: null  # the continued surface is solid behind (or a thickness [m])
robot_zone_free: true     # base and shoulder sweep about joint 1 are the robot's own
robot_zone_radius_m: 0.4  # no continuation into this cylinder about the base axis [m]
free_zones:
  - type: box             # the fenced aisle the arm swings through between stations
    center: [-0.2, 0.9, 0.6]
    size: [0.8, 0.6, 1.0]
    rpy: [0.0, 0.0, 0.0]
  - type: cylinder        # the space above the pedestal
    center: [0.0, 0.0, 0.9]
    radius: 0.35
    height: 1.0
fixtures:
  - type: platform        # the pedestal itself
    top_z: 0.0
    bottom_z: -0.60
    center_xy: [0.0, 0.0]
    size_xy: [0.5, 0.5]
    yaw: 0.0
  - type: table           # the part's support table
    top_z: -0.10
    center_xy: [1.3, 0.0]
    size_xy: [1.2, 2.0]
    thickness: 0.05
    yaw: 0.0
  - type: box             # the controller cabinet behind the robot
    center: [-0.8, -0.6, -0.1]
    size: [0.6, 0.5, 1.0]
    rpy: [0.0, 0.0, 0.3]
  - type: cylinder        # a building column
    center: [0.9, -1.4, 0.9]
    radius: 0.15
    height: 3.0
    rpy: [0.0, 0.0, 0.0]
