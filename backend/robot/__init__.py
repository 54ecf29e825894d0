"""UR10e description, flange tool calibration and kinematics.

One description (:data:`UR10E`, published DH) generates the URDF (pinocchio, viser) and
the MJCF (MuJoCo); the tool comes from a calibration file; FK, Jacobians and vectorised
analytic IK work on batches of poses.
"""

from .description import JOINT_NAMES as JOINT_NAMES
from .description import JOINT_RANGES_SOURCE as JOINT_RANGES_SOURCE
from .description import LINK_NAMES as LINK_NAMES
from .description import UR10E as UR10E
from .description import Capsule as Capsule
from .description import RobotDescription as RobotDescription
from .description import collision_capsules as collision_capsules
from .errors import RobotError as RobotError
from .errors import ToolCalibrationError as ToolCalibrationError
from .errors import UnknownFrameError as UnknownFrameError
from .ik import IKResult as IKResult
from .ik import IKStatus as IKStatus
from .ik import ik_flange as ik_flange
from .ik import ik_tcp as ik_tcp
from .kinematics import RobotModel as RobotModel
from .kinematics import fk as fk
from .kinematics import link_poses as link_poses
from .mjcf import mjcf_string as mjcf_string
from .tool import ToolBox as ToolBox
from .tool import ToolCalibration as ToolCalibration
from .tool import load_tool_calibration as load_tool_calibration
from .tool import tool_boxes as tool_boxes
from .tool import tool_calibration_path as tool_calibration_path
from .urdf import urdf_string as urdf_string
from .wraps import expand_wraps as expand_wraps
from .wraps import nearest_solution as nearest_solution
from .wraps import wrap_to_pi as wrap_to_pi
