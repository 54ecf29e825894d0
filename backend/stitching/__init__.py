"""Stitching: link the stations of a part by the codes they see (SPEC §5.10)."""

from .errors import MarkerPoseError as MarkerPoseError
from .errors import StitchingError as StitchingError
from .marker_pose import MarkerPose as MarkerPose
from .marker_pose import marker_corners as marker_corners
from .marker_pose import pose_plane as pose_plane
from .marker_pose import pose_pnp as pose_pnp
from .marker_pose import reprojection_rms as reprojection_rms
