"""GET /stats/runs (issue 19, item 6) against SQLite and PostgreSQL: on a generated archive
it equals an aggregation computed here from GET /runs, for every group_by and bucket, in UTC
and in a zone with daylight saving; the archive's filters narrow it; its CSV says the same;
every bad parameter is a 422 naming it."""

from __future__ import annotations

import csv
import io
import math
import random
from collections import defaultdict
from datetime import UTC, datetime, timedelta
from zoneinfo import ZoneInfo

import pytest

from helpers.api_builders import device_body, profile_body
from valverig.db.models import RUN_STATUSES, Rig, Run
from valverig.db.session import transaction

STATS = "/api/v1/stats/runs"
GROUPS = ("device_model", "profile", "job", "rig", "operator", "serial")
STATUSES = ("queued", "running", "finished", "aborted", "cancelled")
VERDICTS = ("pass", "marginal", "fail")
# the archive spans a daylight-saving change of Europe/Berlin (2026-03-29 and 2026-10-25)
START = datetime(2026, 3, 1, 5, 30, tzinfo=UTC)
SPAN_DAYS = 75


def _p95(values: list[float]) -> float | None:
    if not values:
        return None
    v = sorted(values)
    pos = 0.95 * (len(v) - 1)
    lo = math.floor(pos)
    return v[lo] if lo + 1 >= len(v) else v[lo] + (pos - lo) * (v[lo + 1] - v[lo])


def _bucket(t: datetime, bucket: str | None, tz: ZoneInfo, since: datetime) -> datetime:
    if bucket is None:
        return since
    d = t.astimezone(tz).date()
    if bucket == "week":
        d -= timedelta(days=d.weekday())
    elif bucket == "month":
        d = d.replace(day=1)
    return datetime(d.year, d.month, d.day, tzinfo=tz).astimezone(UTC)


@pytest.fixture()
def archive(client, db):
    """Runs of 3 devices (2 models), a profile in 2 versions and another profile, 3 jobs, 2
    rigs, 3 operators and none, every status, over 75 days; some finished runs without a
    verdict, an aborted one with partial metrics, one whose metrics hold no number."""
    devices = [client.post("/api/v1/devices", json=device_body(f"ST-{k}", model=m)).json()["id"]
               for k, m in enumerate(("SY-A", "SY-A", "SY-B"))]
    p1 = client.post("/api/v1/profiles", json=profile_body("stats-valve")).json()
    p1b = client.put(f"/api/v1/profiles/{p1['id']}",
                     json={k: v for k, v in profile_body("stats-valve").items() if k != "name"})
    assert p1b.status_code == 201, p1b.text
    p2 = client.post("/api/v1/profiles", json=profile_body("other-valve")).json()
    jobs = []
    for k, (prof, dev) in enumerate(((p1["id"], devices[0]), (p1b.json()["id"], devices[1]),
                                     (p2["id"], devices[2]))):
        r = client.post("/api/v1/jobs", json={
            "name": f"stats job {k}", "profile_id": prof, "device_id": dev,
            "strategy": "pressure_limitation", "sequence": [{"type": "stroke"}],
            "criteria": {}})
        assert r.status_code == 201, r.text
        jobs.append(r.json())
    assert client.put("/api/v1/rigs/rig-b", json={}).status_code in (200, 201)
    template = client.post(f"/api/v1/jobs/{jobs[0]['id']}/runs", json={"rig": "sim-1"}).json()
    rng = random.Random(19)
    with transaction(db.sessionmaker) as s:
        t = s.get(Run, template["id"])
        rigs = {r.name: r.id for r in s.query(Rig)}
        base = {c: getattr(t, c) for c in ("strategy", "software_version",
                                           "expected_duration_s", "snapshot")}
        for _ in range(260):
            job = rng.choice(jobs)
            status = rng.choices(STATUSES, weights=(1, 1, 14, 3, 2))[0]
            verdict = rng.choices((*VERDICTS, None), weights=(6, 2, 2, 1))[0] \
                if status == "finished" else None
            q = START + timedelta(seconds=rng.uniform(0, SPAN_DAYS * 86400))
            rms = round(rng.lognormvariate(0.3, 0.6), 6)
            metrics = None
            if status == "finished" or (status == "aborted" and rng.random() < 0.5):
                metrics = {"torque_rms_error_pct": rms, "torque_peak_error_pct": 5.0}
            s.add(Run(**base, job_id=job["id"], profile_id=job["profile_id"],
                      device_id=job["device_id"], rig_id=rigs[rng.choice(("sim-1", "rig-b"))],
                      status=status, verdict=verdict, queued_at=q,
                      operator=rng.choice(("ann", "bob", "cy", None)), metrics=metrics))
        # metrics whose RMS error is no number: stored (never a failed write), not counted
        s.add(Run(**base, job_id=jobs[2]["id"], profile_id=jobs[2]["profile_id"],
                  device_id=jobs[2]["device_id"], rig_id=rigs["sim-1"], status="finished",
                  verdict="pass", queued_at=START + timedelta(days=3), operator="ann",
                  metrics={"torque_rms_error_pct": "n/a"}))
    # the template run itself (queued now) is outside the period the tests ask for
    return {"since": START.isoformat(), "until": (START + timedelta(days=SPAN_DAYS)).isoformat()}


