"""NDT data stage: UT gates and C-scans, tap-test force/sound fusion (pure numpy).

UT: gate sets with calibrated amplitudes (% FSH at a gain) and depths from the material
velocity (:func:`read_ascans`), filled C-scans over the probe face (:func:`footprint_grid`),
fixed display scales (:func:`scale_for`) and thresholded indications (:func:`find_regions`).

Also the one colour map every view of an NDT layer uses (:func:`colormap`), and the Open NDE
4.3.0 export of a scan directory (:func:`export_nde`, docs/nde-export.md).
"""

from .colormap import NAN_RGB as NAN_RGB
from .colormap import colormap as colormap
from .colormap import viridis_table as viridis_table
from .cscan import CScanGrid as CScanGrid
from .cscan import cscan_grid as cscan_grid
from .errors import NdeExportError as NdeExportError
from .errors import NdtError as NdtError
from .footprint import Resolve as Resolve
from .footprint import footprint_grid as footprint_grid
from .friction import friction_coefficient as friction_coefficient
from .friction import line_statistics as line_statistics
from .friction import relative_to_line as relative_to_line
from .gates import GateResult as GateResult
from .gates import depth_from_tof as depth_from_tof
from .gates import envelope as envelope
from .gates import front_wall as front_wall
from .gates import gate as gate
from .gates import probe_offset_m as probe_offset_m
from .indications import Region as Region
from .indications import find_regions as find_regions
from .indications import threshold_mask as threshold_mask
from .materials import MATERIALS as MATERIALS
from .materials import UtMaterial as UtMaterial
from .materials import material as material
from .nde_export import NdeExport as NdeExport
from .nde_export import export_nde as export_nde
from .nde_gates import GateSettings as GateSettings
from .nde_setup import NdeProbe as NdeProbe
from .nde_setup import NdeSpecimen as NdeSpecimen
from .scales import SCALES as SCALES
from .scales import Scale as Scale
from .scales import colour_range as colour_range
from .scales import scale_for as scale_for
from .tapfusion import TapMetrics as TapMetrics
from .tapfusion import contact_time as contact_time
from .tapfusion import frequency_kernel as frequency_kernel
from .tapfusion import kernel_split as kernel_split
from .tapfusion import smooth_map as smooth_map
from .tapfusion import tap_metrics as tap_metrics
from .tapfusion import tap_spectra as tap_spectra
from .tapfusion import window_length_s as window_length_s
from .tapmaps import METRIC_SIGN as METRIC_SIGN
from .tapmaps import TapIndication as TapIndication
from .tapmaps import TapMapConfig as TapMapConfig
from .tapmaps import TapMaps as TapMaps
from .tapmaps import robust_z as robust_z
from .tapmaps import tap_maps as tap_maps
from .tapmaps import write_tap_outputs as write_tap_outputs
from .ut_gates import GATE_NAMES as GATE_NAMES
from .ut_gates import Gate as Gate
from .ut_gates import GateSet as GateSet
from .ut_gates import calibrated_gain_db as calibrated_gain_db
from .ut_gates import check_gate as check_gate
from .ut_gates import gain_to_fsh as gain_to_fsh
from .ut_readings import UtReadings as UtReadings
from .ut_readings import read_ascans as read_ascans
