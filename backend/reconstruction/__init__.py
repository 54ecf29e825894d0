"""Reconstruction: C-scan/friction maps on the scanned surface and the digital twin (SPEC §5.7-5.8)."""

from .errors import ReconstructionError as ReconstructionError
from .heatmap import render_heatmap as render_heatmap
from .heatmap import write_heatmap_png as write_heatmap_png
from .hull_twin import HullTwin as HullTwin
from .hull_twin import StationTwin as StationTwin
from .hull_twin import load_twin as load_twin
from .hull_twin import merge_twins as merge_twins
from .scan_dir import ScanOutputs as ScanOutputs
from .scan_dir import write_scan_dir as write_scan_dir
from .surface_map import SurfaceFrame as SurfaceFrame
from .surface_map import fit_surface_frame as fit_surface_frame
from .twin import Twin as Twin
from .twin import ball_pivot_mesh as ball_pivot_mesh
from .twin import build_twin as build_twin
from .twin import distance_to_mesh as distance_to_mesh
from .twin import surface_points as surface_points
from .ut_maps import CScanLayer as CScanLayer
from .ut_maps import UtGateConfig as UtGateConfig
from .ut_maps import UtValues as UtValues
from .ut_maps import grid_geometry as grid_geometry
from .ut_maps import ut_cscans as ut_cscans
from .ut_maps import ut_values as ut_values
