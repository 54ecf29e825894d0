"""Document models of the files hullscan reads and writes, one per format.

``plan.json`` (:class:`PlanDocument`, version 2, and :class:`WaypointPlanDocument`,
version 1), ``roi.json`` (:class:`RoiDocument`), a capture's ``camera.json``
(:class:`CameraDocument`) and ``stitch.json`` (:class:`StitchDocument`); ROS 2 ``.db3``
recordings of a RealSense camera are read and imported as captures (:func:`read_recording`,
:func:`import_recording`). Every writer and reader goes through these models; they import
no algorithm. ``python -m backend.formats`` writes their JSON Schemas into ``docs/schemas/``.
"""

from ._document import Document as Document
from ._document import first_error as first_error
from .camera import CameraDocument as CameraDocument
from .plan import PLAN_FORMAT as PLAN_FORMAT
from .plan import PLAN_VERSION as PLAN_VERSION
from .plan import WAYPOINT_PLAN_FORMAT as WAYPOINT_PLAN_FORMAT
from .plan import ApproachPathV1Doc as ApproachPathV1Doc
from .plan import PlanDocument as PlanDocument
from .plan import WaypointPlanDocument as WaypointPlanDocument
from .plan import is_plan_v2 as is_plan_v2
from .recording import DEFAULT_TOPICS as DEFAULT_TOPICS
from .recording import RecordedFrame as RecordedFrame
from .recording import RecordingError as RecordingError
from .recording import RecordingTopics as RecordingTopics
from .recording import read_recording as read_recording
from .recording_import import RobotPose as RobotPose
from .recording_import import import_recording as import_recording
from .recording_import import parse_robot_pose as parse_robot_pose
from .recording_import import write_rgbd_capture as write_rgbd_capture
from .roi import RoiDocument as RoiDocument
from .schemas import SCHEMAS as SCHEMAS
from .schemas import write_schemas as write_schemas
from .stitch import STITCH_FORMAT as STITCH_FORMAT
from .stitch import StitchDocument as StitchDocument
from .stitch import StitchLink as StitchLink
from .stitch import StitchStation as StitchStation
from .stitch import StitchUnlinked as StitchUnlinked
