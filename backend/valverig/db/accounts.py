"""Accounts: users, API tokens, browser sessions, sign-in with throttling.

Users are never deleted (runs and audit rows name them): they are disabled. Tokens and
sessions are stored as the SHA-256 of their value (:mod:`valverig.auth.credentials`); the
value is handed out once. Every function takes the time ``now`` from its caller, so that
the API's injectable clock decides expiry and throttling.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import ColumnElement, case, delete, distinct, func, select, update
from sqlalchemy.orm import Session, sessionmaker

from valverig.auth import credentials, passwords, throttle
from valverig.auth.principal import Principal
from valverig.auth.roles import ROLES, at_least, lower
from valverig.errors import Issue

from . import audit
from .errors import (
    ConflictError,
    ForbiddenError,
    InvalidError,
    NotFoundError,
    ThrottledError,
    UnauthorizedError,
)
from .models import ApiToken, BrowserSession, LoginAttempt, User
from .session import transaction

USER_NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._@-]{0,63}$"
_USER_NAME = re.compile(USER_NAME_PATTERN)
FIRST_ADMIN = "admin"
MAX_TOKEN_DAYS = 3650


# --- users -------------------------------------------------------------------------------

def _check_name(name: str) -> None:
    if not _USER_NAME.match(name):
        raise InvalidError([Issue(("name",), "a user name is 1-64 letters, digits, '.', '_', "
                                  "'@' or '-', starting with a letter or digit")])


def _check_role(role: str) -> None:
    if role not in ROLES:
        raise InvalidError([Issue(("role",), f"{role!r} is not one of " + ", ".join(ROLES))])


def _check_password(password: str) -> None:
    problem = passwords.password_problem(password)
    if problem:
        raise InvalidError([Issue(("password",), problem)])


def create_user(session: Session, *, name: str, role: str, password: str,
                now: datetime) -> User:
    _check_name(name)
    _check_role(role)
    _check_password(password)
    if session.scalar(select(User.id).where(User.name == name)) is not None:
        raise ConflictError([Issue(("name",), f"the user {name!r} exists")], type="duplicate")
    user = User(name=name, role=role, password_hash=passwords.hash_password(password),
                disabled=False, created_at=now, updated_at=now)
    session.add(user)
    session.flush()
    return user


def get_user(session: Session, user_id: int) -> User:
    user = session.get(User, user_id)
    if user is None:
        raise NotFoundError([Issue(("user_id",), f"user {user_id} does not exist")],
                            where="path")
    return user


def get_user_by_name(session: Session, name: str, *, loc: str = "user") -> User:
    user = session.scalar(select(User).where(User.name == name))
    if user is None:
        raise NotFoundError([Issue((loc,), f"the user {name!r} does not exist")])
    return user


def list_users(session: Session, *, limit: int, offset: int) -> tuple[list[User], int]:
    total = session.scalar(select(func.count(User.id))) or 0
    rows = session.scalars(select(User).order_by(User.name).limit(limit).offset(offset))
    return list(rows), total


def _enabled_admins(session: Session) -> int:
    return session.scalar(select(func.count(User.id)).where(
        User.role == "admin", User.disabled.is_(False))) or 0


@dataclass(frozen=True)
class Revoked:
    """What a change of a user revoked (for the audit row)."""

    api_tokens: int = 0
    login_tokens: int = 0
    sessions: int = 0


@dataclass(frozen=True)
class UserChange:
    user: User
    revoked: Revoked | None  # None: nothing was revoked, nor meant to be


def update_user(session: Session, user_id: int, *, now: datetime, role: str | None = None,
                disabled: bool | None = None, password: str | None = None,
                keep_tokens: bool = False, acting: Principal | None = None) -> UserChange:
    """Change role, disabled flag or password. The last enabled admin stays one.

    Disabling revokes everything the user signs in with: sessions, sign-in tokens and API
    tokens, for good: re-enabling brings none back (and revokes any token still active then,
    which can only predate the disabling: no token is made for a disabled user). A new
    password signs the user out everywhere (sessions and sign-in tokens) and revokes their
    API tokens unless ``keep_tokens``: a password reset is what follows a suspected leak, and
    a script's token may have leaked with it. When ``acting`` is the user themselves, the
    credential of their own request (their session or token) is kept, so that changing
    one's password does not cut off the change itself; everything else is revoked as above.
    """
    user = get_user(session, user_id)
    if role is not None:
        _check_role(role)
    if password is not None:
        _check_password(password)
    if keep_tokens and password is None:
        raise InvalidError([Issue(("keep_tokens",), "keep_tokens is only for a new password "
                                  "(it keeps the API tokens a new password would revoke)")])
    if keep_tokens and (disabled or user.disabled):
        raise InvalidError([Issue(("keep_tokens",), "disabling a user revokes all their "
                                  "tokens for good; keep_tokens cannot keep or bring back "
                                  "a disabled user's tokens")])
    was_disabled = user.disabled
    was_admin = user.role == "admin" and not user.disabled
    stays_admin = (role or user.role) == "admin" and not (
        user.disabled if disabled is None else disabled)
    if was_admin and not stays_admin and _enabled_admins(session) <= 1:
        raise ConflictError([Issue(("role" if role is not None else "disabled",),
                                   f"{user.name!r} is the last enabled admin")],
                            type="last_admin")
    if role is not None:
        user.role = role
    if disabled is not None:
        user.disabled = disabled
    if password is not None:
        user.password_hash = passwords.hash_password(password)
    revoked = None
    # disabling, and re-enabling too: any token still active then predates the disabling
    revoke_all = disabled is True or (disabled is False and was_disabled)
    if password is not None or revoke_all:
        own = acting if acting is not None and acting.user_id == user.id and not revoke_all \
            else None
        revoked = _revoke_credentials(
            session, user.id, now, api_tokens=revoke_all or not keep_tokens,
            keep_token=own.token_id if own else None,
            keep_session=own.session_id if own else None)
    user.updated_at = now
    session.flush()
    return UserChange(user, revoked)


def _revoke_credentials(session: Session, user_id: int, now: datetime, *, api_tokens: bool,
                        keep_token: int | None, keep_session: int | None) -> Revoked:
    """Revoke the user's sessions and sign-in tokens, and with ``api_tokens`` their API
    tokens too, but for the one token and session named to keep; return the counts (of
    credentials that still worked: an expired one is left as it is)."""
    sessions = [BrowserSession.user_id == user_id, BrowserSession.revoked_at.is_(None),
                BrowserSession.expires_at > now]
    if keep_session is not None:
        sessions.append(BrowserSession.id != keep_session)
    n_sessions = session.execute(
        update(BrowserSession).where(*sessions).values(revoked_at=now)
        .execution_options(synchronize_session=False)).rowcount or 0
    counts: dict[str, int] = {}
    for kind in ("login", "api") if api_tokens else ("login",):
        tokens = [ApiToken.user_id == user_id, ApiToken.kind == kind,
                  ApiToken.revoked_at.is_(None), ApiToken.expires_at > now]
        if keep_token is not None:
            tokens.append(ApiToken.id != keep_token)
        counts[kind] = session.execute(
            update(ApiToken).where(*tokens).values(revoked_at=now)
            .execution_options(synchronize_session=False)).rowcount or 0
    return Revoked(api_tokens=counts.get("api", 0), login_tokens=counts["login"],
                   sessions=n_sessions)


def ensure_first_admin(session: Session, *, password: str | None, now: datetime
                       ) -> tuple[User, str | None] | None:
    """With no user at all, create ``admin`` with ``password`` or a generated one; return
    the user and the generated password (None when ``password`` was given), else None."""
    if session.scalar(select(func.count(User.id))):
        return None
    generated = None
    if password is None:
        generated = password = credentials.new_password()
    user = create_user(session, name=FIRST_ADMIN, role="admin", password=password, now=now)
    return user, generated


# --- API tokens ----------------------------------------------------------------------------

def create_token(session: Session, *, user: User, name: str, role: str, expires_at: datetime,
                 now: datetime, kind: str = "api", created_by: int | None = None
                 ) -> tuple[ApiToken, str]:
    """A new token for ``user``; returns the row and the token (shown once, never stored)."""
    _check_role(role)
    if not name.strip() or len(name) > 200:
        raise InvalidError([Issue(("name",), "a token's name is 1 to 200 characters, "
                                  "not blank")])
    if user.disabled:
        raise InvalidError([Issue(("user",), f"the user {user.name!r} is disabled")])
    if not at_least(user.role, role):
        raise InvalidError([Issue(("role",), f"a token of {user.name!r} can be at most "
                                  f"{user.role}")])
    if expires_at <= now:
        raise InvalidError([Issue(("expires_days",), "the expiry must be in the future")])
    raw = credentials.new_secret()
    row = ApiToken(user_id=user.id, created_by_id=created_by, name=name, kind=kind, role=role,
                   token_hash=credentials.digest(raw), prefix=credentials.shown_prefix(raw),
                   created_at=now, expires_at=expires_at)
    session.add(row)
    session.flush()
    row.user = user
    return row, raw


def mint_token(session: Session, *, creator: Principal, name: str, role: str | None,
               expires_days: float, now: datetime, user_name: str | None = None
               ) -> tuple[ApiToken, str]:
    """A token created through the API: for the creator, or (admins) for another user; its
    role at most the creator's effective role (a token cannot mint a stronger token) and
    the owner's; without a role, the lower of the two."""
    if role is not None:
        _check_role(role)
        if not at_least(creator.role, role):
            raise ForbiddenError([Issue(("role",), f"you act as {creator.role}: a token you "
                                        f"create can be at most {creator.role}")])
    if user_name is not None and user_name != creator.name:
        if not at_least(creator.role, "admin"):
            raise ForbiddenError([Issue(("user",), "only an admin creates tokens for "
                                        "another user")])
        user = get_user_by_name(session, user_name)
    else:
        assert creator.user_id is not None
        user = get_user(session, creator.user_id)
    if role is None:
        role = user.role if at_least(creator.role, user.role) else creator.role
    if user.disabled:
        raise InvalidError([Issue(("user",), f"the user {user.name!r} is disabled")])
    return create_token(session, user=user, name=name, role=role, kind="api",
                        expires_at=now + timedelta(days=expires_days), now=now,
                        created_by=creator.user_id)


