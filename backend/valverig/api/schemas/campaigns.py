"""Campaign schemas: CampaignCreate (input), CampaignPublic (list), CampaignDetail (one, with
its results per row and strategy, physics.md sec. 8.6)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import Discriminator, Field, Tag, field_validator

from valverig.physics.campaign import PerturbationRow
from valverig.physics.sequence import Step

from .common import DbId, PublicModel, StrictModel, UtcDatetime

StrategyName = Literal["pressure_limitation", "flow_control"]
CampaignStatus = Literal["queued", "running", "finished", "cancelled", "failed"]


def _row_kind(v: Any) -> str:
    return "custom" if isinstance(v, dict) else "default"


# a default row's key or a custom row, told apart by the JSON type: an invalid custom row
# then reports its own fields (loc ..., "custom", "low"), not both alternatives' errors
RowChoice = Annotated[
    Annotated[Annotated[str, Field(max_length=64)], Tag("default")]
    | Annotated[PerturbationRow, Tag("custom")],
    Discriminator(_row_kind),
]


class CampaignCreate(StrictModel):
    """A robustness campaign: a profile (stored, or a Table I scaling by built-in name), a
    device's simulation parameters, strategies, perturbation rows (the paper's eight by
    default; default row keys and custom rows can be mixed), samples per row, seed."""

    name: str | None = Field(None, min_length=1, max_length=200,
                             description="default: built from the profile")
    description: str = Field("", max_length=2000)
    profile_id: DbId | None = Field(None, description="a stored profile version")
    builtin_profile: str | None = Field(None, max_length=64, description=(
        "paper-nominal | table1-nominal | table1-min | table1-max (the default: "
        "paper-nominal, when neither this nor profile_id is given)"))
    device_id: DbId | None = Field(None, description="its simulation parameters are the "
                                   "actuator; none: the default actuator sized to the profile")
    job_id: DbId | None = Field(None, description="'check robustness first': the job's "
                                "profile, device and sequence (explicit fields win)")
    strategies: list[StrategyName] = Field(
        default_factory=lambda: ["flow_control", "pressure_limitation"], min_length=1,
        max_length=2)
    perturbations: list[RowChoice] | None = Field(
        None, min_length=1, max_length=50, description=(
            "rows: default row keys (IV-friction, IV-compliance, IV-scaled-profile, "
            "IV-positioner-gains, V-friction, V-compliance, V-valve-bandwidth, "
            "V-feedback-bandwidth) or custom rows; default: all eight"))
    samples_per_row: int = Field(20, ge=0, le=10_000,
                                 description="Monte Carlo samples per row and strategy")
    seed: int = Field(1, ge=0, le=2**31 - 1)
    sequence: list[Step] | None = Field(None, min_length=1, max_length=100, description=(
        "test sequence of every run; default: the nominal open+close stroke"))
    rig: str | None = Field(None, min_length=1, max_length=64,
                            description="a registered rig's parameters; default rig otherwise")
    rig_parameters: dict[str, float | int | bool | None] | None = Field(
        None, description="overrides of the rig parameters (e.g. pressure_limit_bar)")
    chunk_size: int | None = Field(None, ge=1, le=1000,
                                   description="units per chunk a worker claims (default 8)")

    @field_validator("strategies")
    @classmethod
    def _unique(cls, v: list[str]) -> list[str]:
        if len(set(v)) != len(v):
            raise ValueError("each strategy at most once")
        return v


class CampaignProgress(PublicModel):
    units_done: int
    units_total: int
    fraction: float
    elapsed_s: float | None
    eta_s: float | None
    chunks_done: int
    chunks_total: int = Field(description="chunks of the campaign's plan, claimed or not (a "
                              "chunk is stored when a compute worker first claims it)")


class CampaignPublic(PublicModel):
    id: int
    name: str
    description: str
    status: CampaignStatus
    profile_id: int | None
    builtin_profile: str | None
    device_id: int | None
    job_id: int | None
    strategies: list[str]
    samples_per_row: int
    seed: int
    chunk_size: int
    progress: CampaignProgress
    error: str | None
    created_by: str | None
    software_version: str
    created_at: UtcDatetime
    started_at: UtcDatetime | None
    finished_at: UtcDatetime | None


class CampaignDetail(CampaignPublic):
    results: dict[str, Any] = Field(description=(
        "rows (per row and strategy: verdict, degradation_pct of the worst extreme, the "
        "distribution of the samples' degradation: median, p95, worst, box; unstable_count; "
        "the paper's verdict beside it), nominal metrics per strategy, agreement with the "
        "paper"))
    definition: dict[str, Any]
    nominal_traces: dict[str, Any] | None


_ = datetime  # (annotations)
