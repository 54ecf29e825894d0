"""The hardware boundary: small Protocols that the simulated cell (and real drivers) implement."""

from ._protocols import AScan as AScan
from ._protocols import Camera as Camera
from ._protocols import CameraIntrinsics as CameraIntrinsics
from ._protocols import ForceTorqueSensor as ForceTorqueSensor
from ._protocols import LaserArray as LaserArray
from ._protocols import LaserReading as LaserReading
from ._protocols import RGBDFrame as RGBDFrame
from ._protocols import Robot as Robot
from ._protocols import RobotState as RobotState
from ._protocols import TapRecord as TapRecord
from ._protocols import TapTester as TapTester
from ._protocols import UltrasonicProbe as UltrasonicProbe
