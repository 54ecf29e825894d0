"""CSFA: autonomous surface discovery with the tool's three lasers (thesis ch. 3, Alg. 2).

From one surface point the robot finds the reachable surface with nothing but its lasers:
:func:`run_csfa` over the hardware Protocols, its settings :class:`CsfaConfig`, result
:class:`CsfaResult` and output directory (docs/csfa-format.md) :func:`write_csfa_dir`.
"""

from .algorithm import ProgressFn as ProgressFn
from .algorithm import refine as refine
from .algorithm import run_csfa as run_csfa
from .config import CsfaConfig as CsfaConfig
from .config import CsfaResult as CsfaResult
from .config import StopReason as StopReason
from .config import laser_radius as laser_radius
from .config import validate as validate
from .errors import CsfaError as CsfaError
from .errors import CsfaInputError as CsfaInputError
from .geometry import LocalFit as LocalFit
from .geometry import VoxelSet as VoxelSet
from .geometry import fit_local as fit_local
from .geometry import normal_from_three as normal_from_three
from .geometry import predict_neighbour as predict_neighbour
from .geometry import tangent_frame as tangent_frame
from .geometry import voxel_width as voxel_width
from .motion import ConfigFilter as ConfigFilter
from .motion import choose_configurations as choose_configurations
from .motion import tool_pose as tool_pose
from .output import summary_of as summary_of
from .output import write_csfa_dir as write_csfa_dir