def _runs(client, **params) -> list[dict]:
    out, offset = [], 0
    while True:
        page = client.get("/api/v1/runs", params={**params, "limit": 500,
                                                  "offset": offset}).json()
        out += page["items"]
        offset += 500
        if offset >= page["total"]:
            return out


def _expected(client, runs: list[dict], group_by: str | None, bucket: str | None,
              tz: ZoneInfo, since: datetime) -> dict:
    dev = {d["id"]: d for d in client.get("/api/v1/devices", params={"limit": 500}).json()["items"]}
    prof = {p["id"]: p for p in client.get("/api/v1/profiles", params={
        "limit": 500, "latest": False}).json()["items"]}
    job = {j["id"]: j for j in client.get("/api/v1/jobs", params={"limit": 500}).json()["items"]}
    rig = {r["name"]: r for r in client.get("/api/v1/rigs").json()["items"]}

    def group(r: dict) -> tuple[str | None, int | None]:
        return {None: (None, None),
                "device_model": (dev[r["device_id"]]["model"], None),
                "profile": (prof[r["profile_id"]]["name"], None),
                "job": (job[r["job_id"]]["name"], r["job_id"]),
                "rig": (r["rig"], rig[r["rig"]]["id"]),
                "operator": (r["operator"], None),
                "serial": (dev[r["device_id"]]["serial"], r["device_id"])}[group_by]

    cells: dict = defaultdict(list)
    for r in runs:
        key = (*group(r), _bucket(datetime.fromisoformat(r["queued_at"]), bucket, tz, since))
        cells[key].append(r)
    out = {}
    for key, rs in cells.items():
        st = {s: sum(r["status"] == s for r in rs) for s in RUN_STATUSES}
        fin = [r for r in rs if r["status"] == "finished"]
        vd = {v: sum(r["verdict"] == v for r in fin) for v in VERDICTS}
        rms = [r["metrics"]["torque_rms_error_pct"] for r in fin
               if r["metrics"] and isinstance(r["metrics"].get("torque_rms_error_pct"), float)]
        judged = sum(vd.values())
        out[key] = {"runs": len(rs), "by_status": st, "by_verdict": vd,
                    "unjudged": sum(r["verdict"] is None for r in fin),
                    "pass_rate": vd["pass"] / judged if judged else None,
                    "rms_error_n": len(rms),
                    "rms_error_mean_pct": sum(rms) / len(rms) if rms else None,
                    "rms_error_p95_pct": _p95(rms), "rms_error_max_pct": max(rms, default=None)}
    return out


def _same(got: dict, want: dict) -> None:
    for k, w in want.items():
        g = got[k]
        if isinstance(w, float):
            assert g == pytest.approx(w, rel=1e-9), (k, g, w)
        else:
            assert g == w, (k, g, w)


@pytest.mark.parametrize("tz", ["UTC", "Europe/Berlin"])
def test_stats_equal_an_aggregation_of_the_archive(client, viewer_client, archive, tz):
    since = datetime.fromisoformat(archive["since"])
    runs = _runs(client, since=archive["since"], until=archive["until"])
    assert len(runs) == 261
    for group_by in (None, *GROUPS):
        for bucket in (None, "day", "week", "month"):
            params = {"since": archive["since"], "until": archive["until"], "tz": tz,
                      **({"group_by": group_by} if group_by else {}),
                      **({"bucket": bucket} if bucket else {})}
            r = viewer_client.get(STATS, params=params)
            assert r.status_code == 200, r.text
            body = r.json()
            assert (body["group_by"], body["bucket"], body["tz"]) == (group_by, bucket, tz)
            want = _expected(client, runs, group_by, bucket, ZoneInfo(tz), since)
            got = {(i["group"], i["group_id"], datetime.fromisoformat(i["bucket_start"])): i
                   for i in body["items"]}
            assert set(got) == set(want), (group_by, bucket, set(got) ^ set(want))
            for key, w in want.items():
                _same(got[key], w)
            assert sum(i["runs"] for i in body["items"]) == len(runs)
            # ordered by group label, then time
            keys = [((i["group"] or "").casefold(), i["group_id"] or 0, i["bucket_start"])
                    for i in body["items"] if i["group"] is not None]
            assert keys == sorted(keys)


