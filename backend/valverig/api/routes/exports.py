"""Exports of the archive: a run's trace as MDF4, its one-page PDF report (made once, stored
with its SHA-256, the same bytes served ever after), its artifacts list, and the filtered
archive as CSV."""

from __future__ import annotations

import csv
import io
from collections.abc import Iterator

from fastapi import APIRouter, Request
from fastapi.responses import Response, StreamingResponse
from pydantic import BaseModel
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from valverig.api.deps import IdPath, SessionDep
from valverig.api.routes.runs import ArchiveFilter, RunSort
from valverig.api.routing import StrictJSONRoute
from valverig.api.schemas.common import UtcDatetime
from valverig.api.security import require
from valverig.db import artifacts, rundata
from valverig.db import runs as runs_svc
from valverig.db.errors import ConflictError, NotFoundError
from valverig.db.models import (
    TERMINAL_STATUSES,
    Device,
    DeviceModel,
    Job,
    Profile,
    Run,
    RunArtifact,
)
from valverig.errors import Issue
from valverig.reports.identity import RunIdentity
from valverig.validity import verdict_label

router = APIRouter(tags=["exports"], route_class=StrictJSONRoute)

REPORT = "report.pdf"
PDF = "application/pdf"
_NOT_FOUND = {404: {"description": "no such run, or it has no trace yet"}}


class ArtifactPublic(BaseModel):
    kind: str
    media_type: str
    size_bytes: int
    sha256: str | None
    created_at: UtcDatetime


def _identity(run: Run) -> RunIdentity:
    return RunIdentity.from_run(
        run_id=run.id, status=run.status, verdict=run.verdict, rig=run.rig.name,
        operator=run.operator, strategy=run.strategy, software_version=run.software_version,
        started_at=run.started_at, finished_at=run.finished_at,
        abort_reason=run.abort_reason, snapshot=run.snapshot, validity=run.validity,
        validity_reasons=run.validity_reasons)


def _full_trace(session: SessionDep, run_id: int) -> tuple[dict, dict[str, str]]:
    info = rundata.trace_info(session, run_id)
    names = rundata.pick_channels(info, None)
    data = rundata.read_window(session, run_id, channels=names) if names else {}
    return data, {c: info.units.get(c, "") for c in names}


@router.get("/runs/{run_id}/trace.mf4", response_class=Response, dependencies=[
    require("viewer")], responses={200: {"content": {"application/octet-stream": {}}},
                                   **_NOT_FOUND})
def get_trace_mf4(run_id: IdPath, session: SessionDep) -> Response:
    """The whole trace at full resolution as ASAM MDF 4.10 (asammdf): one channel group on
    the time base ``time_s``, each channel with its unit; the header names the run
    (operator as author, device, profile, job, rig, software). While the run runs, what has
    been stored so far."""
    from valverig.reports.mdf import trace_mf4

    run = runs_svc.get(session, run_id)
    data, units = _full_trace(session, run_id)
    if not data or not len(data[rundata.TIME]):
        raise NotFoundError([Issue(("run_id",), f"run {run_id} ({run.status}) has no trace "
                                   "yet")], where="path", type="trace_missing")
    body = trace_mf4(data, units, _identity(run))
    return Response(body, media_type="application/octet-stream", headers={
        "Content-Disposition": f'attachment; filename="run-{run_id}.mf4"'})


def _report_response(run_id: int, art: RunArtifact) -> Response:
    return Response(art.data, media_type=PDF, headers={
        "Content-Disposition": f'inline; filename="run-{run_id}-report.pdf"',
        "X-Content-SHA256": art.sha256 or "", "Cache-Control": "private, max-age=3600"})


@router.get(f"/runs/{{run_id}}/{REPORT}", response_class=Response, dependencies=[
    require("viewer")], responses={200: {"content": {PDF: {}}},
                                   409: {"description": "the run has not ended yet"},
                                   **_NOT_FOUND})
def get_report(run_id: IdPath, request: Request, session: SessionDep) -> Response:
    """The one-page report: identity, torque plot, metrics, criteria and verdict. Made on
    the first request after the run ended and stored as the run's ``report.pdf`` artifact
    with its SHA-256 (``X-Content-SHA256``); later requests get the same bytes."""
    from valverig.reports.pdf import report_pdf

    found = artifacts.find(session, run_id=run_id, kind=REPORT)
    if found is not None:
        return _report_response(run_id, found)
    run = runs_svc.get(session, run_id)
    if run.status not in TERMINAL_STATUSES:
        raise ConflictError([Issue(("run_id",), f"run {run_id} is {run.status}: its report "
                                   "is made once it has ended")], where="path",
                            type="run_not_ended")
    data, _units = _full_trace(session, run_id)
    body = report_pdf(ident=_identity(run), trace=data, metrics=run.metrics,
                      criteria=run.criteria_results)
    # store it in a transaction of its own (this is a read request); a concurrent first
    # request may have stored one meanwhile: then that one is the report
    factory = request.app.state.sessionmaker
    try:
        with factory.begin() as s:
            if artifacts.find(s, run_id=run_id, kind=REPORT) is None:
                artifacts.put(s, run_id=run_id, kind=REPORT, data=body, media_type=PDF)
    except IntegrityError:
        pass
    with factory() as s:
        stored = artifacts.find(s, run_id=run_id, kind=REPORT)
        if stored is None:  # pragma: no cover - only if the store failed
            raise ConflictError([Issue(("run_id",), "the report could not be stored; try "
                                       "again")], where="path", type="report_not_stored")
        return _report_response(run_id, stored)


