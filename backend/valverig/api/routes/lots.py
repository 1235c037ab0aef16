"""/lots: runs of one job queued together, one per serial (``POST /jobs/{id}/lots``)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from valverig.api.deps import IdPath, OffsetQuery, SessionDep
from valverig.api.routes.runs import run_summary
from valverig.api.routing import StrictJSONRoute
from valverig.api.schemas.common import MAX_ID, Page
from valverig.api.schemas.runs import LotPublic, LotSummary
from valverig.api.security import require
from valverig.db import lots as svc
from valverig.db.models import Lot, Run

router = APIRouter(prefix="/lots", tags=["lots"], route_class=StrictJSONRoute)


def _summary_dict(lot: Lot, counts: svc.Counts) -> dict:
    return {"id": lot.id, "name": lot.name, "job_id": lot.job_id, "rig": lot.rig.name,
            "size": lot.size, "created_by": lot.created_by, "created_at": lot.created_at,
            "counts": counts.as_dict(), "yield_pct": counts.yield_pct}


def lot_public(lot: Lot, runs: list[Run]) -> LotPublic:
    return LotPublic.model_validate({**_summary_dict(lot, svc.Counts.of(runs)),
                                     "runs": [run_summary(r) for r in runs]})


@router.get("", response_model=Page[LotSummary], dependencies=[require("viewer")])
def list_lots(session: SessionDep,
              job: Annotated[int | None, Query(ge=1, le=MAX_ID, description="job id")] = None,
              limit: Annotated[int, Query(ge=1, le=500)] = 50,
              offset: OffsetQuery = 0) -> Page[LotSummary]:
    """Lots, newest first, with their counts (``GET /lots/{id}`` has the runs)."""
    rows, total = svc.list_(session, job_id=job, limit=limit, offset=offset)
    counts = svc.counts(session, [r.id for r in rows])
    return Page(items=[LotSummary.model_validate(_summary_dict(r, counts[r.id]))
                       for r in rows], total=total, limit=limit, offset=offset)


@router.get("/{lot_id}", response_model=LotPublic, dependencies=[require("viewer")])
def get_lot(lot_id: IdPath, session: SessionDep) -> LotPublic:
    """The lot's runs (in the order of its serials), counts by outcome and yield."""
    lot = svc.get(session, lot_id)
    return lot_public(lot, svc.runs_of(session, lot_id))
