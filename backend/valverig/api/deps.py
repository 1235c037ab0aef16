"""Dependencies: the request's database session (one transaction, with the write's audit
row) and the settings."""

from __future__ import annotations

import re
from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Header, Path, Query, Request
from sqlalchemy.orm import Session

from valverig.api.schemas.common import MAX_ID, MAX_OFFSET
from valverig.config import Settings
from valverig.db import accounts
from valverig.db.errors import InvalidError
from valverig.db.session import begin_write
from valverig.errors import Issue

from .audit_trail import write_pending

READ_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


SESSION_KEY = "valverig.session"


class _RequestSession:
    __slots__ = ("adopted", "session")

    def __init__(self, session: Session) -> None:
        self.session = session
        self.adopted = False


def request_session(request: Request) -> Session:
    """The request's one session, opened on first use: a write's transaction takes the write
    lock up front (``begin_write``). The credential check has a session of its own (on the
    credential pool, api.security); this one is opened only for an admitted request."""
    holder: _RequestSession | None = request.scope.get(SESSION_KEY)
    if holder is None:
        session: Session = request.app.state.sessionmaker()
        if request.method not in READ_METHODS:
            begin_write(session)
        holder = _RequestSession(session)
        request.scope[SESSION_KEY] = holder
    return holder.session


def unadopted_session(request: Request) -> Session | None:
    """The request's session if it was opened but :func:`get_session` never took it over (the
    request failed before its dependencies ran); it is the caller's to close."""
    holder: _RequestSession | None = request.scope.get(SESSION_KEY)
    if holder is None or holder.adopted:
        return None
    holder.adopted = True
    return holder.session


def get_session(request: Request) -> Iterator[Session]:
    """One transaction per request: committed before the response is sent (the dependency
    has function scope), rolled back on any error, so a request never writes partially."""
    session = request_session(request)
    request.scope[SESSION_KEY].adopted = True
    try:
        yield session
        touch = getattr(request.state, "touch_token", None)
        if touch is not None:  # the token's first use in a while (api.security._lookup)
            accounts.touch_token(session, touch[0], now=touch[1])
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


class AnyRevision(int):
    """The revisions an ``If-Match`` list names: an int (the first) that equals any of them,
    so the service layer's ``if_match != current`` means "matches none of the tags"."""

    tags: tuple[int, ...]

    def __new__(cls, tags: tuple[int, ...]) -> AnyRevision:
        obj = super().__new__(cls, tags[0])
        obj.tags = tags
        return obj

    def __eq__(self, other: object) -> bool:
        return isinstance(other, int) and int(other) in self.tags

    def __ne__(self, other: object) -> bool:
        return not self.__eq__(other)

    def __hash__(self) -> int:
        return hash(self.tags)

    def __str__(self) -> str:
        return " or ".join(str(t) for t in self.tags)

    __repr__ = __str__

    def __format__(self, spec: str) -> str:
        return format(str(self), spec)


# one entity tag: "3", W/"3" (a weak tag names the same revision here: a revision's
# representation never changes), or a bare 3 / "v3" as older clients sent it
_ETAG = re.compile(r'^(?:W/)?(?:"v?(\d{1,10})"|v?(\d{1,10}))$')


def parse_if_match(value: str | None) -> int | None:
    """The revision(s) ``If-Match`` names: None (absent or ``*``), an int, or an
    :class:`AnyRevision` for a list (``"2", "3"``: matches if any tag matches)."""
    if value is None or value.strip() == "*":
        return None
    tags: list[int] = []
    for part in value.split(","):
        part = part.strip()
        if not part:  # a list may have empty elements (RFC 9110 sec. 5.6.1)
            continue
        m = _ETAG.match(part)
        if m is None:
            raise InvalidError([Issue(("If-Match",), f"{value!r} is not an entity tag of this "
                                      'service or a list of them (e.g. "3" or "2", "3"); '
                                      f"{part!r} is not one")], where="header")
        tags.append(int(m.group(1) or m.group(2)))
    if not tags:
        raise InvalidError([Issue(("If-Match",), f"{value!r} names no entity tag (e.g. \"3\")")],
                           where="header")
    unique = tuple(dict.fromkeys(tags))
    return unique[0] if len(unique) == 1 else AnyRevision(unique)


def if_match_version(
    if_match: Annotated[str | None, Header(alias="If-Match", description=(
        'the version/revision read: "3", or a list ("2", "3") that matches if any does; '
        "* or absent: no precondition"))] = None,
) -> int | None:
    return parse_if_match(if_match)


SessionDep = Annotated[Session, Depends(get_session, scope="function")]
SettingsDep = Annotated[Settings, Depends(get_settings)]
IfMatchDep = Annotated[int | None, Depends(if_match_version)]
# a resource id in a path: 1 .. 2**31 - 1 (documented in the schema; 422 beyond)
IdPath = Annotated[int, Path(ge=1, le=MAX_ID)]
OffsetQuery = Annotated[int, Query(ge=0, le=MAX_OFFSET)]


def etag(version: int) -> str:
    return f'"{version}"'
