"""/runs: the archive, one run, cancellation, the operator's confirmation of a prompt,
the golden run of a job."""

from __future__ import annotations

import re
from datetime import UTC, datetime
from typing import Annotated, Literal, get_args

from fastapi import APIRouter, Depends, Query
from pydantic import AfterValidator, BeforeValidator
from sqlalchemy.orm import Session

from valverig.api.audit_trail import AuditDep
from valverig.api.deps import IdPath, OffsetQuery, SessionDep
from valverig.api.routing import StrictJSONRoute
from valverig.api.schemas.common import MAX_ID, Page
from valverig.api.schemas.runs import (
    PromptConfirm,
    RunPublic,
    RunStatus,
    RunSummary,
    UnitRun,
    UnitRuns,
    Verdict,
)
from valverig.api.security import require
from valverig.criteria import known_metrics
from valverig.db import golden as golden_db
from valverig.db import runs as svc
from valverig.db.devices import serial_problem
from valverig.db.errors import InvalidError
from valverig.db.models import Run
from valverig.errors import Issue
from valverig.validity import verdict_label

router = APIRouter(prefix="/runs", tags=["runs"], route_class=StrictJSONRoute)

_FIELDS = ("id", "job_id", "profile_id", "device_id", "status", "verdict", "strategy",
           "cancel_requested", "queued_at", "started_at", "finished_at", "operator",
           "software_version", "expected_duration_s", "metrics", "criteria_results",
           "abort_reason", "loop_timing", "validity", "validity_reasons")
ValidityFilter = Literal["valid", "degraded", "invalid", "unjudged"]


def _prompt(row: Run) -> dict | None:
    if row.status != "waiting_for_operator" or row.prompt_message is None:
        return None
    return {"message": row.prompt_message, "step": row.prompt_step, "since": row.prompt_since,
            "timeout_s": row.prompt_timeout_s}


def _summary_dict(row: Run, golden: bool) -> dict:
    return {**{k: getattr(row, k) for k in _FIELDS}, "rig": row.rig.name, "golden": golden,
            "serial": row.device.serial, "device_model_id": row.device.device_model_id,
            "lot_id": row.lot_id,
            "verdict_label": verdict_label(row.verdict, row.validity, row.validity_reasons),
            "prompt": _prompt(row)}


def run_summary(row: Run, *, golden: bool = False) -> RunSummary:
    """A run in a list; ``golden``: it is its job's golden run now."""
    return RunSummary.model_validate(_summary_dict(row, golden))


def run_public(row: Run, *, golden: bool = False) -> RunPublic:
    """One run with its snapshot; ``golden``: it is its job's golden run now (a run just
    queued or cancelled is not: only a finished one can be)."""
    snap = row.snapshot or {}
    cal = snap.get("calibration") or {}
    return RunPublic.model_validate({
        **_summary_dict(row, golden), "snapshot": row.snapshot,
        "calibration_state": cal.get("state"), "calibration_expired": bool(cal.get("expired")),
        "checks_overridden": (snap.get("checks") or {}).get("overridden") or []})


def _scalar_metrics(metrics: dict | None) -> dict[str, float | None]:
    """The run's metrics that criteria can limit, as numbers (null: not measured)."""
    m = metrics or {}
    out: dict[str, float | None] = {}
    for name in known_metrics():
        if name in m:
            v = m[name]
            number = isinstance(v, int | float) and not isinstance(v, bool)
            out[name] = float(v) if number else None
    return out


def unit_runs(session: Session, device_id: int, *, limit: int) -> UnitRuns:
    """A unit's history for `GET /devices/{id}`: its runs, newest first, at most ``limit``."""
    rows, total = svc.runs_of_device(session, device_id, limit=limit)
    golden = golden_db.golden_of(session, (r.id for r in rows))
    return UnitRuns(items=[UnitRun.model_validate({
        **{k: getattr(r, k) for k in ("id", "job_id", "profile_id", "status", "verdict",
                                      "queued_at", "started_at", "finished_at", "operator")},
        "rig": r.rig.name, "golden": r.id in golden, "metrics": _scalar_metrics(r.metrics)})
        for r in rows], total=total, limit=limit)


# ISO 8601 date and time with an explicit offset (Z or +hh:mm); pydantic parses the rest.
# A bare number (pydantic would read it as Unix time) or a time without an offset is refused.
_ISO_INSTANT = re.compile(r"\d{4}-\d{2}-\d{2}[Tt]\d{2}:\d{2}(?::\d{2}(?:[.,]\d+)?)?"
                          r"(?:[Zz]|[+-]\d{2}:?\d{2})")
