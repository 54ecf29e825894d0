"""Persistence: SQLAlchemy 2.0 models, engine/session factory and CRUD helpers."""
