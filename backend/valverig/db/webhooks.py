"""Webhooks and their deliveries (issue 21): the outbox a dispatcher sends from.

Events are found, not pushed: :func:`scan` looks for runs and campaigns that ended since a
hook last looked and writes one delivery per (hook, event, subject) — a unique key, so two
dispatchers (two service processes of one lab) never make two. Nothing on a run's path
writes here: a webhook can never block or slow a run.
"""

from __future__ import annotations

from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import case, func, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from ..errors import Issue
from . import lots
from .errors import NotFoundError
from .models import (
    TERMINAL_STATUSES,
    Campaign,
    Device,
    Lot,
    LotRun,
    Rig,
    Run,
    Webhook,
    WebhookDelivery,
)

RUN_EVENTS = {"finished": "run.finished", "aborted": "run.aborted",
              "cancelled": "run.cancelled"}
CAMPAIGN_END = ("finished", "failed", "cancelled")
# a run's end is written by its worker's clock: look this far behind the last scan, so a
# run recorded a little late is still found (the unique key drops what was seen)
SKEW = timedelta(seconds=120)
SCAN_BATCH = 200
LOG_KEEP = 50


def create(session: Session, *, url: str, events: list[str], secret: str, description: str,
           created_by: str | None, now: datetime) -> Webhook:
    row = Webhook(url=url, events=sorted(set(events)), secret=secret, description=description,
                  created_by=created_by, created_at=now, scanned_to=now, active=True)
    session.add(row)
    session.flush()
    return row


def get(session: Session, webhook_id: int) -> Webhook:
    row = session.get(Webhook, webhook_id)
    if row is None:
        raise NotFoundError([Issue(("webhook_id",), f"no webhook {webhook_id}")], where="path")
    return row


def list_(session: Session, *, limit: int, offset: int) -> tuple[list[Webhook], int]:
    total = session.scalar(select(func.count()).select_from(Webhook)) or 0
    rows = list(session.scalars(select(Webhook).order_by(Webhook.id).limit(limit)
                                .offset(offset)))
    return rows, total


def deactivate(session: Session, webhook_id: int) -> Webhook:
    """Stop sending to the hook (its deliveries stay, for the record; pending ones fail)."""
    row = get(session, webhook_id)
    row.active = False
    session.execute(update(WebhookDelivery).where(WebhookDelivery.webhook_id == row.id,
                                                  WebhookDelivery.status == "pending")
                    .values(status="failed", last_error="the webhook was deleted"))
    return row


def deliveries(session: Session, webhook_id: int, *, status: str | None, limit: int,
               offset: int) -> tuple[list[WebhookDelivery], int]:
    get(session, webhook_id)
    q = select(WebhookDelivery).where(WebhookDelivery.webhook_id == webhook_id)
    if status is not None:
        q = q.where(WebhookDelivery.status == status)
    total = session.scalar(select(func.count()).select_from(q.subquery())) or 0
    rows = list(session.scalars(q.order_by(WebhookDelivery.id.desc()).limit(limit)
                                .offset(offset)))
    return rows, total


# finding events ------------------------------------------------------------------------------
def _run_payload(run: Run, rig: str, serial: str | None) -> dict[str, Any]:
    return {"id": run.id, "job_id": run.job_id, "rig": rig, "device_id": run.device_id,
            "serial": serial, "status": run.status, "verdict": run.verdict,
            "strategy": run.strategy, "operator": run.operator,
            "queued_at": run.queued_at.isoformat(),
            "started_at": run.started_at.isoformat() if run.started_at else None,
            "finished_at": run.finished_at.isoformat() if run.finished_at else None,
            "metrics": run.metrics, "criteria_results": run.criteria_results,
            "abort_reason": run.abort_reason, "path": f"/runs/{run.id}"}


def _campaign_payload(c: Campaign) -> dict[str, Any]:
    return {"id": c.id, "status": c.status, "units_done": c.units_done, "error": c.error,
            "created_by": c.created_by,
            "started_at": c.started_at.isoformat() if c.started_at else None,
            "finished_at": c.finished_at.isoformat() if c.finished_at else None,
            "path": f"/campaigns/{c.id}"}


