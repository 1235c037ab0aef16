"""Persistence: SQLAlchemy models, sessions, migrations and per-domain service modules."""
