"""Robustness campaigns as a service feature (issue 8), two figures:

1. service vs CLI: a default campaign of ~1000 runs (56 samples per row and strategy, both
   strategies, all eight rows: 998 full-model runs) POSTed to a running ``valverig serve
   --no-worker`` and computed by one ``valverig worker --campaigns`` process (local
   executor, one thread per core), timed from the POST until the API reports it finished;
   against ``valverig robustness --samples 56 --json`` (the CLI, same batch, same seed), timed
   as a command. Goal: the service within 20 % of the CLI. The two must give the same
   verdicts and degradations (checked).
2. Dask scaling: a ~2000-run default campaign (118 samples per row: 1990 runs) computed by a
   compute worker submitting its chunks to a ``distributed.LocalCluster`` of 2 worker
   processes (1 thread each) vs one of 1 process. Goal: speed-up >= 1.5, i.e. within 25 % of
   linear (efficiency T1 / (2 T2) >= 0.75).

    .venv/bin/python bench/bench_campaigns.py [--part service|dask|all] [--samples 56]
        [--dask-samples 118]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx

from _common import free_port, write

REPO = Path(__file__).resolve().parents[1]
PASSWORD = "bench-campaigns-password"




def _wait(pred, timeout: float, what: str, every: float = 0.25):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(every)
    raise SystemExit(f"timed out waiting for {what}")


def bench_service(samples: int, tmp: Path) -> list[dict]:
    env = {**os.environ, "VALVERIG_DATABASE_URL": f"sqlite:///{tmp / 'svc.db'}",
           "VALVERIG_ADMIN_PASSWORD": PASSWORD}
    env.pop("VALVERIG_DASK_SCHEDULER", None)
    port = free_port()
    vv = [sys.executable, "-m", "valverig.cli"]
    logs = {n: (tmp / f"{n}.log").open("wb") for n in ("serve", "worker")}
    serve = subprocess.Popen([*vv, "serve", "--no-worker", "--port", str(port)], env=env,
                             stdout=logs["serve"], stderr=subprocess.STDOUT)
    worker = None
    try:
        base = f"http://127.0.0.1:{port}/api/v1"

        def up() -> bool:
            try:
                return httpx.get(f"{base}/health", timeout=1).status_code == 200
            except httpx.HTTPError:
                return False

        _wait(up, 90, "the service")
        worker = subprocess.Popen([*vv, "worker", "--campaigns"], env=env,
                                  stdout=logs["worker"], stderr=subprocess.STDOUT)
        tok = httpx.post(f"{base}/auth/token", data={"username": "admin",
                                                     "password": PASSWORD}).json()
        c = httpx.Client(base_url=base, timeout=30,
                         headers={"Authorization": f"Bearer {tok['access_token']}"})
        time.sleep(3.0)  # the worker is up and polling, as in a running lab
        t0 = time.perf_counter()
        r = c.post("/campaigns", json={"samples_per_row": samples, "seed": 1})
        assert r.status_code == 201, r.text
        cid = r.json()["id"]
        runs = r.json()["progress"]["units_total"]
        # poll the list (status and progress, no results) as a dashboard would
        _wait(lambda: c.get("/campaigns").json()["items"][0]["status"] not in
              ("queued", "running"), 3600, "the campaign", every=0.5)
        t_service = time.perf_counter() - t0
        done = c.get(f"/campaigns/{cid}").json()
        assert done["status"] == "finished", done.get("error")
    finally:
        for p in (worker, serve):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(30)
                except subprocess.TimeoutExpired:
                    p.kill()
    print(f"  service: {runs} runs in {t_service:.1f} s", file=sys.stderr)
    t0 = time.perf_counter()
    cli = subprocess.run([*vv, "robustness", "--samples", str(samples), "--seed", "1",
                          "--json"], env=env, capture_output=True, text=True, check=True)
    t_cli = time.perf_counter() - t0
    print(f"  CLI: {t_cli:.1f} s", file=sys.stderr)
    study = json.loads(cli.stdout)
    same = True
    for a, b in zip(done["results"]["rows"], study["rows"], strict=True):
        for s in ("flow_control", "pressure_limitation"):
            same &= a[s]["verdict"] == b[s]["verdict"]
            same &= abs(a[s]["degradation_pct"] - b[s]["degradation_pct"]) < 1e-9
    ratio = t_service / t_cli
    return [
        {"figure": f"default campaign of {runs} runs ({samples} samples/row/strategy) through "
                   "the service (POST to finished, 1 compute worker)",
         "value": f"{t_service:.0f} s", "goal": "reported", "met": True, "wall_s": t_service},
        {"figure": "the same batch with the CLI (`valverig robustness`)",
         "value": f"{t_cli:.0f} s", "goal": "reported", "met": True, "wall_s": t_cli},
        {"figure": "service time / CLI time", "value": f"{ratio:.2f}", "goal": "<= 1.20",
         "met": ratio <= 1.20},
        {"figure": "service and CLI give the same verdicts and degradations",
         "value": "yes" if same else "NO", "goal": "identical", "met": same},
    ]


def _dask_run(url: str, samples: int, n_workers: int) -> tuple[float, int, dict]:
    from distributed import LocalCluster

    from valverig.db import campaigns as svc
    from valverig.db.session import make_engine, make_sessionmaker, transaction
    from valverig.services import campaign_setup
    from valverig.worker.campaigns import CampaignWorker, CampaignWorkerOptions
    from valverig.worker.executors import DaskExecutor

    engine = make_engine(url)
    factory = make_sessionmaker(engine)
    with LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                      host="127.0.0.1", dashboard_address=None) as cluster:
        ex = DaskExecutor(cluster.scheduler_address)
        # every Dask worker process loads the compiled loop once before the clock starts
        from valverig.physics.simulate import warm_up

        ex.client.run(warm_up)
        with transaction(factory) as s:
            cid = campaign_setup.create(
                s, name=f"dask x{n_workers}", profile_id=None, builtin=None, device_id=None,
                job_id=None, strategies=["flow_control", "pressure_limitation"],
                perturbations=None, samples_per_row=samples, seed=1, sequence=None,
                rig_name=None, rig_parameters=None, chunk_size=None, control_rate_hz=500.0,
                created_by="bench").id
        w = CampaignWorker(CampaignWorkerOptions(database_url=url, poll_s=0.05), executor=ex)
        t = threading.Thread(target=w.serve_forever, daemon=True)
        t0 = time.perf_counter()
        t.start()

        def finished():
            with factory() as s:
                return svc.get(s, cid).status != "running" and svc.get(s, cid).status != \
                    "queued"

        _wait(finished, 7200, f"the campaign on {n_workers} Dask workers", every=0.2)
        wall = time.perf_counter() - t0
        w.stop.set()
        t.join(30)
        with factory() as s:
            row = svc.get(s, cid, full=True)
            assert row.status == "finished", row.error
            units, total = svc.unit_results(s, cid), row.total_units
    engine.dispose()
    print(f"  dask x{n_workers}: {total} runs in {wall:.1f} s", file=sys.stderr)
    return wall, total, units


def bench_dask(samples: int, tmp: Path) -> list[dict]:
    from valverig.db import migrate
    from valverig.db.session import make_engine

    url = f"sqlite:///{tmp / 'dask.db'}"
    e = make_engine(url)
    migrate.upgrade(e)
    e.dispose()
    t2, n, u2 = _dask_run(url, samples, 2)
    t1, _, u1 = _dask_run(url, samples, 1)
    speedup = t1 / t2
    eff = speedup / 2
    return [
        {"figure": f"default campaign of {n} runs ({samples} samples/row/strategy) on a Dask "
                   "LocalCluster, 1 process", "value": f"{t1:.0f} s", "goal": "reported",
         "met": True, "wall_s": t1},
        {"figure": "the same on a 2-process Dask LocalCluster", "value": f"{t2:.0f} s",
         "goal": "reported", "met": True, "wall_s": t2},
        {"figure": "Dask scaling 1 -> 2 processes (speed-up; efficiency)",
         "value": f"x{speedup:.2f}; {100 * eff:.0f} %", "goal": ">= 75 % of linear",
         "met": eff >= 0.75},
        {"figure": "1 and 2 Dask processes give identical unit results",
         "value": "yes" if u1 == u2 else "NO", "goal": "identical", "met": u1 == u2},
    ]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--part", choices=("service", "dask", "all"), default="all")
    ap.add_argument("--samples", type=int, default=56)
    ap.add_argument("--dask-samples", type=int, default=118)
    a = ap.parse_args()
    rows: list[dict] = []
    out = Path(__file__).parent / "results" / "campaigns.json"
    previous = json.loads(out.read_text())["rows"] if out.exists() else []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if a.part in ("service", "all"):
            rows += bench_service(a.samples, tmp)
        else:
            rows += [r for r in previous if "Dask" not in r["figure"]]
        if a.part in ("dask", "all"):
            rows += bench_dask(a.dask_samples, tmp)
        else:
            rows += [r for r in previous if "Dask" in r["figure"]]
    write("campaigns", rows)


if __name__ == "__main__":
    main()
