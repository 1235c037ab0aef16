"""Helpers shared by the per-domain service modules."""

from __future__ import annotations

from typing import Any, Protocol, TypeVar

from pydantic import ValidationError
from sqlalchemy.orm import Session

from valverig.errors import Issue

from .errors import ConflictError
from .models import utcnow


def issues_from_validation(err: ValidationError, *prefix: str | int) -> list[Issue]:
    return [Issue((*prefix, *e["loc"]), e["msg"]) for e in err.errors(include_url=False)]


def check_revision(kind: str, current: int, if_match: int | None) -> None:
    """Optimistic locking of mutable records: ``if_match`` is the revision the edit read."""
    if if_match is not None and if_match != current:
        raise ConflictError([Issue(("If-Match",), f"{kind} revision {if_match} is stale: the "
                                   f"current revision is {current}; reload and retry")],
                            where="header", type="stale")


def dump(model: Any) -> dict[str, Any]:
    return model.model_dump(mode="json")


class _Retirable(Protocol):
    retired: bool
    updated_at: Any


R = TypeVar("R", bound=_Retirable)


def set_retired_row(session: Session, row: R, retired: bool) -> R:
    """Retire a mutable record (hidden from pickers; nothing is ever deleted) or restore it."""
    row.retired = retired
    row.updated_at = utcnow()
    session.flush()
    return row