def test_stats_buckets_follow_the_zone_and_the_period(client, archive):
    body = client.get(STATS, params={"since": archive["since"], "until": archive["until"],
                                     "bucket": "day", "tz": "Europe/Berlin"}).json()
    starts = [datetime.fromisoformat(i["bucket_start"]) for i in body["items"]]
    local = [s.astimezone(ZoneInfo("Europe/Berlin")) for s in starts]
    assert all((t.hour, t.minute) == (0, 0) for t in local)  # local midnights
    # the day of the change to summer time lasts 23 hours
    change = next(i for i in body["items"] if i["bucket_start"].startswith("2026-03-28T23"))
    end = datetime.fromisoformat(change["bucket_end"])
    assert end - datetime.fromisoformat(change["bucket_start"]) == timedelta(hours=23)
    # the first bucket starts at or before since; a bucket only counts runs in the period
    assert starts[0] <= datetime.fromisoformat(archive["since"])
    weeks = client.get(STATS, params={**archive, "bucket": "week"}).json()["items"]
    assert all(datetime.fromisoformat(i["bucket_start"]).weekday() == 0 for i in weeks)


def test_stats_take_the_archives_filters(client, archive):
    runs = _runs(client, **archive, status="finished,aborted", rig="rig-b")
    body = client.get(STATS, params={**archive, "status": "finished,aborted", "rig": "rig-b",
                                     "group_by": "serial"}).json()
    assert sum(i["runs"] for i in body["items"]) == len(runs) > 0
    assert all(i["by_status"]["queued"] == 0 for i in body["items"])
    one = next(d["id"] for d in client.get("/api/v1/devices", params={"limit": 500}).json()[
        "items"] if d["serial"] == "ST-0")
    body = client.get(STATS, params={**archive, "device": one}).json()
    assert body["items"][0]["runs"] == len(_runs(client, **archive, device=one))


def test_stats_default_period_is_the_whole_archive_until_now(client, archive):
    before = datetime.now(UTC)
    body = client.get(STATS).json()
    runs = _runs(client)
    first = min(datetime.fromisoformat(r["queued_at"]) for r in runs)
    assert datetime.fromisoformat(body["since"]) == first
    assert datetime.fromisoformat(body["until"]) >= before
    assert body["items"][0]["runs"] == len(runs)  # the template run, queued now, too


def test_stats_csv_says_what_the_json_says(client, viewer_client, archive):
    params = {**archive, "group_by": "device_model", "bucket": "month"}
    body = client.get(STATS, params=params).json()
    r = viewer_client.get(f"{STATS}.csv", params=params)
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("text/csv")
    assert "run-stats-device_model-month.csv" in r.headers["content-disposition"]
    rows = list(csv.DictReader(io.StringIO(r.text)))
    assert len(rows) == len(body["items"])
    for row, item in zip(rows, body["items"], strict=True):
        assert row["group"] == item["group"] and row["bucket_start"] == item["bucket_start"]
        assert int(row["runs"]) == item["runs"]
        assert int(row["status_aborted"]) == item["by_status"]["aborted"]
        assert int(row["verdict_fail"]) == item["by_verdict"]["fail"]
        if item["rms_error_p95_pct"] is None:
            assert row["rms_error_p95_pct"] == ""
        else:
            assert float(row["rms_error_p95_pct"]) == item["rms_error_p95_pct"]


def test_stats_of_an_empty_period(client, archive):
    body = client.get(STATS, params={"since": "2020-01-01T00:00:00Z",
                                     "until": "2020-02-01T00:00:00Z", "bucket": "day",
                                     "group_by": "rig"}).json()
    assert body["items"] == []


@pytest.mark.parametrize(("params", "field", "words"), [
    ({"group_by": "colour"}, "group_by", "device_model"),
    ({"bucket": "year"}, "bucket", "day"),
    ({"tz": "Mars/Olympus_Mons"}, "tz", "unknown time zone"),
    ({"tz": "../../etc/passwd"}, "tz", "unknown time zone"),
    ({"since": "2026-01-01"}, "since", "offset"),
    ({"since": "2026-02-01T00:00:00Z", "until": "2026-01-01T00:00:00Z"}, "since", "later"),
    ({"since": "2020-01-01T00:00:00Z", "until": "2026-01-01T00:00:00Z", "bucket": "day"},
     "bucket", "week or month"),
    ({"status": "done"}, "status", "not one of"),
    ({"device": 0}, "device", ""),
])
def test_bad_parameters_are_422_naming_them(client, params, field, words):
    r = client.get(STATS, params=params)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert any(d["loc"] == ["query", field] and words in d["msg"] for d in detail), detail
    assert client.get(f"{STATS}.csv", params=params).status_code == 422


def test_stats_need_a_signed_in_user(anon_client):
    assert anon_client.get(STATS).status_code == 401
    assert anon_client.get(f"{STATS}.csv").status_code == 401
