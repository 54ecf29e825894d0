"""Keyword-only create/get/list functions over the models (full-stack-fastapi-template style).

Every function takes the SQLAlchemy ``Session`` first and flushes, never commits: the caller
owns the transaction (:func:`backend.db.session.session_scope`). Missing rows raise
:class:`~backend.db.errors.RecordNotFoundError` (a ``NotFoundError``), clashes
:class:`~backend.db.errors.RecordConflictError` (a ``ConflictError``), malformed values
:class:`~backend.db.errors.InvalidRecordError` (an ``InvalidInputError``).
"""

from .artifacts import get_artifact as get_artifact
from .artifacts import register_artifact as register_artifact
from .captures import create_capture as create_capture
from .captures import get_capture as get_capture
from .captures import list_captures as list_captures
from .history import HISTORY_KINDS as HISTORY_KINDS
from .history import HistoryEntry as HistoryEntry
from .history import HistoryKind as HistoryKind
from .history import part_history as part_history
from .history import part_history_by_payload as part_history_by_payload
from .inspections import create_session as create_session
from .inspections import create_station as create_station
from .inspections import finish_session as finish_session
from .inspections import get_session as get_session
from .inspections import get_station as get_station
from .inspections import identify_session_part as identify_session_part
from .inspections import list_sessions as list_sessions
from .inspections import list_stations as list_stations
from .inspections import set_station_pose as set_station_pose
from .parts import add_marker as add_marker
from .parts import create_part as create_part
from .parts import delete_part as delete_part
from .parts import get_marker_by_payload as get_marker_by_payload
from .parts import get_part as get_part
from .parts import get_part_by_payload as get_part_by_payload
from .parts import list_parts as list_parts
from .parts import part_ids_by_payload as part_ids_by_payload
from .results import create_cscan as create_cscan
from .results import create_plan as create_plan
from .results import create_scan as create_scan
from .results import create_stitch_result as create_stitch_result
from .results import create_twin as create_twin
from .results import get_cscan as get_cscan
from .results import get_plan as get_plan
from .results import get_scan as get_scan
from .results import get_stitch_result as get_stitch_result
from .results import get_twin as get_twin
from .results import latest_stitch_result as latest_stitch_result
from .results import list_cscans as list_cscans
from .results import list_scans as list_scans
from .results import list_twins as list_twins
from .results import update_scan as update_scan
