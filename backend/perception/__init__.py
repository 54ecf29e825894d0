"""Perception: load RGB-D captures, build point clouds, locate the part, select the region."""

from .capture import Capture as Capture
from .capture import CaptureError as CaptureError
from .capture import load_capture as load_capture
from .capture import parse_capture as parse_capture
