"""Process settings: every ``VALVERIG_*`` environment variable, read once by one class.

Nothing else in the code reads ``os.environ``; a process builds :class:`Settings` once
(:func:`get_settings`) and hands it down (``create_app(settings)``, the CLI commands).
"""

from __future__ import annotations

import ipaddress
from functools import lru_cache
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

DEFAULT_DATABASE_URL = "sqlite:///./var/valverig.db"


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="VALVERIG_", extra="ignore", frozen=True)

    database_url: str = Field(
        DEFAULT_DATABASE_URL,
        description="SQLAlchemy URL: SQLite for one machine, postgresql+psycopg://... for a lab",
    )
    secret_key: str | None = Field(
        None, description="the deployment's secret; required for a non-loopback bind, so that "
        "a service reachable from the network is one somebody configured on purpose"
    )
    admin_password: str | None = Field(
        None, description="password of the first admin; else one is generated and printed once"
    )
    control_rate_hz: float = Field(
        500.0, ge=100.0, le=1000.0, description="torque-controller rate, offline and in the worker"
    )
    sim_pacing: Literal["realtime", "lockstep"] = Field(
        "realtime", description="pacing of the embedded simulated worker"
    )
    cors_origins: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="comma-separated origins allowed by CORS (none: off)"
    )
    dask_scheduler: str | None = Field(
        None, description="address of a dask scheduler for campaigns; unset: local executor"
    )
    spool_dir: Path | None = Field(
        None, description="where a worker spools trace chunks while the database is away "
        "(default: valverig-spool in the system's temporary directory)"
    )
    register_units_on_the_fly: bool = Field(
        True, description="a run or lot queued for a serial that no unit has registers that "
        "unit (of the job's device model; audited); false: 422, units are registered with "
        "POST /devices first"
    )
    max_body_bytes: int = Field(
        4 * 1024 * 1024, ge=1024, description="largest request body accepted (413 beyond)"
    )
    session_hours: float = Field(
        12.0, gt=0, le=24 * 30, description="lifetime of a browser session (sign in again after)"
    )
    login_token_hours: float = Field(
        12.0, gt=0, le=24 * 30, description="lifetime of a token from POST /auth/token"
    )
    max_unauthenticated_per_address: int = Field(
        256, ge=1, le=100_000, description="credentials from one client address being checked "
        "at once (requests sharing a credential share its check; a credential accepted "
        "before does not count), and sign-ins in flight (429 with Retry-After beyond)"
    )
    max_sse_per_address: int = Field(
        64, ge=1, le=100_000, description="open event streams (/runs/{id}/events, "
        "/campaigns/{id}/events) per client address (429 with Retry-After beyond)"
    )
    webhook_allowed_hosts: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="comma-separated hosts webhooks may be sent to: "
        "host names, IP addresses or networks (10.1.0.0/16); empty: no webhook is accepted "
        "(no requests into the lab network unless somebody allowed them)"
    )
    webhook_retry_first_s: float = Field(
        10.0, ge=0.1, le=3600.0, description="a failed webhook delivery is tried again after "
        "this, then after twice as long each time (at most 15 min apart)"
    )
    webhook_retry_for_s: float = Field(
        3600.0, ge=1.0, le=7 * 86400.0, description="how long a webhook delivery is retried "
        "before it is given up as failed"
    )

    @field_validator("secret_key", "admin_password", "dask_scheduler", "spool_dir",
                     mode="before")
    @classmethod
    def _empty_is_unset(cls, v: object) -> object:
        # `VALVERIG_ADMIN_PASSWORD=${UNSET_VAR}` in a compose file or a unit yields "": an
        # empty secret is no secret, and an empty path or address means "not configured"
        if isinstance(v, str) and not v.strip():
            return None
        return v

    @field_validator("cors_origins", "webhook_allowed_hosts", mode="before")
    @classmethod
    def _split_origins(cls, v: object) -> object:
        # an env var is a comma-separated list; a JSON list is for people who expect one
        if isinstance(v, str):
            v = v.strip()
            if v.startswith("["):
                import json

                return json.loads(v)
            return [o.strip() for o in v.split(",") if o.strip()]
        return v

    @field_validator("cors_origins")
    @classmethod
    def _no_wildcard(cls, v: list[str]) -> list[str]:
        if any(o == "*" or "*" in o for o in v):
            raise ValueError("a wildcard CORS origin is refused: list the origins")
        return v

    @field_validator("webhook_allowed_hosts")
    @classmethod
    def _hosts(cls, v: list[str]) -> list[str]:
        from .webhook_targets import parse_allowed

        parse_allowed(v)  # raises ValueError naming the bad entry
        return v

    @property
    def is_sqlite(self) -> bool:
        return self.database_url.startswith("sqlite")

    def sqlite_path(self) -> Path | None:
        """The database file of a SQLite URL (None for in-memory or another backend)."""
        if not self.is_sqlite:
            return None
        from sqlalchemy.engine import make_url

        db = make_url(self.database_url).database
        if not db or db == ":memory:" or db.startswith("file:"):
            return None
        return Path(db)


def is_loopback(host: str) -> bool:
    """Whether a bind address (or a request's host) is loopback only. The empty host is
    not: uvicorn binds it to every interface."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The settings of this process, read from the environment on first use."""
    return Settings()
