"""Shared foundations: settings, errors and rigid-body transforms."""

from .errors import HullscanError as HullscanError
from .settings import Settings as Settings
from .settings import get_settings as get_settings
