"""Shared schema pieces: strict models, UTC timestamps, list pages."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Any, Generic, TypeVar

from pydantic import BaseModel, ConfigDict, Field, PlainSerializer, SecretStr, field_validator

# every timestamp leaves the service as ISO 8601 with an explicit offset (+00:00)
UtcDatetime = Annotated[
    datetime,
    PlainSerializer(lambda d: d.astimezone(UTC).isoformat(), return_type=str, when_used="json"),
]


# ids are INTEGER columns (32 bits on PostgreSQL): a larger number (or 0, or a negative one)
# names nothing, and the database cannot even compare with it, so it is refused as invalid
MAX_ID = 2**31 - 1
# a list offset beyond any table, yet within every database's LIMIT/OFFSET range
MAX_OFFSET = 2**31 - 1
DbId = Annotated[int, Field(ge=1, le=MAX_ID)]


def _has_nul(value: object) -> bool:
    if isinstance(value, SecretStr):
        value = value.get_secret_value()
    if isinstance(value, str):
        return "\x00" in value
    if isinstance(value, list | tuple | set | frozenset):
        return any(_has_nul(v) for v in value)
    if isinstance(value, dict):
        return any(_has_nul(k) or _has_nul(v) for k, v in value.items())
    return False


class StrictModel(BaseModel):
    """Input: unknown fields are refused, not dropped; NaN and infinities are refused; so is
    a NUL character in any text (PostgreSQL cannot store one; on SQLite it would be kept).

    In a request, a JSON body is validated in pydantic's strict JSON mode, nested models
    (physics parameters, sequence steps, criteria) included: ``"7000"`` is no number, ``true``
    and ``1.0`` no id, while an integer for a float, ISO 8601 text for a date and a string for
    a choice are what JSON carries and stay accepted. The route class does that
    (``api.routing.StrictJSONRoute``), not this model's config: FastAPI validates the parsed
    body as Python objects, where ``strict=True`` would refuse ISO dates and would not reach
    nested models with configs of their own. Elsewhere (``model_validate`` in code) the
    models stay lax."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, str_strip_whitespace=True)

    @field_validator("*", mode="after")
    @classmethod
    def _no_nul(cls, value: Any) -> Any:
        if _has_nul(value):
            raise ValueError("must not contain a NUL character (U+0000)")
        return value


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
