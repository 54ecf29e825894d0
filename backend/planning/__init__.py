"""Planning: raster path, collision pre-check, configuration-space pre-planning, approach.

The whole pipeline is :func:`make_plan`; its output is ``plan.json`` (docs/plan-format.md).
"""

from .approach import Approach as Approach
from .approach import plan_approach as plan_approach
from .approach import time_parameterize as time_parameterize
from .collision import CollisionChecker as CollisionChecker
from .collision import CollisionResult as CollisionResult
from .collision import FclRobot as FclRobot
from .cspace import CSpacePlan as CSpacePlan
from .cspace import Rejection as Rejection
from .cspace import StartCandidate as StartCandidate
from .cspace import preplan as preplan
from .errors import NoPlanError as NoPlanError
from .errors import PlanInputError as PlanInputError
from .errors import PlanningError as PlanningError
from .plan import Plan as Plan
from .plan import make_plan as make_plan
from .raster import RasterPath as RasterPath
from .raster import raster_path as raster_path
