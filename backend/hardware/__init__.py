"""The hardware boundary: small Protocols that the simulated cell (and real drivers) implement,
and the cell a service runs on (:class:`CellProvider`, chosen by ``HULLSCAN_CELL``).

Adapters to real hardware: :class:`URRobot` / :class:`URForceTorque` (a UR10e over
ur_rtde, :func:`connect_ur`) and :class:`RealSenseCamera` (a D415 over pyrealsense2).
"""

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
from ._ur_rtde_api import RTDE_PORT as RTDE_PORT
from ._ur_rtde_api import SAFETY_MODE_NORMAL as SAFETY_MODE_NORMAL
from ._ur_rtde_api import SAFETY_MODE_PROTECTIVE_STOP as SAFETY_MODE_PROTECTIVE_STOP
from ._ur_rtde_api import SAFETY_MODE_ROBOT_EMERGENCY_STOP as SAFETY_MODE_ROBOT_EMERGENCY_STOP
from ._ur_rtde_api import UR10E_RANGES as UR10E_RANGES
from ._ur_rtde_api import HardwareError as HardwareError
from ._ur_rtde_api import RobotCommandError as RobotCommandError
from ._ur_rtde_api import RobotStopError as RobotStopError
from ._ur_rtde_api import RTDEControl as RTDEControl
from ._ur_rtde_api import RTDEReceive as RTDEReceive
from ._ur_rtde_api import URConnectionError as URConnectionError
from .cell import CaptureErrorModel as CaptureErrorModel
from .cell import CellName as CellName
from .cell import CellProvider as CellProvider
from .cell import CellUnavailableError as CellUnavailableError
from .cell import CsfaStation as CsfaStation
from .cell import ScanStation as ScanStation
from .cell import SceneGeometry as SceneGeometry
from .cell import SceneInfo as SceneInfo
from .cell import SceneMesh as SceneMesh
from .cell import TapOutcome as TapOutcome
from .cell import UnknownSceneError as UnknownSceneError
from .cell import unavailable_cell as unavailable_cell
from .realsense import Distortion as Distortion
from .realsense import PoseHistory as PoseHistory
from .realsense import RealSenseCamera as RealSenseCamera
from .realsense import RealSenseError as RealSenseError
from .realsense import RealSenseFrame as RealSenseFrame
from .realsense import camera_pose_at as camera_pose_at
from .realsense import frame_from_arrays as frame_from_arrays
from .realsense import intrinsics_from_sdk as intrinsics_from_sdk
from .ur_rtde import ServoSettings as ServoSettings
from .ur_rtde import URForceTorque as URForceTorque
from .ur_rtde import URRobot as URRobot
from .ur_rtde import connect_ur as connect_ur
from .ur_rtde import pose_from_ur as pose_from_ur
from .ur_rtde import wrench_base_to_tcp as wrench_base_to_tcp
