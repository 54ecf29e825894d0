"""Planning: raster path, collision pre-check, configuration-space pre-planning, approach.

The whole pipeline is :func:`make_plan`; its output is ``plan.json`` (docs/plan-format.md),
validated by its document model, :class:`backend.formats.PlanDocument`. Everything other packages use is re-exported
here; the modules behind it are one concept each.
"""

from .approach import Approach as Approach
from .approach import plan_approach as plan_approach
from .cell import CellDescription as CellDescription
from .cell import load_cell as load_cell
from .cell import parse_cell as parse_cell
from .chains import StartCandidate as StartCandidate
from .collision import CollisionChecker as CollisionChecker
from .collision import CollisionResult as CollisionResult
from .cspace import CSpacePlan as CSpacePlan
from .cspace import Rejection as Rejection
from .cspace import preplan as preplan
from .errors import NoPlanError as NoPlanError
from .errors import PlanInputError as PlanInputError
from .errors import PlanningError as PlanningError
from .estimates import ExecutionModel as ExecutionModel
from .fcl_model import FclRobot as FclRobot
from .fcl_model import fcl_mesh as fcl_mesh
from .freespace import FreeSpace as FreeSpace
from .geometry import FLANGE as FLANGE
from .geometry import Primitive as Primitive
from .geometry import SphereModel as SphereModel
from .geometry import ball_outside_ball as ball_outside_ball
from .geometry import build_sphere_model as build_sphere_model
from .geometry import frame_poses as frame_poses
from .geometry import frames_fast as frames_fast
from .geometry import segment_distance as segment_distance
from .geometry import transform_local as transform_local
from .motion import sample_trajectory as sample_trajectory
from .motion import time_parameterize as time_parameterize
from .plan import JOINT_RANGE_MARGIN_RAD as JOINT_RANGE_MARGIN_RAD
from .plan import make_plan as make_plan
from .plan import plan_checker as plan_checker
from .plan_result import Plan as Plan
from .raster import RasterPath as RasterPath
from .raster import raster_path as raster_path
