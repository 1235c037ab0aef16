"""/stats: manager statistics of the archive, aggregated in the database."""

from __future__ import annotations

import csv
import io
from collections.abc import Iterator
from typing import Annotated, Literal

from fastapi import APIRouter, Query
from fastapi.responses import JSONResponse, StreamingResponse

from valverig.api.deps import SessionDep
from valverig.api.routes.runs import ArchiveFilter
from valverig.api.routing import StrictJSONRoute
from valverig.api.schemas.stats import RunStatsPublic
from valverig.api.security import require
from valverig.db import stats as svc

router = APIRouter(prefix="/stats", tags=["stats"], route_class=StrictJSONRoute)

GroupByQuery = Annotated[Literal["device_model", "profile", "job", "rig", "operator",
                                 "serial"] | None,
                         Query(description="group the runs by device model, profile name (all "
                               "its versions), job, rig, operator or device serial; omitted: "
                               "all runs as one group")]
BucketQuery = Annotated[Literal["day", "week", "month"] | None,
                        Query(description="cut the period into calendar days, weeks (from "
                              "Monday) or months of tz; omitted: the whole period as one "
                              f"bucket. At most {svc.MAX_BUCKETS} buckets")]
TzQuery = Annotated[str, Query(max_length=64, description="IANA time zone of the bucket "
                               "boundaries, e.g. Europe/Berlin (times in the answer are UTC)")]


def _stats(session: SessionDep, filters: ArchiveFilter, group_by: str | None,
           bucket: str | None, tz: str) -> svc.RunStats:
    return svc.run_stats(session, filters=filters, group_by=group_by, bucket=bucket, tz=tz)


@router.get("/runs", response_model=RunStatsPublic, dependencies=[require("viewer")])
def run_stats(session: SessionDep, filters: ArchiveFilter, group_by: GroupByQuery = None,
              bucket: BucketQuery = None, tz: TzQuery = "UTC") -> JSONResponse:
    """Runs per group and bucket: counts by status and verdict, pass rate, and the
    torque-tracking RMS error (mean, 95th percentile, maximum) of the finished runs; the
    archive's filters (GET /runs) narrow the runs, ``since``/``until`` the period (default:
    from the first run until now). Aggregated in the database, from one index."""
    # straight to JSON (RunStatsPublic documents it): thousands of items are no rarity
    # (group_by=job&bucket=week), and validating each again costs more than the query
    return JSONResponse(_stats(session, filters, group_by, bucket, tz).to_json())


@router.get("/runs.csv", response_class=StreamingResponse, dependencies=[require("viewer")],
            responses={200: {"content": {"text/csv": {}}}})
def run_stats_csv(session: SessionDep, filters: ArchiveFilter, group_by: GroupByQuery = None,
                  bucket: BucketQuery = None, tz: TzQuery = "UTC") -> StreamingResponse:
    """The statistics of GET /stats/runs as CSV: one row per group and bucket, counts by
    status (``status_*``) and verdict (``verdict_*``), times in UTC (ISO 8601)."""
    s = _stats(session, filters, group_by, bucket, tz)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\r\n")
    w.writerow(svc.CSV_COLUMNS)
    for item in s.items:
        w.writerow(svc.csv_row(item))

    def body() -> Iterator[str]:
        yield buf.getvalue()

    name = f"run-stats-{group_by or 'all'}-{bucket or 'period'}.csv"
    return StreamingResponse(body(), media_type="text/csv; charset=utf-8", headers={
        "Content-Disposition": f'attachment; filename="{name}"'})