def list_tokens(session: Session, *, user_id: int | None, include_inactive: bool,
                now: datetime, limit: int, offset: int) -> tuple[list[ApiToken], int]:
    conds = []
    if user_id is not None:
        conds.append(ApiToken.user_id == user_id)
    if not include_inactive:
        conds += [ApiToken.revoked_at.is_(None), ApiToken.expires_at > now]
    total = session.scalar(select(func.count(ApiToken.id)).where(*conds)) or 0
    rows = session.scalars(select(ApiToken).where(*conds)
                           .order_by(ApiToken.created_at.desc(), ApiToken.id.desc())
                           .limit(limit).offset(offset))
    return list(rows), total


def revoke_token(session: Session, token_id: int, *, now: datetime,
                 owner_id: int | None = None) -> ApiToken:
    """Revoke (idempotent). With ``owner_id``, only that user's tokens are found: another
    user's token is "not found", so that its existence does not leak."""
    row = session.get(ApiToken, token_id)
    if row is None or (owner_id is not None and row.user_id != owner_id):
        raise NotFoundError([Issue(("token_id",), f"token {token_id} does not exist")],
                            where="path")
    if row.revoked_at is None:
        row.revoked_at = now
        session.flush()
    return row


# --- authentication of a request ----------------------------------------------------------

