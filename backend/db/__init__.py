"""Persistence: SQLAlchemy 2.0 models, engine/session factory and CRUD helpers."""

from .migrate import upgrade as upgrade
from .models import Job as Job
from .models import JobState as JobState
from .models import Part as Part
from .models.capture import Capture as Capture
from .models.scan import ScanState as ScanState
from .session import make_engine as make_engine
from .session import make_session_factory as make_session_factory
from .session import normalize_url as normalize_url
from .session import session_scope as session_scope
