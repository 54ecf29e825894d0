"""REST API v1 (FastAPI). ``create_app`` builds the application; ``viewer_token`` is the 3D
page's own read-only credential (``backend.api.auth``)."""

from .app import create_app as create_app
from .auth import viewer_token as viewer_token