INSTANT_HINT = "e.g. 2025-01-31T08:00:00+01:00 or 2025-01-31T07:00:00Z"


def _iso_with_offset(v: object) -> object:
    if isinstance(v, str):
        v = v.strip()
        if " " in v:
            # an unencoded "+00:00" arrives as " 00:00" (a query string's "+" is a space)
            v = v.replace(" ", "+")
    if not isinstance(v, str) or not _ISO_INSTANT.fullmatch(v):
        raise ValueError(f"give the time as ISO 8601 with an offset, {INSTANT_HINT}")
    return v


def _aware(v: datetime) -> datetime:
    if v.tzinfo is None:
        raise ValueError(f"give the time with an offset, {INSTANT_HINT}")
    try:
        return v.astimezone(UTC)
    except (OverflowError, ValueError):
        # e.g. 9999-12-31T23:59:59-14:00 is in the year 10000 in UTC
        raise ValueError("out of range: in UTC this time falls outside the years 1 to 9999"
                         ) from None


# a time in a query parameter (since/until of /runs, /runs.csv and /audit), in UTC
Instant = Annotated[datetime, BeforeValidator(_iso_with_offset), AfterValidator(_aware)]


def check_time_range(since: datetime | None, until: datetime | None) -> None:
    """422 on ``since`` when the range is empty because it ends before it starts."""
    if since is not None and until is not None and since > until:
        raise InvalidError([Issue(("since",), f"since ({since.isoformat()}) is later than "
                                  f"until ({until.isoformat()})")], where="query")


def _split(values: list[str] | None, name: str, allowed: object) -> list[str] | None:
    if not values:
        return None
    choices = get_args(allowed)
    out = [v.strip() for item in values for v in item.split(",") if v.strip()]
    for v in out:
        if v not in choices:
            raise InvalidError([Issue((name,), f"{v!r} is not one of " + ", ".join(choices))],
                               where="query", type="literal_error")
    return out


def archive_filter(
    status: Annotated[list[str] | None, Query(description="queued, running, "
                      "waiting_for_operator, finished, aborted, cancelled; repeatable or "
                      "comma-separated")] = None,
    verdict: Annotated[list[str] | None, Query(description="pass, marginal, fail; repeatable "
                       "or comma-separated")] = None,
    validity: Annotated[list[str] | None, Query(description="valid, degraded, invalid, "
                        "unjudged (recorded before validity was judged); repeatable or "
                        "comma-separated")] = None,
    device: Annotated[int | None, Query(ge=1, le=MAX_ID, description="device (unit) id")] = None,
    serial: Annotated[str | None, Query(min_length=1, max_length=100, description="the "
                      "unit's serial starts with this (compared ignoring case and Unicode "
                      "compatibility forms)")] = None,
    lot: Annotated[int | None, Query(ge=1, le=MAX_ID, description="lot id")] = None,
    lot_id: Annotated[int | None, Query(ge=1, le=MAX_ID, description="= lot")] = None,
    profile: Annotated[int | None, Query(ge=1, le=MAX_ID, description="profile version id")] = None,
    profile_name: Annotated[str | None, Query(description="all versions of a profile")] = None,
    job: Annotated[int | None, Query(ge=1, le=MAX_ID, description="job id")] = None,
    rig: Annotated[str | None, Query(description="rig name")] = None,
    operator: Annotated[str | None, Query(min_length=1, max_length=200, description="the user "
                        "who queued the run, exactly; a trailing * matches the names that "
                        "start with the rest (al* : alice, alan)")] = None,
    since: Annotated[Instant | None, Query(description="queued at or after (ISO 8601)")] = None,
    until: Annotated[Instant | None, Query(description="queued before (ISO 8601)")] = None,
) -> svc.RunFilter:
    """The archive's filters (GET /runs and GET /runs.csv)."""
    check_time_range(since, until)
    if lot is not None and lot_id is not None and lot != lot_id:
        raise InvalidError([Issue(("lot_id",), f"lot_id ({lot_id}) and lot ({lot}) name two "
                                  "lots: give one")], where="query")
    if serial is not None:
        problem = serial_problem(serial.strip())
        if problem:
            raise InvalidError([Issue(("serial",), problem)], where="query")
    return svc.RunFilter(status=_split(status, "status", RunStatus),
                         verdict=_split(verdict, "verdict", Verdict),
                         validity=_split(validity, "validity", ValidityFilter), device=device,
                         profile=profile, profile_name=profile_name, job=job, rig=rig,
                         since=since, until=until, serial=serial,
                         lot=lot if lot is not None else lot_id,
                         operator=operator.strip() if operator is not None else None)


