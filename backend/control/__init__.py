"""Scan execution: force-coupled, laser-corrected contact scanning (thesis Alg. 4, SPEC §5.6).

Pure-numpy control laws, one per module (:mod:`.force`, :mod:`.orientation`,
:mod:`.translation`, :mod:`.safety`, :mod:`.timing`), the loop that runs them at the
robot's control period (:class:`ContactScanner`), the recording, and the scan output
directory (:func:`write_scan_dir`). Only ``backend.hardware`` Protocols are used.
"""

from .acquisition import TriggeredProbe as TriggeredProbe
from .checkpoint import MotionFn as MotionFn
from .checkpoint import ResumeFrom as ResumeFrom
from .checkpoint import SegmentCheckpoint as SegmentCheckpoint
from .checkpoint import checkpoint_bytes as checkpoint_bytes
from .checkpoint import recorder_from_parts as recorder_from_parts
from .checkpoint import segment_standoff_m as segment_standoff_m
from .checkpoint import segment_starts as segment_starts
from .checkpoint import standoff_configuration as standoff_configuration
from .config import ScanConfig as ScanConfig
from .errors import ControlError as ControlError
from .errors import PlanFormatError as PlanFormatError
from .errors import ProtectiveStopError as ProtectiveStopError
from .force import ForceGains as ForceGains
from .force import PIState as PIState
from .force import compliant_velocity as compliant_velocity
from .force import dominant_axis as dominant_axis
from .force import normal_force_n as normal_force_n
from .force import pi_force_step as pi_force_step
from .orientation import damped_angular_velocity as damped_angular_velocity
from .orientation import laser_plane_normal_tcp as laser_plane_normal_tcp
from .orientation import minimal_rotation as minimal_rotation
from .orientation import orientation_error as orientation_error
from .orientation import surface_rotation as surface_rotation
from .plan import PlannedTransfer as PlannedTransfer
from .plan import ScanPlan as ScanPlan
from .plan import load_plan as load_plan
from .plan import plan_from_dict as plan_from_dict
from .plan import start_configuration as start_configuration
from .recorder import STAGES as STAGES
from .recorder import Recorder as Recorder
from .safety import SafetyLimits as SafetyLimits
from .safety import check_limits as check_limits
from .scanner import ContactScanner as ContactScanner
from .scanner import ScanResult as ScanResult
from .summary import scan_summary as scan_summary
from .tap_scan import MIN_SAMPLE_RATE_HZ as MIN_SAMPLE_RATE_HZ
from .tap_scan import TAP_TOOL as TAP_TOOL
from .tap_scan import TapConfig as TapConfig
from .tap_scan import TapScanner as TapScanner
from .tap_scan import TapScanResult as TapScanResult
from .tap_scan import check_tap_grid as check_tap_grid
from .tap_scan import tap_footprint_m as tap_footprint_m
from .tap_scan import tap_plan_from_dict as tap_plan_from_dict
from .timing import LoopTimer as LoopTimer
from .translation import TangentStep as TangentStep
from .translation import along_track_distance as along_track_distance
from .translation import project_tangent as project_tangent
from .translation import tangent_velocity as tangent_velocity
from .translation import waypoint_reached as waypoint_reached
