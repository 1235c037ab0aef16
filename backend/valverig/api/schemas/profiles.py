"""Torque profile schemas (DESIGN.md sec. 3: angles from 0, run 60-100 deg, <= 10,000 points)."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from .common import PublicModel, StrictModel, UtcDatetime

Number = Annotated[float, Field(allow_inf_nan=False)]


class CurveIn(StrictModel):
    angle_deg: list[Number] = Field(description="opening angles, strictly increasing from 0")
    torque_nm: list[Number] = Field(
        description="torque magnitudes (>= 0, at most 1e7 N·m) at those angles")


class ProfileBase(StrictModel):
    description: str = Field("", max_length=2000)
    valve_type: str = Field("ball", min_length=1, max_length=64)
    opening: CurveIn
    closing: CurveIn


class ProfileCreate(ProfileBase):
    name: str = Field(min_length=1, max_length=200)


class ProfileUpdate(ProfileBase):
    """A new version: the name stays that of the profile (it may be given, unchanged)."""

    name: str | None = Field(None, min_length=1, max_length=200)


class CurveOut(PublicModel):
    angle_deg: list[float]
    torque_nm: list[float]


class SixPoints(PublicModel):
    BTO: float
    RTO: float
    ETO: float
    BTC: float
    RTC: float
    ETC: float


class ProfileSummary(PublicModel):
    id: int
    name: str
    version: int
    latest: bool = Field(description="whether this is the newest version of the name")
    description: str
    valve_type: str
    source: str = Field(description="json, csv or builtin")
    run_deg: float
    max_torque_nm: float
    six_points_nm: SixPoints = Field(description="BTO, RTO, ETO, BTC, RTC, ETC [N·m]")
    n_points_opening: int
    n_points_closing: int
    retired: bool
    created_at: UtcDatetime


class ProfilePublic(ProfileSummary):
    opening: CurveOut
    closing: CurveOut
