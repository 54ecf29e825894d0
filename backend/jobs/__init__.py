"""The job engine: registered job kinds run by worker processes, with persisted state.

Public face: :func:`job_kind` to define a kind, :class:`JobContext` inside it, the service
functions (:func:`submit`, :func:`get_job`, :func:`list_jobs`, :func:`request_cancel`) and
:func:`make_backend` for the process that runs jobs.
"""

from .capture_io import capture_files as capture_files
from .capture_io import save_capture_files as save_capture_files
from .context import JobContext as JobContext
from .dramatiq_backend import default_queue_name as default_queue_name
from .dramatiq_backend import run_worker as run_worker
from .engine import JobBackend as JobBackend
from .engine import make_backend as make_backend
from .errors import InvalidJobParamsError as InvalidJobParamsError
from .errors import JobCancelled as JobCancelled
from .errors import JobError as JobError
from .errors import JobNotFoundError as JobNotFoundError
from .errors import JobStateConflictError as JobStateConflictError
from .errors import JobTimedOut as JobTimedOut
from .errors import UnknownJobKindError as UnknownJobKindError
from .events import Event as Event
from .events import is_final as is_final
from .events import state_event as state_event
from .registry import JobKind as JobKind
from .registry import get_kind as get_kind
from .registry import job_kind as job_kind
from .registry import registered_kinds as registered_kinds
from .service import get_job as get_job
from .service import list_jobs as list_jobs
from .service import request_cancel as request_cancel
from .service import submit as submit
