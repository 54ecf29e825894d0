"""Perception: load RGB-D captures, build point clouds, locate the part, select the region."""

from .capture import Capture as Capture
from .capture import CaptureError as CaptureError
from .capture import load_capture as load_capture
from .capture import parse_capture as parse_capture
from .cloud import NormalEstimate as NormalEstimate
from .cloud import PixelCloud as PixelCloud
from .cloud import backproject as backproject
from .cloud import cloud_from_capture as cloud_from_capture
from .cloud import estimate_normals as estimate_normals
from .cloud import estimate_normals_at as estimate_normals_at
from .cloud import project_to_pixels as project_to_pixels
from .errors import LocateError as LocateError
from .errors import PerceptionError as PerceptionError
from .errors import RoiError as RoiError
from .locate import LocateResult as LocateResult
from .locate import cluster_points as cluster_points
from .locate import locate_large as locate_large
from .locate import locate_small as locate_small
from .locate import ssim_change_mask as ssim_change_mask
from .markers import DecodedMarker as DecodedMarker
from .markers import decode_markers as decode_markers
from .roi import Roi as Roi
from .roi import load_roi as load_roi
from .roi import parse_roi as parse_roi
from .roi import rectangle as rectangle
from .roi import roi_mask as roi_mask