def _ended(session: Session, since: datetime, until: datetime
           ) -> list[tuple[str, int, datetime, dict[str, Any]]]:
    """(event, subject id, when, payload) of every run and campaign that ended in
    [since, until]."""
    out: list[tuple[str, int, datetime, dict[str, Any]]] = []
    q = (select(Run, Rig.name, Device.serial).join(Rig, Rig.id == Run.rig_id)
         .join(Device, Device.id == Run.device_id)
         .where(Run.status.in_(tuple(RUN_EVENTS)), Run.finished_at.is_not(None),
                Run.finished_at >= since, Run.finished_at <= until)
         .order_by(Run.finished_at, Run.id).limit(SCAN_BATCH))
    for run, rig, serial in session.execute(q):
        out.append((RUN_EVENTS[run.status], run.id, run.finished_at,
                    _run_payload(run, rig, serial)))
    q2 = (select(Campaign).where(Campaign.status.in_(CAMPAIGN_END),
                                 Campaign.finished_at.is_not(None),
                                 Campaign.finished_at >= since, Campaign.finished_at <= until)
          .order_by(Campaign.finished_at, Campaign.id).limit(SCAN_BATCH))
    for c in session.scalars(q2):
        out.append(("campaign.finished", c.id, c.finished_at, _campaign_payload(c)))
    # a lot has ended when each of its runs has; it ended when the last one did
    ended_at = func.max(Run.finished_at)
    q3 = (select(LotRun.lot_id, ended_at).join(Run, Run.id == LotRun.run_id)
          .group_by(LotRun.lot_id)
          .having(func.sum(case((Run.status.in_(TERMINAL_STATUSES), 0), else_=1)) == 0,
                  ended_at >= since, ended_at <= until)
          .order_by(ended_at, LotRun.lot_id).limit(SCAN_BATCH))
    found = list(session.execute(q3))
    counts = lots.counts(session, [i for i, _ in found]) if found else {}
    by_id = {lot.id: lot for lot in session.scalars(
        select(Lot).where(Lot.id.in_([i for i, _ in found] or [-1])))}
    for lot_id, when in found:
        lot = by_id[lot_id]
        c = counts.get(lot.id, lots.Counts())
        out.append(("lot.finished", lot.id, when, {
            "id": lot.id, "name": lot.name, "job_id": lot.job_id, "rig": lot.rig.name,
            "size": lot.size, "counts": c.as_dict(), "yield_pct": c.yield_pct,
            "path": f"/lots/{lot.id}"}))
    return out


def scan(session: Session, *, now: datetime, retry_for_s: float) -> int:
    """Write the deliveries of every event that active hooks have not seen; how many."""
    made = 0
    hooks = list(session.scalars(select(Webhook).where(Webhook.active.is_(True))))
    for hook in hooks:
        since = hook.scanned_to - SKEW
        events = _ended(session, since, now)
        wanted = [e for e in events if e[0] in hook.events and e[2] >= hook.created_at]
        seen = set(session.execute(
            select(WebhookDelivery.event, WebhookDelivery.subject_id)
            .where(WebhookDelivery.webhook_id == hook.id,
                   WebhookDelivery.subject_id.in_([e[1] for e in wanted] or [-1]))).all())
        for event, subject, _when, payload in wanted:
            if (event, subject) in seen:
                continue
            try:
                with session.begin_nested():
                    session.add(WebhookDelivery(
                        webhook_id=hook.id, event=event, subject_id=subject,
                        payload=payload, status="pending", attempts=0, next_attempt_at=now,
                        expires_at=now + timedelta(seconds=retry_for_s), attempt_log=[],
                        created_at=now))
                made += 1
            except IntegrityError:
                pass  # another dispatcher wrote it first
        # a full batch: more may be waiting, look from the last one found next time
        full = len(events) >= SCAN_BATCH
        hook.scanned_to = max(hook.scanned_to, max(e[2] for e in events)) if full and events \
            else now
    return made


# sending ---------------------------------------------------------------------------------
def due(session: Session, *, now: datetime, limit: int) -> list[int]:
    """Pending deliveries whose next attempt is due, oldest first."""
    return list(session.scalars(
        select(WebhookDelivery.id).where(WebhookDelivery.status == "pending",
                                         WebhookDelivery.next_attempt_at <= now)
        .order_by(WebhookDelivery.next_attempt_at, WebhookDelivery.id).limit(limit)))


def claim(session: Session, delivery_id: int, *, now: datetime, hold_s: float
          ) -> tuple[WebhookDelivery, Webhook] | None:
    """Take one due delivery for an attempt (its next attempt moved ``hold_s`` on, so no
    other dispatcher takes it meanwhile); None: somebody else took it."""
    taken = session.execute(
        update(WebhookDelivery)
        .where(WebhookDelivery.id == delivery_id, WebhookDelivery.status == "pending",
               WebhookDelivery.next_attempt_at <= now)
        .values(next_attempt_at=now + timedelta(seconds=hold_s))
        .execution_options(synchronize_session=False)).rowcount
    if taken != 1:
        return None
    d = session.get(WebhookDelivery, delivery_id)
    assert d is not None
    session.refresh(d)
    return d, session.get(Webhook, d.webhook_id)  # type: ignore[return-value]


def record_attempt(session: Session, delivery: WebhookDelivery, *, now: datetime,
                   status_code: int | None, error: str | None, duration_ms: float,
                   retry_first_s: float) -> None:
    """One attempt's outcome; a failed one is retried after ``retry_first_s`` × 2^n (at
    most 15 min apart) until the delivery expires."""
    delivery.attempts += 1
    delivery.last_status_code = status_code
    delivery.last_error = error
    delivery.attempt_log = [*delivery.attempt_log, {
        "at": now.isoformat(), "status_code": status_code, "error": error,
        "duration_ms": round(duration_ms, 1)}][-LOG_KEEP:]
    if error is None and status_code is not None and 200 <= status_code < 300:
        delivery.status = "delivered"
        delivery.delivered_at = now
        return
    wait = min(retry_first_s * 2 ** (delivery.attempts - 1), 900.0)
    nxt = now + timedelta(seconds=wait)
    if nxt > delivery.expires_at:
        delivery.status = "failed"
    else:
        delivery.next_attempt_at = nxt
