"""Helpers for authenticated API tests (a module of its own: ``conftest`` names two
modules in this tree)."""

from __future__ import annotations

from typing import Any

TEST_PASSWORD = "correct horse battery staple"


def make_client(app: Any, token: str | None = None, **kwargs: Any) -> Any:
    """A TestClient, with ``Authorization: Bearer <token>`` when given a token."""
    from fastapi.testclient import TestClient

    headers = {"Authorization": f"Bearer {token}"} if token else {}
    # raise_server_exceptions=False: a 500 must show up as a 500 response, as a client sees it
    return TestClient(app, raise_server_exceptions=False, headers=headers, **kwargs)