ArchiveFilter = Annotated[svc.RunFilter, Depends(archive_filter)]
SORT_DESCRIPTION = ("comma-separated fields of id, queued_at, started_at, finished_at, "
                    "status, verdict; - for descending")


def _sort_keys(v: str) -> str:
    """Each key a sortable field, at most once, with at most one sign (``--id`` is refused)."""
    keys = [k.strip() for k in v.split(",") if k.strip()]
    seen: set[str] = set()
    for k in keys:
        name = k[1:] if k[:1] in "+-" else k
        if name not in svc.SORTABLE:
            raise ValueError(f"{k!r} is not a sort key: give fields of "
                             + ", ".join(sorted(svc.SORTABLE)) + ", comma-separated, each "
                             "optionally prefixed with - for descending")
        if name in seen:
            raise ValueError(f"{name!r} appears twice")
        seen.add(name)
    return ",".join(keys) or svc.DEFAULT_SORT


# the archive's sort (GET /runs and GET /runs.csv)
RunSort = Annotated[str, AfterValidator(_sort_keys),
                    Query(description=SORT_DESCRIPTION, max_length=200)]


@router.get("", response_model=Page[RunSummary], dependencies=[require("viewer")])
def list_runs(
    session: SessionDep,
    filters: ArchiveFilter,
    sort: RunSort = svc.DEFAULT_SORT,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: OffsetQuery = 0,
) -> Page[RunSummary]:
    """The archive, without snapshots (GET /runs/{id} has it)."""
    rows, total = svc.list_(session, filters=filters, sort=sort, limit=limit, offset=offset)
    golden = golden_db.golden_of(session, (r.id for r in rows))
    return Page(items=[run_summary(r, golden=r.id in golden) for r in rows], total=total,
                limit=limit, offset=offset)


@router.get("/{run_id}", response_model=RunPublic, dependencies=[require("viewer")])
def get_run(run_id: IdPath, session: SessionDep) -> RunPublic:
    row = svc.get(session, run_id)
    return run_public(row, golden=golden_db.is_golden(session, row.id))


@router.post("/{run_id}/golden", response_model=RunPublic, dependencies=[require("technician")])
def mark_golden(run_id: IdPath, session: SessionDep, audit: AuditDep) -> RunPublic:
    """Make the run its job's golden run (the job's previous one, if any, no longer is):
    runs of the job queued from now on report `signature_deviation_pct` against it. 409
    (`not_finished`) for a run that did not finish or has no torque-angle trace; nothing
    is stored then."""
    change = golden_db.mark(session, run_id)
    audit.target("runs", run_id, job_id=change.job_id,
                 previous_golden_run_id=change.previous_run_id)
    return run_public(change.run, golden=True)


@router.delete("/{run_id}/golden", response_model=RunPublic,
               dependencies=[require("technician")])
def unmark_golden(run_id: IdPath, session: SessionDep, audit: AuditDep) -> RunPublic:
    """The run is no longer its job's golden run (the job has none then); 409
    (`not_golden`) when it is not the job's golden run. Runs already queued keep comparing
    with it."""
    change = golden_db.unmark(session, run_id)
    audit.target("runs", run_id, job_id=change.job_id)
    return run_public(change.run, golden=False)


@router.post("/{run_id}/cancel", response_model=RunPublic, dependencies=[require("technician")])
def cancel_run(run_id: IdPath, session: SessionDep) -> RunPublic:
    """A queued run becomes cancelled; a running one gets ``cancel_requested`` (its worker
    stops it safely); 409 for a run that has ended."""
    return run_public(svc.cancel(session, run_id))


@router.post("/{run_id}/confirm", response_model=RunPublic, dependencies=[require("technician")])
def confirm_run(run_id: IdPath, session: SessionDep, audit: AuditDep,
                body: PromptConfirm | None = None) -> RunPublic:
    """The operator confirms the prompt the run waits at (status ``waiting_for_operator``):
    the run is ``running`` again and its worker goes on with the sequence. 409 naming the
    reason when the run is not waiting for the operator, or (``step`` given) waits at the
    prompt of another step. Audited with the prompt confirmed."""
    step = body.step if body is not None else None
    before = svc.get(session, run_id, with_snapshot=False)
    prompt = {"step": before.prompt_step, "message": before.prompt_message}
    row = svc.confirm_prompt(session, run_id, step=step)
    audit.target("runs", run_id, **prompt)
    return run_public(row)