TOUCH_EVERY = timedelta(minutes=5)


def principal_for_token(session: Session, raw: str, *, now: datetime
                        ) -> tuple[Principal, bool] | None:
    """The principal of a bearer token (None: unknown, revoked, expired, user disabled) and
    whether its ``last_used_at`` is due for an update. One statement: every request of a
    script pays for it."""
    row = session.execute(
        select(ApiToken.id, ApiToken.role.label("token_role"), ApiToken.revoked_at,
               ApiToken.expires_at, ApiToken.last_used_at, User.id.label("user_id"),
               User.name, User.role.label("user_role"), User.disabled)
        .join(User, User.id == ApiToken.user_id)
        .where(ApiToken.token_hash == credentials.digest(raw))).one_or_none()
    if row is None or row.revoked_at is not None or row.expires_at <= now or row.disabled:
        return None
    due = row.last_used_at is None or now - row.last_used_at >= TOUCH_EVERY
    p = Principal(user_id=row.user_id, name=row.name, role=lower(row.token_role, row.user_role),
                  user_role=row.user_role, via="token", token_id=row.id)  # type: ignore[arg-type]
    return p, due


def touch_token(session: Session, token_id: int, *, now: datetime) -> None:
    session.execute(update(ApiToken).where(ApiToken.id == token_id).values(last_used_at=now)
                    .execution_options(synchronize_session=False))


