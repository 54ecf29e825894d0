"""Inspection reports: one self-contained, printable HTML page per scan or session (docs/report.md)."""

from .errors import ReportError as ReportError
from .html import REPORT_CSP as REPORT_CSP
from .scan_report import ReportMeta as ReportMeta
from .scan_report import scan_report as scan_report
from .session_report import StationScan as StationScan
from .session_report import session_report as session_report
from .twin_view import render_twin as render_twin
