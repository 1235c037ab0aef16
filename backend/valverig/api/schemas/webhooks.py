"""Webhook schemas (issue 21)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, field_validator

from .common import PublicModel, StrictModel, UtcDatetime

WebhookEvent = Literal["run.finished", "run.aborted", "run.cancelled", "campaign.finished",
                       "lot.finished"]


class WebhookCreate(StrictModel):
    url: str = Field(min_length=8, max_length=2000, description="http:// or https:// URL on "
                     "a host the setting VALVERIG_WEBHOOK_ALLOWED_HOSTS allows")
    events: list[WebhookEvent] = Field(min_length=1, max_length=5)
    secret: str = Field(min_length=16, max_length=200, description="signs every delivery "
                        "(HMAC-SHA256); write-only: never shown again")
    description: str = Field("", max_length=2000)

    @field_validator("events")
    @classmethod
    def _unique(cls, v: list[str]) -> list[str]:
        if len(set(v)) != len(v):
            raise ValueError("an event is listed twice")
        return v

    @field_validator("secret")
    @classmethod
    def _printable(cls, v: str) -> str:
        if any(not c.isprintable() for c in v) or v != v.strip():
            raise ValueError("a secret is printable text without leading or trailing spaces")
        return v


class WebhookPublic(PublicModel):
    id: int
    url: str
    events: list[WebhookEvent]
    description: str
    active: bool
    created_by: str | None
    created_at: UtcDatetime


class DeliveryPublic(PublicModel):
    id: int
    webhook_id: int
    event: WebhookEvent
    subject_id: int = Field(description="the run's or campaign's id")
    status: Literal["pending", "delivered", "failed"]
    attempts: int
    next_attempt_at: UtcDatetime
    expires_at: UtcDatetime
    last_status_code: int | None
    last_error: str | None
    attempt_log: list[dict[str, Any]] = Field(description="every attempt (the last 50): "
                                              "`{at, status_code, error, duration_ms}`")
    created_at: UtcDatetime
    delivered_at: UtcDatetime | None
    payload: dict[str, Any]
