"""ORM models of SPEC §7. Importing this package registers every table on ``Base.metadata``."""

from .artifact import Artifact as Artifact
from .base import Base as Base
from .base import new_id as new_id
from .capture import Capture as Capture
from .capture import CaptureSource as CaptureSource
from .cscan import CScan as CScan
from .cscan import CScanKind as CScanKind
from .inspection import InspectionSession as InspectionSession
from .inspection import Station as Station
from .job import Job as Job
from .job import JobState as JobState
from .part import Part as Part
from .part import QrMarker as QrMarker
from .plan import Plan as Plan
from .scan import Scan as Scan
from .scan import ScanState as ScanState
from .stitch import StitchResult as StitchResult
from .twin import Twin as Twin