@dataclass(frozen=True)
class SessionCheck:
    principal: Principal
    csrf_hash: str
    expires_at: datetime


def principal_for_session(session: Session, raw: str, *, now: datetime) -> SessionCheck | None:
    row = session.execute(
        select(BrowserSession.id, BrowserSession.revoked_at, BrowserSession.expires_at,
               BrowserSession.csrf_hash, User.id.label("user_id"), User.name, User.role,
               User.disabled)
        .join(User, User.id == BrowserSession.user_id)
        .where(BrowserSession.token_hash == credentials.digest(raw))).one_or_none()
    if row is None or row.revoked_at is not None or row.expires_at <= now or row.disabled:
        return None
    p = Principal(user_id=row.user_id, name=row.name, role=row.role,  # type: ignore[arg-type]
                  user_role=row.role, via="session", session_id=row.id)  # type: ignore[arg-type]
    return SessionCheck(p, row.csrf_hash, row.expires_at)


def create_session(session: Session, *, user: User, address: str | None, now: datetime,
                   ttl: timedelta) -> tuple[BrowserSession, str, str]:
    """A browser session; returns the row, the cookie value and the CSRF token."""
    raw = credentials.new_secret(credentials.SESSION_PREFIX)
    csrf = credentials.new_secret("")
    row = BrowserSession(user_id=user.id, token_hash=credentials.digest(raw),
                         csrf_hash=credentials.digest(csrf), client_address=address,
                         created_at=now, expires_at=now + ttl, last_seen_at=now)
    session.add(row)
    session.flush()
    return row, raw, csrf


def revoke_session(session: Session, session_id: int, *, now: datetime) -> None:
    session.execute(update(BrowserSession).where(
        BrowserSession.id == session_id, BrowserSession.revoked_at.is_(None))
        .values(revoked_at=now).execution_options(synchronize_session=False))


# --- sign-in with throttling ---------------------------------------------------------------

@dataclass(frozen=True)
class _Attempt:
    id: int
    password_hash: str | None


THROTTLED_ACTION = "sign_in_throttled"


def _count(session: Session, *conds: ColumnElement[bool]) -> throttle.Count:
    n, latest = session.execute(select(func.count(LoginAttempt.id), func.max(LoginAttempt.at))
                                .where(LoginAttempt.success.is_(False), *conds)).one()
    return throttle.Count(n or 0, latest)


def _failures(session: Session, *, username: str, address: str, now: datetime
              ) -> throttle.Failures:
    """The three counts of :mod:`valverig.auth.throttle`, as aggregates: an attack that
    spreads over many addresses makes many rows, and each attempt reads only counts."""
    window_start = now - throttle.WINDOW
    here = LoginAttempt.address == address
    last_anywhere, last_here = session.execute(
        select(func.max(LoginAttempt.at), func.max(case((here, LoginAttempt.at))))
        .where(LoginAttempt.username == username, LoginAttempt.success.is_(True),
               LoginAttempt.at > window_start)).one()
    user_address = _count(session, LoginAttempt.username == username, here,
                          LoginAttempt.at > max(window_start, last_here or window_start))
    user = _count(session, LoginAttempt.username == username,
                  LoginAttempt.at > max(window_start, last_anywhere or window_start))
    n, latest, names = session.execute(
        select(func.count(LoginAttempt.id), func.max(LoginAttempt.at),
               func.count(distinct(LoginAttempt.username)))
        .where(here, LoginAttempt.success.is_(False), LoginAttempt.at > window_start)).one()
    return throttle.Failures(user_address=user_address, address=throttle.Count(n or 0, latest),
                             address_names=names or 0, user=user)


