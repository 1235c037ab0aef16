"""Dependencies: the request's database session (one transaction, with the write's audit
row) and the settings."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Header, Path, Query, Request
from sqlalchemy.orm import Session

from valverig.api.schemas.common import MAX_ID, MAX_OFFSET
from valverig.config import Settings
from valverig.db.errors import InvalidError
from valverig.db.session import begin_write
from valverig.physics.errors import Issue

from .audit_trail import write_pending

READ_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


def get_session(request: Request) -> Iterator[Session]:
    """One transaction per request: committed before the response is sent (the dependency
    has function scope), rolled back on any error, so a request never writes partially."""
    session: Session = request.app.state.sessionmaker()
    try:
        if request.method not in READ_METHODS:
            begin_write(session)
        yield session
        # the write's audit row (see api.audit_trail) commits with the write itself
        write_pending(request, session)
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def if_match_version(
    if_match: Annotated[str | None, Header(alias="If-Match",
                                           description="the version/revision read")] = None,
) -> int | None:
    """``If-Match: "3"`` (or ``W/"3"``, ``3``); ``*`` or absent: no precondition."""
    if if_match is None or if_match.strip() == "*":
        return None
    raw = if_match.strip()
    if raw.startswith("W/"):
        raw = raw[2:]
    raw = raw.strip('"')
    if raw.startswith("v"):
        raw = raw[1:]
    try:
        return int(raw)
    except ValueError:
        raise InvalidError([Issue(("If-Match",), f"{if_match!r} is not an entity tag of this "
                                  'service (e.g. "3")')], where="header") from None


SessionDep = Annotated[Session, Depends(get_session, scope="function")]
SettingsDep = Annotated[Settings, Depends(get_settings)]
IfMatchDep = Annotated[int | None, Depends(if_match_version)]
# a resource id in a path: 1 .. 2**31 - 1 (documented in the schema; 422 beyond)
IdPath = Annotated[int, Path(ge=1, le=MAX_ID)]
OffsetQuery = Annotated[int, Query(ge=0, le=MAX_OFFSET)]


def etag(version: int) -> str:
    return f'"{version}"'
