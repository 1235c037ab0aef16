"""SQLAlchemy 2 table models of the system of record.

Times are stored in UTC (:class:`UTCDateTime` makes SQLite, which has no time zones, give
them back aware). Parameter sets are JSON; curves and traces are binary arrays
(:mod:`valverig.db.tracecodec`). Nothing a run refers to is deleted: foreign keys are
``RESTRICT`` and the referenced rows carry a ``retired`` flag instead.
"""

from __future__ import annotations

from datetime import UTC, date, datetime
from typing import Any, ClassVar

from sqlalchemy import (
    JSON,
    Boolean,
    CheckConstraint,
    Computed,
    Date,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Text,
    UniqueConstraint,
    false,
    true,
)
from sqlalchemy.engine import Dialect
from sqlalchemy.orm import DeclarativeBase, Mapped, deferred, mapped_column, relationship
from sqlalchemy.types import TypeDecorator

from .json_number import json_number

# deterministic constraint names, identical on SQLite and PostgreSQL, so that migrations
# (and SQLite's batch mode, which recreates tables) can address them
NAMING_CONVENTION = {
    "ix": "ix_%(table_name)s_%(column_0_N_name)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

RUN_STATUSES = ("queued", "running", "waiting_for_operator", "finished", "aborted",
                "cancelled")
TERMINAL_STATUSES = ("finished", "aborted", "cancelled")
# a run its worker holds (lease, rig): running, or stopped at an operator prompt (issue 17)
ACTIVE_STATUSES = ("running", "waiting_for_operator")
VERDICTS = ("pass", "marginal", "fail")
RIG_STATUSES = ("offline", "idle", "running", "maintenance", "fault")
STRATEGIES = ("pressure_limitation", "flow_control")
ROLES = ("viewer", "technician", "admin")
TOKEN_KINDS = ("api", "login")
CAMPAIGN_STATUSES = ("queued", "running", "finished", "cancelled", "failed")
CAMPAIGN_TERMINAL = ("finished", "cancelled", "failed")
CHUNK_STATUSES = ("queued", "running", "done", "cancelled")


def utcnow() -> datetime:
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator[datetime]):
    """An aware UTC datetime on every backend."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("naive datetimes are not stored: give a time zone")
        return value.astimezone(UTC)

    def process_result_value(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


def _in(column: str, values: tuple[str, ...]) -> str:
    return f"{column} IN (" + ", ".join(f"'{v}'" for v in values) + ")"


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)
    type_annotation_map: ClassVar[dict[Any, Any]] = {
        datetime: UTCDateTime(), dict[str, Any]: JSON()
    }


class Profile(Base):
    """One immutable version of a torque profile; versions of a name count 1, 2, ..."""

    __tablename__ = "profiles"
    __table_args__ = (
        UniqueConstraint("name", "version"),
        CheckConstraint("version >= 1", name="version_positive"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200), index=True)
    version: Mapped[int] = mapped_column(Integer)
    description: Mapped[str] = mapped_column(Text, default="")
    valve_type: Mapped[str] = mapped_column(String(64), default="ball")
    source: Mapped[str] = mapped_column(String(16), default="json")
    run_deg: Mapped[float] = mapped_column(Float)
    max_torque_nm: Mapped[float] = mapped_column(Float)
    six_points_nm: Mapped[dict[str, Any]] = mapped_column(JSON)
    n_points_opening: Mapped[int] = mapped_column(Integer)
    n_points_closing: Mapped[int] = mapped_column(Integer)
    # the curves are binary (tracecodec, float64: exactly what was posted); listed rows
    # never load them
    opening_data: Mapped[bytes] = deferred(mapped_column(LargeBinary, nullable=False))
    closing_data: Mapped[bytes] = deferred(mapped_column(LargeBinary, nullable=False))
    retired: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


# NFKC expands a few characters many times (U+FDFA: 18); a serial's key longer than this is
# refused, which keeps the unique index's entries well inside PostgreSQL's B-tree limit
SERIAL_KEY_LENGTH = 400


class DeviceModel(Base):
    """A device model (type): what every unit of it shares, i.e. actuator and positioner,
    rated and maximum allowable torque, supply pressure and the optional simulation
    parameters (migration 0011 made one of each device stored before it)."""

    __tablename__ = "device_models"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    model: Mapped[str] = mapped_column(String(200))
    manufacturer: Mapped[str] = mapped_column(String(200))
    actuator_type: Mapped[str] = mapped_column(String(64))
    description: Mapped[str] = mapped_column(Text, default="")
    rated_torque_nm: Mapped[float] = mapped_column(Float)
    max_allowable_torque_nm: Mapped[float] = mapped_column(Float)
    supply_pressure_bar: Mapped[float] = mapped_column(Float)
    simulation: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    revision: Mapped[int] = mapped_column(Integer, default=1)
    retired: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow)


# the type fields of a device model, which a device (a unit) reads through from its model
MODEL_FIELDS = ("model", "manufacturer", "actuator_type", "description", "rated_torque_nm",
                "max_allowable_torque_nm", "supply_pressure_bar", "simulation")


def _through(name: str) -> property:
    def read(self: Device) -> Any:
        return getattr(self.device_model, name)

    return property(read, doc=f"the model's ``{name}`` (read only)")


class Device(Base):
    """A device under test: one unit (a serial) of a device model.

    ``serial`` is as typed (trimmed); ``serial_key`` is its normalised form
    (:func:`valverig.db.devices.serial_key`), unique: serials that read the same are one
    (migration 0008; a key suffixed ``#<id>`` there marks a collision among older rows).
    The type data (:data:`MODEL_FIELDS`) is the model's, read through.
    """

    __tablename__ = "devices"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    serial: Mapped[str] = mapped_column(String(100), unique=True)
    serial_key: Mapped[str] = mapped_column(String(SERIAL_KEY_LENGTH), unique=True,
                                            index=True)
    device_model_id: Mapped[int] = mapped_column(
        ForeignKey("device_models.id", ondelete="RESTRICT"), index=True)
    revision: Mapped[int] = mapped_column(Integer, default=1)
    retired: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow)

    device_model: Mapped[DeviceModel] = relationship(lazy="joined", innerjoin=True)

    model = _through("model")
    manufacturer = _through("manufacturer")
    actuator_type = _through("actuator_type")
    description = _through("description")
    rated_torque_nm = _through("rated_torque_nm")
    max_allowable_torque_nm = _through("max_allowable_torque_nm")
    supply_pressure_bar = _through("supply_pressure_bar")
    simulation = _through("simulation")


class Job(Base):
    """A test job: a profile version on a device model, strategy, sequence and criteria;
    ``device_id``, when set, pins one unit of the model (the unit a run tests when it is
    queued without a serial)."""

    __tablename__ = "jobs"
    __table_args__ = (CheckConstraint(_in("strategy", STRATEGIES), name="strategy"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    description: Mapped[str] = mapped_column(Text, default="")
    profile_id: Mapped[int] = mapped_column(
        ForeignKey("profiles.id", ondelete="RESTRICT"), index=True
    )
    device_model_id: Mapped[int] = mapped_column(
        ForeignKey("device_models.id", ondelete="RESTRICT"), index=True)
    device_id: Mapped[int | None] = mapped_column(
        ForeignKey("devices.id", ondelete="RESTRICT"), nullable=True, index=True
    )
    strategy: Mapped[str] = mapped_column(String(32))
    sequence: Mapped[list[Any]] = mapped_column(JSON)
    # the sequence's size, computed once when it is stored (migration 0007), so that lists
    # never expand it: steps as written (top level), segments and duration of its expansion
    # (null: stored before limits it does not meet; such a job cannot be queued)
    sequence_steps: Mapped[int] = mapped_column(Integer, server_default="0")
    sequence_segments: Mapped[int | None] = mapped_column(Integer, nullable=True)
    sequence_duration_s: Mapped[float | None] = mapped_column(Float, nullable=True)
    criteria: Mapped[dict[str, Any]] = mapped_column(JSON)
    controller_overrides: Mapped[dict[str, Any]] = mapped_column(JSON)
    # sizing check (issue 7): null means the default 1.25 (migration 0006)
    safety_factor: Mapped[float | None] = mapped_column(Float, nullable=True)
    revision: Mapped[int] = mapped_column(Integer, default=1)
    retired: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow)
    # the job's golden run (migration 0012): a finished run of this job whose torque-angle
    # signature later runs are compared with (signature_deviation_pct); one at a time. Jobs
    # and runs refer to each other: this key is added after both tables exist (use_alter)
    golden_run_id: Mapped[int | None] = mapped_column(
        ForeignKey("runs.id", use_alter=True), nullable=True,
        unique=True, index=True)

    profile: Mapped[Profile] = relationship(lazy="raise")
    device: Mapped[Device | None] = relationship(lazy="raise")
    device_model: Mapped[DeviceModel] = relationship(lazy="joined", innerjoin=True)


class Rig(Base):
    """A test rig (RigParameters) and its live state, kept by its worker."""

    __tablename__ = "rigs"
    __table_args__ = (CheckConstraint(_in("status", RIG_STATUSES), name="status"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    description: Mapped[str] = mapped_column(Text, default="")
    simulated: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())
    parameters: Mapped[dict[str, Any]] = mapped_column(JSON)
    status: Mapped[str] = mapped_column(String(16), default="offline")
    # the rig's run and the run's rig refer to each other: this key is added after both
    # tables exist (use_alter), which PostgreSQL needs and SQLite does not mind
    current_run_id: Mapped[int | None] = mapped_column(
        ForeignKey("runs.id", ondelete="SET NULL", use_alter=True), nullable=True
    )
    last_heartbeat_at: Mapped[datetime | None] = mapped_column(nullable=True)
    # the worker serving the rig and its lease (database clock; valverig.worker.store)
    worker_id: Mapped[str | None] = mapped_column(String(200), nullable=True)
    lease_expires_at: Mapped[datetime | None] = mapped_column(nullable=True)
    # the rig's latest status frame as its worker received it (null: none reported)
    io_status: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    # the limits its runs' validity is judged by (valverig.validity.ValidityLimits; null:
    # the defaults), copied into each run's snapshot when it is queued (migration 0015)
    validity_limits: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    revision: Mapped[int] = mapped_column(Integer, default=1)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow)


CALIBRATED_SENSORS = ("torque_transducer", "angle_encoder", "pressure_transducer_cap",
                      "pressure_transducer_annulus", "pressure_transducer_source")


class RigCalibration(Base):
    """One calibration certificate of one of a rig's sensors (migration 0006); appended,
    never edited: the latest record per sensor is in force."""

    __tablename__ = "rig_calibrations"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    rig_id: Mapped[int] = mapped_column(ForeignKey("rigs.id", ondelete="RESTRICT"), index=True)
    sensor: Mapped[str] = mapped_column(String(64))
    certificate_id: Mapped[str] = mapped_column(String(200))
    calibrated_on: Mapped[date] = mapped_column(Date)
    due_on: Mapped[date] = mapped_column(Date)
    notes: Mapped[str] = mapped_column(Text, default="")
    created_by: Mapped[str | None] = mapped_column(String(200), nullable=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class Run(Base):
    """One execution (queued, running or archived) of a job on a rig, with its snapshot."""

    __tablename__ = "runs"
    __table_args__ = (
        CheckConstraint(_in("status", RUN_STATUSES), name="status"),
        CheckConstraint("verdict IS NULL OR " + _in("verdict", VERDICTS), name="verdict"),
        CheckConstraint(_in("strategy", STRATEGIES), name="strategy"),
        # the archive's usual questions: newest first, by status, per rig/job/device/profile
        Index("ix_runs_status_queued_at", "status", "queued_at"),
        Index("ix_runs_rig_id_queued_at", "rig_id", "queued_at"),
        # the reaper's question: running runs whose lease has expired
        Index("ix_runs_status_lease_expires_at", "status", "lease_expires_at"),
        # the manager statistics (db/stats.py; migration 0009): every column they aggregate,
        # in queue order, so that a period is one range of the index and no row is read
        Index("ix_runs_stats", "queued_at", "status", "verdict", "device_id", "profile_id",
              "job_id", "rig_id", "operator", "torque_rms_error_pct"),
        # the archive's total for its usual filters (the fails; the passes), from an index
        Index("ix_runs_verdict_status", "verdict", "status"),
        Index("ix_runs_validity_queued_at", "validity", "queued_at"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="RESTRICT"), index=True)
    profile_id: Mapped[int] = mapped_column(
        ForeignKey("profiles.id", ondelete="RESTRICT"), index=True
    )
    device_id: Mapped[int] = mapped_column(
        ForeignKey("devices.id", ondelete="RESTRICT"), index=True
    )
    rig_id: Mapped[int] = mapped_column(ForeignKey("rigs.id", ondelete="RESTRICT"))
    status: Mapped[str] = mapped_column(String(32), default="queued")  # 32: migration 0013
    verdict: Mapped[str | None] = mapped_column(String(16), nullable=True, index=True)
    strategy: Mapped[str] = mapped_column(String(32))
    cancel_requested: Mapped[bool] = mapped_column(
        Boolean, default=False, server_default=false()
    )
    queued_at: Mapped[datetime] = mapped_column(default=utcnow, index=True)
    started_at: Mapped[datetime | None] = mapped_column(nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(nullable=True)
    operator: Mapped[str | None] = mapped_column(String(200), nullable=True)
    software_version: Mapped[str] = mapped_column(String(64))
    expected_duration_s: Mapped[float] = mapped_column(Float)
    metrics: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    criteria_results: Mapped[list[Any] | None] = mapped_column(JSON, nullable=True)
    abort_reason: Mapped[str | None] = mapped_column(Text, nullable=True)
    loop_timing: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    # how valid the measurement behind the verdict is (valverig.validity: valid | degraded |
    # invalid) and why, judged when the worker records the run's end (migration 0015; null:
    # not judged, e.g. a run recorded before, or one its worker did not end)
    validity: Mapped[str | None] = mapped_column(String(16), nullable=True)
    validity_reasons: Mapped[list[Any] | None] = mapped_column(JSON, nullable=True)
    # metrics.torque_rms_error_pct when it is a number, computed by the database (migration
    # 0009: stored on PostgreSQL, virtual on SQLite); nothing writes it
    torque_rms_error_pct: Mapped[float | None] = mapped_column(
        Float, Computed(json_number("metrics", "torque_rms_error_pct"), persisted=True),
        nullable=True)
    # the worker holding the running run and its lease (database clock)
    lease_owner: Mapped[str | None] = mapped_column(String(200), nullable=True)
    lease_expires_at: Mapped[datetime | None] = mapped_column(nullable=True)
    # the trace's channel names (in chunk order) and their units, set when the trace starts
    trace_channels: Mapped[list[Any] | None] = mapped_column(JSON, nullable=True)
    trace_units: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    # the operator prompt the run waits at (status waiting_for_operator; migration 0013):
    # its message, top-level step index, since when (database clock) and timeout; null
    # otherwise (the confirmation is in the audit trail)
    prompt_message: Mapped[str | None] = mapped_column(Text, nullable=True)
    prompt_step: Mapped[int | None] = mapped_column(Integer, nullable=True)
    prompt_since: Mapped[datetime | None] = mapped_column(nullable=True)
    prompt_timeout_s: Mapped[float | None] = mapped_column(Float, nullable=True)
    # the full record of what the run ran with; the archive list never loads it
    snapshot: Mapped[dict[str, Any]] = deferred(mapped_column(JSON, nullable=False))

    rig: Mapped[Rig] = relationship(foreign_keys=[rig_id], lazy="joined", innerjoin=True)
    # the unit tested (its serial and model are in every run answer), loaded with the run
    device: Mapped[Device] = relationship(lazy="joined", innerjoin=True)
    # its place in the lot it was queued in (none: queued alone)
    lot_entry: Mapped[LotRun | None] = relationship(lazy="joined", viewonly=True)

    @property
    def lot_id(self) -> int | None:
        return None if self.lot_entry is None else self.lot_entry.lot_id


class Lot(Base):
    """A lot: runs of one job, one per serial, queued together in order (migration 0011)."""

    __tablename__ = "lots"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="RESTRICT"), index=True)
    rig_id: Mapped[int] = mapped_column(ForeignKey("rigs.id", ondelete="RESTRICT"))
    size: Mapped[int] = mapped_column(Integer)
    created_by: Mapped[str | None] = mapped_column(String(200), nullable=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)

    rig: Mapped[Rig] = relationship(lazy="joined", innerjoin=True)


class LotRun(Base):
    """A run of a lot and its place in it (0, 1, ...: the order of the lot's serials). A
    table of its own, so that the runs table is not altered (on SQLite that copies it)."""

    __tablename__ = "lot_runs"
    __table_args__ = (UniqueConstraint("lot_id", "position"),)

    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="RESTRICT"),
                                        primary_key=True)
    lot_id: Mapped[int] = mapped_column(ForeignKey("lots.id", ondelete="RESTRICT"))
    position: Mapped[int] = mapped_column(Integer)


class RunTraceChunk(Base):
    """A chunk (<= 0.1 s while a run runs) of a run's trace, tracecodec-encoded."""

    __tablename__ = "run_trace_chunks"
    __table_args__ = (
        CheckConstraint("seq >= 0", name="seq_nonnegative"),
        CheckConstraint("n_samples >= 0", name="n_samples_nonnegative"),
    )

    run_id: Mapped[int] = mapped_column(
        ForeignKey("runs.id", ondelete="RESTRICT"), primary_key=True
    )
    seq: Mapped[int] = mapped_column(Integer, primary_key=True)
    t0_s: Mapped[float] = mapped_column(Float)
    t1_s: Mapped[float] = mapped_column(Float)
    n_samples: Mapped[int] = mapped_column(Integer)
    data: Mapped[bytes] = mapped_column(LargeBinary)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class RunArtifact(Base):
    """A file a run produced (e.g. kind ``can.blf``, its raw CAN traffic), one per kind."""

    __tablename__ = "run_artifacts"
    __table_args__ = (
        UniqueConstraint("run_id", "kind"),
        CheckConstraint("size_bytes >= 0", name="size_bytes_nonnegative"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="RESTRICT"))
    kind: Mapped[str] = mapped_column(String(64))
    media_type: Mapped[str] = mapped_column(String(128))
    size_bytes: Mapped[int] = mapped_column(Integer)
    data: Mapped[bytes] = deferred(mapped_column(LargeBinary, nullable=False))
    # hex SHA-256 of data (since 0004), so a copy of a report can be verified
    sha256: Mapped[str | None] = mapped_column(String(64), nullable=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class Campaign(Base):
    """A robustness campaign (physics.md sec. 8.6): its definition (snapshot), status and
    progress; the unit results live in its chunks, the summary is kept once it finished."""

    __tablename__ = "campaigns"
    __table_args__ = (
        CheckConstraint(_in("status", CAMPAIGN_STATUSES), name="status"),
        CheckConstraint("units_done >= 0 AND units_done <= total_units", name="units_done"),
        Index("ix_campaigns_status_created_at", "status", "created_at"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    description: Mapped[str] = mapped_column(Text, default="")
    status: Mapped[str] = mapped_column(String(16), default="queued")
    profile_id: Mapped[int | None] = mapped_column(
        ForeignKey("profiles.id", ondelete="RESTRICT"), nullable=True, index=True)
    builtin_profile: Mapped[str | None] = mapped_column(String(64), nullable=True)
    device_id: Mapped[int | None] = mapped_column(
        ForeignKey("devices.id", ondelete="RESTRICT"), nullable=True, index=True)
    job_id: Mapped[int | None] = mapped_column(
        ForeignKey("jobs.id", ondelete="RESTRICT"), nullable=True, index=True)
    strategies: Mapped[list[Any]] = mapped_column(JSON)
    samples_per_row: Mapped[int] = mapped_column(Integer)
    seed: Mapped[int] = mapped_column(Integer)
    chunk_size: Mapped[int] = mapped_column(Integer)
    total_units: Mapped[int] = mapped_column(Integer)
    units_done: Mapped[int] = mapped_column(Integer, default=0)
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False,
                                                   server_default=false())
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    created_by: Mapped[str | None] = mapped_column(String(200), nullable=True)
    software_version: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(nullable=True)
    # physics.campaign.CampaignDefinition as JSON: what the campaign runs with, for good
    definition: Mapped[dict[str, Any]] = deferred(mapped_column(JSON, nullable=False))
    # the nominal run of each strategy, decimated (set by the worker of the first chunk)
    nominal_traces: Mapped[dict[str, Any] | None] = deferred(mapped_column(JSON, nullable=True))
    # physics.campaign.summarise of every unit, stored when the campaign finished
    summary: Mapped[dict[str, Any] | None] = deferred(mapped_column(JSON, nullable=True))


class CampaignChunk(Base):
    """A contiguous range of a campaign's units, claimed by one compute worker under a lease
    (database clock); ``results`` holds ``[index, e_rms_pct, e_max_pct, stable]`` per unit."""

    __tablename__ = "campaign_chunks"
    __table_args__ = (
        UniqueConstraint("campaign_id", "seq"),
        CheckConstraint(_in("status", CHUNK_STATUSES), name="status"),
        CheckConstraint("stop_unit > start_unit", name="range"),
        Index("ix_campaign_chunks_status_campaign_id_seq", "status", "campaign_id", "seq"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    campaign_id: Mapped[int] = mapped_column(ForeignKey("campaigns.id", ondelete="RESTRICT"))
    seq: Mapped[int] = mapped_column(Integer)
    start_unit: Mapped[int] = mapped_column(Integer)
    stop_unit: Mapped[int] = mapped_column(Integer)
    status: Mapped[str] = mapped_column(String(16), default="queued")
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    lease_owner: Mapped[str | None] = mapped_column(String(200), nullable=True)
    lease_expires_at: Mapped[datetime | None] = mapped_column(nullable=True)
    done_by: Mapped[str | None] = mapped_column(String(200), nullable=True)
    wall_s: Mapped[float | None] = mapped_column(Float, nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(nullable=True)
    results: Mapped[list[Any] | None] = deferred(mapped_column(JSON, nullable=True))


class User(Base):
    """An account; never deleted (audit rows and runs name it), disabled instead."""

    __tablename__ = "users"
    __table_args__ = (CheckConstraint(_in("role", ROLES), name="role"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    # an Argon2 hash (PHC string); the password itself is never stored
    password_hash: Mapped[str] = mapped_column(String(255))
    role: Mapped[str] = mapped_column(String(16))
    disabled: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow)


class ApiToken(Base):
    """A bearer token: ``api`` (created for scripts) or ``login`` (from /auth/token).

    Only the SHA-256 of the token is stored; ``prefix`` identifies it in listings.
    """

    __tablename__ = "api_tokens"
    __table_args__ = (
        CheckConstraint(_in("role", ROLES), name="role"),
        CheckConstraint(_in("kind", TOKEN_KINDS), name="kind"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="RESTRICT"), index=True)
    created_by_id: Mapped[int | None] = mapped_column(
        ForeignKey("users.id", ondelete="RESTRICT"), nullable=True
    )
    name: Mapped[str] = mapped_column(String(200))
    kind: Mapped[str] = mapped_column(String(16))
    role: Mapped[str] = mapped_column(String(16))
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    prefix: Mapped[str] = mapped_column(String(16))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    expires_at: Mapped[datetime] = mapped_column()
    revoked_at: Mapped[datetime | None] = mapped_column(nullable=True)
    last_used_at: Mapped[datetime | None] = mapped_column(nullable=True)

    user: Mapped[User] = relationship(foreign_keys=[user_id], lazy="joined", innerjoin=True)


class BrowserSession(Base):
    """A signed-in browser: the cookie's SHA-256 and the CSRF token's SHA-256."""

    __tablename__ = "browser_sessions"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="RESTRICT"), index=True)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    csrf_hash: Mapped[str] = mapped_column(String(64))
    client_address: Mapped[str | None] = mapped_column(String(64), nullable=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    expires_at: Mapped[datetime] = mapped_column()
    last_seen_at: Mapped[datetime] = mapped_column(default=utcnow)
    revoked_at: Mapped[datetime | None] = mapped_column(nullable=True)

    user: Mapped[User] = relationship(lazy="joined", innerjoin=True)


class LoginAttempt(Base):
    """One sign-in attempt (for throttling): the name tried and the client address."""

    __tablename__ = "login_attempts"
    __table_args__ = (
        Index("ix_login_attempts_username_at", "username", "at"),
        Index("ix_login_attempts_address_at", "address", "at"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    username: Mapped[str] = mapped_column(String(200))
    address: Mapped[str] = mapped_column(String(64))
    at: Mapped[datetime] = mapped_column(default=utcnow)
    success: Mapped[bool] = mapped_column(Boolean)


class AuditEntry(Base):
    """One write: who (``actor``, ``user_id``, ``via``), when, what, on what, from where.

    Append-only: database triggers refuse UPDATE and DELETE (migration 0002).
    """

    __tablename__ = "audit_log"
    __table_args__ = (
        Index("ix_audit_log_actor_at", "actor", "at"),
        Index("ix_audit_log_action_at", "action", "at"),
        Index("ix_audit_log_target_type_at", "target_type", "at"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    at: Mapped[datetime] = mapped_column(default=utcnow, index=True)
    user_id: Mapped[int | None] = mapped_column(
        ForeignKey("users.id", ondelete="RESTRICT"), nullable=True
    )
    actor: Mapped[str] = mapped_column(String(200))
    via: Mapped[str] = mapped_column(String(16))
    action: Mapped[str] = mapped_column(String(64))
    target_type: Mapped[str] = mapped_column(String(64))
    target_id: Mapped[str | None] = mapped_column(String(64), nullable=True)
    client_address: Mapped[str | None] = mapped_column(String(64), nullable=True)
    details: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)


WEBHOOK_EVENTS = ("run.finished", "run.aborted", "run.cancelled", "campaign.finished",
                  "lot.finished")
DELIVERY_STATUSES = ("pending", "delivered", "failed")


class Webhook(Base):
    """A receiver of events (issue 21): each event of ``events`` is POSTed to ``url`` as
    JSON signed with ``secret`` (HMAC-SHA256). ``scanned_to`` is how far the dispatcher has
    looked for ended runs and campaigns (it starts at the hook's creation: no history)."""

    __tablename__ = "webhooks"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    url: Mapped[str] = mapped_column(String(2000))
    events: Mapped[list[str]] = mapped_column(JSON)
    # the shared secret signs each delivery, so it is kept as given (never shown again)
    secret: Mapped[str] = mapped_column(String(200))
    description: Mapped[str] = mapped_column(Text, default="")
    active: Mapped[bool] = mapped_column(Boolean, default=True, server_default=true())
    created_by: Mapped[str | None] = mapped_column(String(200), nullable=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    scanned_to: Mapped[datetime] = mapped_column(default=utcnow)


class WebhookDelivery(Base):
    """One event for one webhook, and every attempt to deliver it (``attempt_log``: at most
    the last 50 ``{at, status_code, error, duration_ms}``); retried with back-off until
    delivered or ``expires_at``."""

    __tablename__ = "webhook_deliveries"
    __table_args__ = (
        UniqueConstraint("webhook_id", "event", "subject_id"),
        CheckConstraint(_in("status", DELIVERY_STATUSES), name="status"),
        CheckConstraint(_in("event", WEBHOOK_EVENTS), name="event"),
        Index("ix_webhook_deliveries_status_next_attempt_at", "status", "next_attempt_at"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    webhook_id: Mapped[int] = mapped_column(ForeignKey("webhooks.id", ondelete="CASCADE"),
                                            index=True)
    event: Mapped[str] = mapped_column(String(32))
    subject_id: Mapped[int] = mapped_column(Integer)
    payload: Mapped[dict[str, Any]] = mapped_column(JSON)
    status: Mapped[str] = mapped_column(String(16), default="pending")
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    next_attempt_at: Mapped[datetime] = mapped_column(default=utcnow)
    expires_at: Mapped[datetime] = mapped_column()
    last_status_code: Mapped[int | None] = mapped_column(Integer, nullable=True)
    last_error: Mapped[str | None] = mapped_column(Text, nullable=True)
    attempt_log: Mapped[list[Any]] = mapped_column(JSON, default=list)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    delivered_at: Mapped[datetime | None] = mapped_column(nullable=True)