@dataclass(frozen=True)
class _Refusal:
    retry_after: str


def _refuse(session: Session, *, username: str, address: str, now: datetime,
            decision: throttle.Decision, details: Mapping[str, Any]) -> _Refusal:
    """Record a throttled attempt in the audit trail: the name tried, never the password."""
    header = throttle.retry_after_header(decision.wait_s)
    user_id = session.scalar(select(User.id).where(User.name == username))
    audit.record_anonymous(
        session, action=THROTTLED_ACTION, target_type="users", target_id=user_id,
        client_address=address, at=now,
        details={**details, "username": username, "retry_after_s": int(header),
                 "rules": list(decision.rules)})
    return _Refusal(header)


def _begin_attempt(session: Session, *, username: str, address: str, now: datetime,
                   details: Mapping[str, Any]) -> _Attempt | _Refusal:
    decision = throttle.decide(_failures(session, username=username, address=address,
                                         now=now), now)
    if decision.throttled:
        return _refuse(session, username=username, address=address, now=now,
                       decision=decision, details=details)
    # recorded as a failure before the password is checked: parallel guesses count at once
    attempt = LoginAttempt(username=username, address=address, at=now, success=False)
    session.add(attempt)
    user = session.scalar(select(User).where(User.name == username))
    session.flush()
    usable = user is not None and not user.disabled
    return _Attempt(attempt.id, user.password_hash if usable and user else None)


def sign_in(factory: sessionmaker[Session], *, username: str, password: str, address: str,
            now: datetime, audit_details: Mapping[str, Any] | None = None) -> int:
    """Check a password under the throttling rules (:mod:`valverig.auth.throttle`); return
    the user's id.

    Raises ThrottledError (429, before the password is looked at; the refusal is in the
    audit trail as ``sign_in_throttled``, with ``audit_details`` such as the request's path)
    or UnauthorizedError (unknown user, disabled user and wrong password alike). The attempt
    is committed in its own transaction, so a refused sign-in still counts; the Argon2 check
    runs outside any transaction (it takes tens of milliseconds and must not hold SQLite's
    write lock).
    """
    if "\x00" in username:  # no such name can exist (nor be stored in PostgreSQL)
        raise InvalidError([Issue(("username",), "must not contain a NUL character (U+0000)")])
    username = username[:200]
    address = (address or "unknown")[:64]
    with transaction(factory) as s:
        attempt = _begin_attempt(s, username=username, address=address, now=now,
                                 details=audit_details or {})
    if isinstance(attempt, _Refusal):  # raised after the commit: the audit row must stay
        raise ThrottledError([Issue((), "too many failed sign-ins; retry in "
                                    f"{attempt.retry_after} s")],
                             retry_after=attempt.retry_after)
    ok = passwords.verify_password(attempt.password_hash, password)
    if not ok:
        raise UnauthorizedError([Issue(("username",), "incorrect user name or password")],
                                where="body", type="invalid_credentials")
    with transaction(factory) as s:
        s.execute(update(LoginAttempt).where(LoginAttempt.id == attempt.id)
                  .values(success=True).execution_options(synchronize_session=False))
        user = s.scalar(select(User).where(User.name == username))
        assert user is not None
        if passwords.needs_rehash(user.password_hash):
            user.password_hash = passwords.hash_password(password)
        prune_login_attempts(s, now=now)
        return user.id


def prune_login_attempts(session: Session, *, now: datetime) -> int:
    """Forget attempts older than the throttling window (they decide nothing any more)."""
    res = session.execute(delete(LoginAttempt).where(
        LoginAttempt.at < now - throttle.WINDOW - timedelta(hours=1)))
    return res.rowcount or 0
