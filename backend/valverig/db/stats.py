"""Manager statistics of the archive (``GET /stats/runs``), aggregated in the database.

The runs of a period are grouped (by device model, profile name, job, rig, operator or
device serial) and cut into calendar buckets (day, week from Monday, month) of a time zone;
one statement counts and measures every (group, bucket) from ``ix_runs_stats`` (migration
0009), which holds each column it reads in queue order: a period is one range of that index.

What each figure counts, per group and bucket (``queued_at`` decides the bucket):

- ``runs``: every run, whatever its status; ``by_status`` splits them;
- ``by_verdict``: the finished runs with criteria by verdict; ``unjudged``: finished without
  a verdict (a job without criteria);
- ``pass_rate``: pass / (pass + marginal + fail), a fraction 0-1 of the *judged* runs. An
  aborted or cancelled run is counted (``runs``, ``by_status``) but not judged: it is in no
  verdict and not in the pass rate;
- ``rms_error_*``: the torque-tracking RMS error (``metrics.torque_rms_error_pct``) of the
  *finished* runs that have one: count, mean, 95th percentile (linear interpolation between
  the two nearest ranks, as PostgreSQL's ``percentile_cont`` and numpy's default), maximum.
  An aborted run's partial metrics are not used.

The bucket boundaries are computed here (``zoneinfo``: a day of a daylight-saving change
lasts 23 or 25 hours) and joined to the runs as a small table, so both databases cut the same
way. The 95th percentile is PostgreSQL's ordered-set aggregate; SQLite has none, and gets an
aggregate of ours registered on its connection (:class:`_Percentile`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from typing import Any, Literal
from zoneinfo import ZoneInfo

from sqlalchemy import (
    ColumnElement,
    DateTime,
    Integer,
    String,
    and_,
    case,
    column,
    func,
    select,
    text,
)
from sqlalchemy.orm import Session

from valverig.errors import Issue

from .errors import InvalidError
from .models import RUN_STATUSES, VERDICTS, Device, DeviceModel, Job, Profile, Rig, Run, utcnow
from .runs import RunFilter, operator_condition, unit_conditions

GroupBy = Literal["device_model", "profile", "job", "rig", "operator", "serial"]
Bucket = Literal["day", "week", "month"]
GROUP_BYS: tuple[str, ...] = ("device_model", "profile", "job", "rig", "operator", "serial")
BUCKETS: tuple[str, ...] = ("day", "week", "month")
MAX_BUCKETS = 1000
PERCENTILE = 0.95
STATS_INDEX = "ix_runs_stats"
_SQLITE_TIME = "%Y-%m-%d %H:%M:%S.%f"  # how SQLAlchemy stores a DateTime on SQLite (UTC)


@dataclass
class StatsItem:
    group: str | None
    group_id: int | None
    bucket_start: datetime
    bucket_end: datetime
    runs: int
    by_status: dict[str, int]
    by_verdict: dict[str, int]
    unjudged: int
    pass_rate: float | None
    rms_error_n: int
    rms_error_mean_pct: float | None
    rms_error_p95_pct: float | None
    rms_error_max_pct: float | None

    def to_json(self) -> dict[str, Any]:
        """As ``GET /stats/runs`` answers it (times ISO 8601 in UTC)."""
        return {"group": self.group, "group_id": self.group_id,
                "bucket_start": self.bucket_start.astimezone(UTC).isoformat(),
                "bucket_end": self.bucket_end.astimezone(UTC).isoformat(), "runs": self.runs,
                "by_status": self.by_status, "by_verdict": self.by_verdict,
                "unjudged": self.unjudged, "pass_rate": self.pass_rate,
                "rms_error_n": self.rms_error_n, "rms_error_mean_pct": self.rms_error_mean_pct,
                "rms_error_p95_pct": self.rms_error_p95_pct,
                "rms_error_max_pct": self.rms_error_max_pct}


@dataclass
class RunStats:
    group_by: str | None
    bucket: str | None
    tz: str
    since: datetime
    until: datetime
    items: list[StatsItem] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {"group_by": self.group_by, "bucket": self.bucket, "tz": self.tz,
                "since": self.since.astimezone(UTC).isoformat(),
                "until": self.until.astimezone(UTC).isoformat(),
                "items": [i.to_json() for i in self.items]}


# --- buckets ------------------------------------------------------------------------------

def zone(name: str) -> ZoneInfo:
    """The IANA time zone ``name``; 422 on ``tz`` for one that does not exist."""
    try:
        return ZoneInfo(name)
    except (ValueError, OSError, KeyError) as err:  # malformed, or no such zone
        raise InvalidError([Issue(("tz",), f"unknown time zone {name!r}: give an IANA name such "
                                  "as UTC, Europe/Berlin or America/New_York")],
                           where="query") from err


def _floor(t: datetime, bucket: str, tz: ZoneInfo) -> datetime:
    local = t.astimezone(tz)
    if bucket == "day":
        start = local.replace(hour=0, minute=0, second=0, microsecond=0)
    elif bucket == "week":
        start = (local - timedelta(days=local.weekday())).replace(hour=0, minute=0, second=0,
                                                                   microsecond=0)
    else:
        start = local.replace(day=1, hour=0, minute=0, second=0, microsecond=0)
    # a wall-clock midnight of the zone, as an instant (fold 0: the first, if it repeats)
    return start.replace(tzinfo=None).replace(tzinfo=tz).astimezone(UTC)


def _next(start: datetime, bucket: str, tz: ZoneInfo) -> datetime:
    local = start.astimezone(tz).replace(tzinfo=None)
    if bucket == "day":
        nxt = local + timedelta(days=1)
    elif bucket == "week":
        nxt = local + timedelta(days=7)
    else:
        nxt = (local.replace(day=1) + timedelta(days=32)).replace(day=1)
    return nxt.replace(hour=0, minute=0, second=0, microsecond=0, tzinfo=tz).astimezone(UTC)


def buckets(since: datetime, until: datetime, bucket: str | None, tz: ZoneInfo
            ) -> list[tuple[datetime, datetime]]:
    """The buckets that cover [since, until): calendar days, weeks (Monday) or months of
    ``tz``, each (start, end) in UTC; the first starts at or before ``since``. Without a
    bucket, the period itself. 422 on ``bucket`` beyond :data:`MAX_BUCKETS`."""
    if bucket is None:
        return [(since, until)]
    out: list[tuple[datetime, datetime]] = []
    start = _floor(since, bucket, tz)
    while start < until:
        end = _next(start, bucket, tz)
        out.append((start, end))
        if len(out) > MAX_BUCKETS:
            longer = {"day": "week or month", "week": "month"}.get(bucket, "a shorter period")
            raise InvalidError([Issue(("bucket",), (
                f"{since.isoformat()} to {until.isoformat()} is more than {MAX_BUCKETS} "
                f"{bucket} buckets; choose {longer}, or a later since / earlier until"))],
                where="query", type="too_many_buckets", ctx={"max_buckets": MAX_BUCKETS})
        start = end
    return out


def _bucket_table(session: Session, spans: list[tuple[datetime, datetime]]):
    """The buckets as a relation (k, t0, t1), k counting from 1, that the runs are joined to
    by range: queued_at in [t0, t1)."""
    if session.get_bind().dialect.name == "postgresql":
        return text(
            "SELECT b.k::integer AS k, b.t0, b.t1 FROM unnest(CAST(:t0s AS timestamptz[]), "
            "CAST(:t1s AS timestamptz[])) WITH ORDINALITY AS b(t0, t1, k)"
        ).bindparams(t0s=[a for a, _ in spans], t1s=[b for _, b in spans]).columns(
            column("k", Integer), column("t0", DateTime(timezone=True)),
            column("t1", DateTime(timezone=True))).subquery("b")
    # SQLite: a JSON array of [start, end] in the stored text form, which compares as time
    pairs = json.dumps([[a.astimezone(UTC).strftime(_SQLITE_TIME),
                         b.astimezone(UTC).strftime(_SQLITE_TIME)] for a, b in spans])
    return text(
        "SELECT CAST(key AS INTEGER) + 1 AS k, json_extract(value, '$[0]') AS t0, "
        "json_extract(value, '$[1]') AS t1 FROM json_each(:pairs)"
    ).bindparams(pairs=pairs).columns(column("k", Integer), column("t0", String),
                                      column("t1", String)).subquery("b")


# --- the percentile on SQLite --------------------------------------------------------------

class _Percentile:
    """``vr_percentile(q, x)``: the q-quantile of the non-null x, interpolated linearly
    between the two nearest ranks (PostgreSQL's ``percentile_cont``)."""

    def __init__(self) -> None:
        self.q = PERCENTILE
        self.values: list[float] = []

    def step(self, q: float, x: float | None) -> None:
        self.q = q
        if x is not None:
            self.values.append(x)

    def finalize(self) -> float | None:
        return percentile_cont(self.values, self.q)


def percentile_cont(values: list[float], q: float) -> float | None:
    """The q-quantile of ``values``, interpolated between the two nearest ranks; None for
    none (what ``rms_error_p95_pct`` means, also for checking it)."""
    if not values:
        return None
    v = sorted(values)
    pos = q * (len(v) - 1)
    lo = math.floor(pos)
    if lo + 1 >= len(v):
        return v[-1]
    return v[lo] + (pos - lo) * (v[lo + 1] - v[lo])


def _register_sqlite(session: Session) -> None:
    raw = session.connection().connection.driver_connection
    raw.create_aggregate("vr_percentile", 2, _Percentile)  # type: ignore[union-attr]


# --- the statement -------------------------------------------------------------------------

# id: the lot filter's (SQLite's rowid, in every index; PostgreSQL prunes it unless used)
_COLUMNS = ("id", "queued_at", "status", "verdict", "device_id", "profile_id", "job_id",
            "rig_id", "operator", "torque_rms_error_pct")


def _runs_indexed(dialect: str):
    """The runs, only the columns of ``ix_runs_stats``, read from it. SQLite is told so
    (INDEXED BY): its planner would read them by ix_runs_queued_at and parse every run's
    metrics for the generated column. The period comes from the join with the buckets,
    whose bounds are the only range on queued_at (one range scan of the index per bucket)."""
    hint = f" INDEXED BY {STATS_INDEX}" if dialect == "sqlite" else ""
    types = {c: Run.__table__.c[c].type for c in _COLUMNS}
    return text(f"SELECT {', '.join(_COLUMNS)} FROM runs{hint}").columns(
        *[column(c, t) for c, t in types.items()]).subquery("r")


def _first_of_name(model: Any, name: Any, alias: str):
    """(id, the lowest id of the rows with the same name) of a small table: groups by name
    (a device model, a profile's versions) keyed by an integer, which sorts far faster than
    text under a locale's collation."""
    first = select(name.label("name"), func.min(model.id).label("first_id")).group_by(name
                                                                                   ).subquery()
    return select(model.id.label("id"), first.c.first_id).join(
        first, first.c.name == name).subquery(alias)


def _units_by_model_name():
    """(a unit's id, the lowest id of the units whose model has the same name): the runs
    grouped by model name, keyed by an integer (as :func:`_first_of_name`)."""
    names = select(Device.id.label("id"), DeviceModel.model.label("name")).join(
        DeviceModel, DeviceModel.id == Device.device_model_id).subquery("un")
    first = select(names.c.name, func.min(names.c.id).label("first_id")).group_by(
        names.c.name).subquery()
    return select(names.c.id, first.c.first_id).join(
        first, first.c.name == names.c.name).subquery("gm")


def _group_key(group_by: str | None, r: Any, dialect: str
               ) -> tuple[ColumnElement[Any] | None, Any]:
    """(SQL group key, (relation, its join condition) or None)."""
    if group_by == "device_model":
        m = _units_by_model_name()
        return m.c.first_id, (m, m.c.id == r.c.device_id)
    if group_by == "profile":
        m = _first_of_name(Profile, Profile.name, "gp")
        return m.c.first_id, (m, m.c.id == r.c.profile_id)
    if group_by == "operator":
        # byte order: the grouping's sort need not follow the locale's
        op = r.c.operator.collate("C") if dialect == "postgresql" else r.c.operator
        return op, None
    return {None: None, "job": r.c.job_id, "rig": r.c.rig_id,
            "serial": r.c.device_id}[group_by], None


def _labels(session: Session, group_by: str | None, keys: set[Any]
            ) -> dict[Any, tuple[str | None, int | None]]:
    """Each group key's (label, id): a job's name, a rig's name, a device's serial; the model
    and the profile name of the row a group is keyed by."""
    ids = {k for k in keys if k is not None}
    if group_by in ("job", "rig", "serial", "device_model", "profile") and ids:
        if group_by == "device_model":  # keyed by a unit: its model's name
            names = dict(session.execute(
                select(Device.id, DeviceModel.model).join(
                    DeviceModel, DeviceModel.id == Device.device_model_id)
                .where(Device.id.in_(ids))).all())
        else:
            model, name = {"job": (Job, Job.name), "rig": (Rig, Rig.name),
                           "serial": (Device, Device.serial),
                           "profile": (Profile, Profile.name)}[group_by]
            names = dict(session.execute(select(model.id, name).where(model.id.in_(ids))).all())
        keep_id = group_by in ("job", "rig", "serial")
        return {k: (names.get(k, f"{group_by} {k}"), k if keep_id else None) for k in ids}
    return {k: (k, None) for k in keys}


def _conditions(f: RunFilter, r: Any) -> list[ColumnElement[bool]]:
    """The archive's filters (but the period) on the runs ``r``."""
    conds: list[ColumnElement[bool]] = []
    if f.status:
        conds.append(r.c.status.in_(f.status))
    if f.verdict:
        conds.append(r.c.verdict.in_(f.verdict))
    if f.device is not None:
        conds.append(r.c.device_id == f.device)
    if f.profile is not None:
        conds.append(r.c.profile_id == f.profile)
    if f.profile_name is not None:
        conds.append(r.c.profile_id.in_(select(Profile.id)
                                        .where(Profile.name == f.profile_name)))
    if f.job is not None:
        conds.append(r.c.job_id == f.job)
    if f.rig is not None:
        conds.append(r.c.rig_id.in_(select(Rig.id).where(Rig.name == f.rig)))
    if f.operator:
        conds.append(operator_condition(f.operator, r.c.operator))
    if f.serial is not None or f.lot is not None:
        conds.extend(unit_conditions(f, r.c.device_id, r.c.id))
    return conds


def period(session: Session, f: RunFilter) -> tuple[datetime, datetime]:
    """[since, until) of the statistics: as given; without ``until`` now, without ``since``
    the first queued run (or ``until`` for an empty archive)."""
    until = f.until or utcnow()
    since = f.since
    if since is None:
        first = session.scalar(select(func.min(Run.queued_at)))
        since = min(first, until) if first is not None else until
    return since, until


def run_stats(session: Session, *, filters: RunFilter, group_by: str | None = None,
              bucket: str | None = None, tz: str = "UTC") -> RunStats:
    """The statistics of the runs matching ``filters`` (the archive's), per group and bucket;
    only (group, bucket) pairs with runs appear, ordered by group label then time."""
    zone_ = zone(tz)
    since, until = period(session, filters)
    try:
        spans = buckets(since, until, bucket, zone_)
    except (OverflowError, ValueError) as err:  # a bucket edge beyond the years 1 to 9999
        raise InvalidError([Issue(("since",), f"the {bucket} buckets of {since.isoformat()} to "
                                  f"{until.isoformat()} in {tz} reach beyond the years 1 to "
                                  "9999")], where="query") from err
    out = RunStats(group_by=group_by, bucket=bucket, tz=tz, since=since, until=until)
    if since >= until:
        return out
    dialect = session.get_bind().dialect.name
    # the buckets clipped to the period: the first and last may be partial
    b = _bucket_table(session, [(max(t0, since), min(t1, until)) for t0, t1 in spans])
    r = _runs_indexed(dialect)
    key, joined = _group_key(group_by, r, dialect)
    finished = r.c.status == "finished"
    rms = case((finished, r.c.torque_rms_error_pct))
    if dialect == "postgresql":
        p95 = func.percentile_cont(PERCENTILE).within_group(rms)
    else:
        _register_sqlite(session)
        p95 = func.vr_percentile(PERCENTILE, rms)
    cols: list[Any] = [b.c.k.label("k"), func.count().label("runs")]
    cols += [func.count().filter(r.c.status == s).label(f"status_{s}") for s in RUN_STATUSES]
    cols += [func.count().filter(and_(finished, r.c.verdict == v)).label(f"verdict_{v}")
             for v in VERDICTS]
    cols += [func.count().filter(and_(finished, r.c.verdict.is_(None))).label("unjudged"),
             func.count(rms).label("rms_n"), func.avg(rms).label("rms_mean"),
             p95.label("rms_p95"), func.max(rms).label("rms_max")]
    if key is not None:
        cols.insert(0, key.label("g"))
    src = b.join(r, and_(r.c.queued_at >= b.c.t0, r.c.queued_at < b.c.t1))
    if joined is not None:
        src = src.join(*joined)
    stmt = (select(*cols).select_from(src).where(*_conditions(filters, r))
            .group_by(*([key] if key is not None else []), b.c.k))
    if dialect == "postgresql":
        # a statement of a few hundred milliseconds at most: compiling it (JIT) costs more
        # than it saves, and the percentile's sort wants memory rather than a temp file
        session.execute(text("SET LOCAL jit = off"))
        session.execute(text("SET LOCAL work_mem = '64MB'"))
    rows = [tuple(r) for r in session.execute(stmt).all()]
    if key is None:
        rows = [(None, *row) for row in rows]
    labels = _labels(session, group_by, {row[0] for row in rows}) if key is not None else {}
    ns, nv = len(RUN_STATUSES), len(VERDICTS)
    for g, k, n, *counts in rows:
        by_status = dict(zip(RUN_STATUSES, counts[:ns], strict=True))
        by_verdict = dict(zip(VERDICTS, counts[ns:ns + nv], strict=True))
        unjudged, n_rms, mean, p95, top = counts[ns + nv:]
        label, gid = labels.get(g, (None, None))
        t0, t1 = spans[k - 1]
        judged = sum(by_verdict.values())
        out.items.append(StatsItem(
            group=label, group_id=gid, bucket_start=t0, bucket_end=t1, runs=n,
            by_status=by_status, by_verdict=by_verdict, unjudged=unjudged,
            pass_rate=by_verdict["pass"] / judged if judged else None, rms_error_n=n_rms,
            rms_error_mean_pct=_num(mean) if n_rms else None,
            rms_error_p95_pct=_num(p95) if n_rms else None,
            rms_error_max_pct=_num(top) if n_rms else None))
    order = {lab: i for i, lab in enumerate(sorted(
        {i.group for i in out.items if i.group is not None}, key=lambda x: (x.casefold(), x)))}
    out.items.sort(key=lambda i: (i.group is None, order.get(i.group, 0), i.group_id or 0,
                                  i.bucket_start))
    return out


def _num(v: Any) -> float | None:
    return None if v is None else float(v)


CSV_COLUMNS = ("group", "group_id", "bucket_start", "bucket_end", "runs",
               *[f"status_{s}" for s in RUN_STATUSES], *[f"verdict_{v}" for v in VERDICTS],
               "unjudged", "pass_rate", "rms_error_n", "rms_error_mean_pct",
               "rms_error_p95_pct", "rms_error_max_pct")


def csv_row(item: StatsItem) -> list[object]:
    """One item as a CSV row in :data:`CSV_COLUMNS` order (times ISO 8601 in UTC)."""
    return [item.group, item.group_id, item.bucket_start.isoformat(),
            item.bucket_end.isoformat(), item.runs,
            *[item.by_status[s] for s in RUN_STATUSES],
            *[item.by_verdict[v] for v in VERDICTS], item.unjudged,
            _csv_num(item.pass_rate), item.rms_error_n, _csv_num(item.rms_error_mean_pct),
            _csv_num(item.rms_error_p95_pct), _csv_num(item.rms_error_max_pct)]


def _csv_num(v: float | None) -> str:
    return "" if v is None else repr(v)

