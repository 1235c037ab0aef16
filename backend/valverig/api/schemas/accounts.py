"""Accounts: users, tokens, sign-in answers, the audit trail. Nothing here carries a
password or a stored hash; a token's value appears once, in :class:`TokenCreated` and
:class:`LoginToken`."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import ConfigDict, Field, SecretStr

from valverig.auth.passwords import MAX_LENGTH, MIN_LENGTH
from valverig.auth.roles import Role
from valverig.db.accounts import MAX_TOKEN_DAYS, USER_NAME_PATTERN

from .common import PublicModel, StrictModel, UtcDatetime

UserName = Annotated[str, Field(pattern=USER_NAME_PATTERN, examples=["jdoe"])]
Password = Annotated[SecretStr, Field(min_length=MIN_LENGTH, max_length=MAX_LENGTH)]


class _Credentials(StrictModel):
    """Bodies with a password or a user name: taken exactly as typed (a password's spaces are
    part of it, and every sign-in compares what it got; a name has no spaces to trim)."""

    model_config = ConfigDict(str_strip_whitespace=False)


class UserCreate(_Credentials):
    name: UserName
    role: Role
    password: Password


class UserUpdate(_Credentials):
    role: Role | None = None
    disabled: bool | None = Field(
        None, description="true: the user is signed out and all their API tokens are revoked "
        "for good (re-enabling brings none back)")
    password: Password | None = Field(
        None, description="a new password: the user is signed out everywhere (sessions and "
        "sign-in tokens) and their API tokens are revoked, unless keep_tokens")
    keep_tokens: bool = Field(
        False, description="with password only: keep the user's API tokens (default false: "
        "a new password revokes them). An admin changing their own password keeps the "
        "session or token of this request either way; their other ones are revoked as for "
        "anybody else. Not allowed with disabled: true, nor for a disabled user (their tokens "
        "are revoked for good)")


class UserPublic(PublicModel):
    id: int
    name: str
    role: Role
    disabled: bool
    created_at: UtcDatetime
    updated_at: UtcDatetime


class LoginToken(PublicModel):
    access_token: str
    token_type: Literal["bearer"] = "bearer"
    expires_at: UtcDatetime


class SessionSignIn(_Credentials):
    username: str = Field(min_length=1, max_length=200)
    password: SecretStr = Field(min_length=1, max_length=MAX_LENGTH)


class Me(PublicModel):
    id: int | None
    name: str
    role: Role = Field(description="the role this request acts with")
    user_role: Role = Field(description="the user's own role (a token may carry less)")
    via: Literal["token", "session"]
    token_id: int | None = None


class SessionPublic(PublicModel):
    user: Me
    expires_at: UtcDatetime
    csrf_token: str = Field(description="echo in the X-CSRF-Token header of every write "
                                        "(also in the valverig_csrf cookie)")


class TokenCreate(_Credentials):
    name: str = Field(min_length=1, max_length=200, examples=["acceptance-script"])
    role: Role | None = Field(None, description="at most the creator's role; default: theirs")
    expires_days: float = Field(90.0, gt=0, le=MAX_TOKEN_DAYS)
    user: UserName | None = Field(None, description="admins: create it for another user")


class TokenPublic(PublicModel):
    id: int
    name: str
    kind: Literal["api", "login"]
    role: Role
    user: str
    prefix: str = Field(description="the token's first characters, to tell tokens apart")
    created_at: UtcDatetime
    expires_at: UtcDatetime
    revoked_at: UtcDatetime | None
    last_used_at: UtcDatetime | None
    active: bool


class TokenCreated(TokenPublic):
    token: str = Field(description="shown once; only its hash is stored")


class AuditEntryPublic(PublicModel):
    id: int
    at: UtcDatetime
    user_id: int | None
    actor: str
    via: str
    action: str
    target_type: str
    target_id: str | None
    client_address: str | None
    details: dict[str, Any] | None
