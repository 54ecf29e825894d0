"""MuJoCo physics of the cell: the station model, the simulated robot and F/T sensor.

``build_physics(scene, station)`` composes ``backend.robot``'s MJCF with the part (a height
field over the scanned region, faithful to the non-convex surface) and the obstacles in
the station's base frame; :class:`SimRobot` and :class:`SimForceTorqueSensor` implement the
``backend.hardware`` Protocols on it at the 500 Hz control period.
"""

from .contact import ContactState as ContactState
from .errors import PhysicsError as PhysicsError
from .ft import SimForceTorqueSensor as SimForceTorqueSensor
from .physics_cell import PhysicsCell as PhysicsCell
from .physics_cell import build_physics as build_physics
from .robot import LimitFlags as LimitFlags
from .robot import SimRobot as SimRobot
from .robot import dls_joint_velocities as dls_joint_velocities
from .station_model import ContactParams as ContactParams
from .station_model import compose_spec as compose_spec
from .surface import ContactPatch as ContactPatch
from .surface import HeightField as HeightField
from .surface import auto_patch as auto_patch
from .surface import heightfield_from_mesh as heightfield_from_mesh
from .surface import surface_distance as surface_distance
