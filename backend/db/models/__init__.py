"""ORM models of SPEC §7. Importing this package registers every table on ``Base.metadata``."""

from .base import Base as Base
from .job import Job as Job
from .job import JobState as JobState
