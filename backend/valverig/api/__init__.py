"""The REST service (FastAPI): ``create_app(settings)``; routes per resource under /api/v1."""
