"""Simulated NDT sensors: pulse-echo UT A-scans of a CW probe and an instrumented tap tester.

Both read a :class:`sim.structure.LocalStructure` (what lies under the probe), so they
do not depend on the parts library's internals.
"""

from .errors import NdtSimError as NdtSimError
from .probe import SimUltrasonicProbe as SimUltrasonicProbe
from .probe import UtProbeConfig as UtProbeConfig
from .tap import TapperParams as TapperParams
from .tap import TapSignals as TapSignals
from .tap import contact_stiffness as contact_stiffness
from .tap import contact_time as contact_time
from .tap import conversion_fraction as conversion_fraction
from .tap import hertz_stiffness as hertz_stiffness
from .tap import structural_stiffness as structural_stiffness
from .tap import synthesize_taps as synthesize_taps
from .tap_tester import SimTapTester as SimTapTester
from .ultrasound import DEFECT_REFLECTION as DEFECT_REFLECTION
from .ultrasound import WATER_WEDGE as WATER_WEDGE
from .ultrasound import Couplant as Couplant
from .ultrasound import beam_sample_points as beam_sample_points
from .ultrasound import pulse_sigma_s as pulse_sigma_s
from .ultrasound import synthesize_ascans as synthesize_ascans
