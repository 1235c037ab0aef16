"""Shared schema pieces: strict models, UTC timestamps, list pages."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Generic, TypeVar

from pydantic import BaseModel, ConfigDict, PlainSerializer

# every timestamp leaves the service as ISO 8601 with an explicit offset (+00:00)
UtcDatetime = Annotated[
    datetime,
    PlainSerializer(lambda d: d.astimezone(UTC).isoformat(), return_type=str, when_used="json"),
]


class StrictModel(BaseModel):
    """Input: unknown fields are refused, not dropped; NaN and infinities are refused."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, str_strip_whitespace=True)


class PublicModel(BaseModel):
    model_config = ConfigDict(from_attributes=True)


T = TypeVar("T")


class Page(BaseModel, Generic[T]):
    items: list[T]
    total: int
    limit: int
    offset: int


class RetireRequest(StrictModel):
    retired: bool = True
