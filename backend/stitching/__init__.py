"""Stitching: link the stations of a part by the codes they see (SPEC §5.10)."""

from .errors import MarkerPoseError as MarkerPoseError
from .errors import StitchingError as StitchingError
from .feature_link import FeatureLink as FeatureLink
from .feature_link import FeatureLinkError as FeatureLinkError
from .feature_link import link_by_features as link_by_features
from .feature_link import weighted_rigid_fit as weighted_rigid_fit
from .links import LINK_SIGMA as LINK_SIGMA
from .links import METHODS as METHODS
from .links import Link as Link
from .links import StationCapture as StationCapture
from .marker_pose import MarkerPose as MarkerPose
from .marker_pose import marker_corners as marker_corners
from .marker_pose import pose_plane as pose_plane
from .marker_pose import pose_pnp as pose_pnp
from .marker_pose import reprojection_rms as reprojection_rms
from .pose_graph import LEVER_M as LEVER_M
from .pose_graph import FrameGraph as FrameGraph
from .pose_graph import solve_frame_graph as solve_frame_graph
from .stitch import Stitch as Stitch
from .stitch import stitch_captures as stitch_captures
from .stitch import stitch_document as stitch_document