@router.get("/runs/{run_id}/artifacts", response_model=list[ArtifactPublic],
            dependencies=[require("viewer")])
def list_artifacts(run_id: IdPath, session: SessionDep) -> list[ArtifactPublic]:
    """The run's stored files (``can.blf``, ``report.pdf``) with their size and SHA-256, to
    verify a downloaded or printed-and-scanned copy against."""
    runs_svc.get(session, run_id, with_snapshot=False)
    return [ArtifactPublic(kind=a.kind, media_type=a.media_type, size_bytes=a.size_bytes,
                           sha256=a.sha256, created_at=a.created_at)
            for a in artifacts.list_for_run(session, run_id=run_id)]


CSV_COLUMNS = ("id", "status", "verdict", "rig", "job_id", "job", "device_id",
               "device_serial", "device_model", "profile_id", "profile", "profile_version",
               "strategy", "operator", "queued_at", "started_at", "finished_at",
               "torque_rms_error_pct", "torque_peak_error_pct", "abort_reason",
               "software_version", "validity", "verdict_label")
CSV_PAGE = 500


def _names(s: Session, rows: list[Run]) -> dict[str, dict[int, tuple]]:
    """Device serial and model, profile name and version, job name of the page's runs (a
    profile id is one immutable version; device serials and job names as stored now)."""
    dev_ids = {r.device_id for r in rows}
    prof_ids = {r.profile_id for r in rows}
    job_ids = {r.job_id for r in rows}
    return {
        "device": {i: (a, b) for i, a, b in s.execute(
            select(Device.id, Device.serial, DeviceModel.model)
            .join(DeviceModel, DeviceModel.id == Device.device_model_id)
            .where(Device.id.in_(dev_ids)))},
        "profile": {i: (a, b) for i, a, b in s.execute(
            select(Profile.id, Profile.name, Profile.version)
            .where(Profile.id.in_(prof_ids)))},
        "job": {i: (a,) for i, a in s.execute(
            select(Job.id, Job.name).where(Job.id.in_(job_ids)))},
    }


def _csv_row(run: Run, names: dict[str, dict[int, tuple]]) -> list[object]:
    serial, model = names["device"].get(run.device_id, ("", ""))
    pname, pversion = names["profile"].get(run.profile_id, ("", ""))
    (jname,) = names["job"].get(run.job_id, ("",))
    m = run.metrics or {}
    return [run.id, run.status, run.verdict or "", run.rig.name, run.job_id,
            jname, run.device_id, serial, model, run.profile_id, pname, pversion, run.strategy,
            run.operator or "", run.queued_at.isoformat(),
            run.started_at.isoformat() if run.started_at else "",
            run.finished_at.isoformat() if run.finished_at else "",
            m.get("torque_rms_error_pct", ""), m.get("torque_peak_error_pct", ""),
            run.abort_reason or "", run.software_version, run.validity or "",
            verdict_label(run.verdict, run.validity, run.validity_reasons) or ""]


@router.get("/runs.csv", response_class=StreamingResponse, dependencies=[require("viewer")],
            responses={200: {"content": {"text/csv": {}}}})
def export_runs_csv(
    request: Request,
    filters: ArchiveFilter,
    sort: RunSort = runs_svc.DEFAULT_SORT,
) -> StreamingResponse:
    """The archive with the filters of GET /runs (all matching runs, no paging) as CSV,
    one row per run with its identity and main metrics; times in UTC (ISO 8601)."""
    factory = request.app.state.sessionmaker
    with factory() as s:  # the sort and filters are checked before the stream starts
        runs_svc.list_(s, filters=filters, sort=sort, limit=1, offset=0)

    def body() -> Iterator[str]:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\r\n")
        w.writerow(CSV_COLUMNS)
        offset = 0
        while True:
            with factory() as s:
                rows, _ = runs_svc.list_(s, filters=filters, sort=sort, limit=CSV_PAGE,
                                         offset=offset)
                names = _names(s, rows)
                for r in rows:
                    w.writerow(_csv_row(r, names))
            yield buf.getvalue()
            buf.seek(0)
            buf.truncate()
            if len(rows) < CSV_PAGE:
                return
            offset += CSV_PAGE

    return StreamingResponse(body(), media_type="text/csv; charset=utf-8", headers={
        "Content-Disposition": 'attachment; filename="runs.csv"'})
