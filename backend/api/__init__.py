"""REST API v1 (FastAPI). ``create_app`` builds the application."""

from .app import create_app as create_app
