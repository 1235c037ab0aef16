"""Issue 21: ``valverig run`` against a served app (lockstep, its embedded simulated rig):
the exit status is the verdict, JUnit XML lists each criterion, the OpenHTF-style record and
the run's files are written; every refusal is one line and exit 4 (3: not judged)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

from helpers.served import Served, serve
from valverig.api.schemas.jobs import JobCreate

pytestmark = pytest.mark.xdist_group("remote-run")

SHORT = [{"type": "ramp", "target_deg": 30.0}, {"type": "ramp", "target_deg": 0.0}]


@dataclass
class Lab:
    app: Served
    admin: httpx.Client
    token: str
    passing: int
    failing: int
    long: int


def _job_like(c: httpx.Client, base_id: int, **changes: object) -> int:
    """A new job: job ``base_id``'s writable fields with ``changes``."""
    base = c.get(f"/jobs/{base_id}").json()
    body = {k: base[k] for k in JobCreate.model_fields if k in base}
    body.update(changes)
    r = c.post("/jobs", json=body)
    assert r.status_code == 201, r.text
    return r.json()["id"]


@pytest.fixture(scope="module")
def lab(tmp_path_factory) -> Iterator[Lab]:
    tmp = tmp_path_factory.mktemp("remote-run")
    with serve(tmp, worker=True) as app:
        admin = httpx.Client(base_url=app.api, timeout=30,
                             headers={"Authorization": f"Bearer {app.admin_token()}"})
        passing = _job_like(admin, 1, name="short ramps", sequence=SHORT,
                            criteria={"metrics": {"torque_rms_error_pct": {"max": 50.0}}})
        failing = _job_like(admin, 1, name="impossible", sequence=SHORT,
                            criteria={"metrics": {"torque_rms_error_pct": {"max": 1e-6}}})
        long = _job_like(admin, 1, name="long hold",
                         sequence=[{"type": "hold", "duration_s": 600.0}])
        yield Lab(app, admin, app.token("technician", "ci-script"), passing, failing, long)
        admin.close()


def _run(lab: Lab, *args: str, token: str | None = None, timeout: float = 300
         ) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "VALVERIG_TOKEN": token if token is not None else lab.token}
    return subprocess.run([sys.executable, "-m", "valverig.cli", "run", *args], env=env,
                          capture_output=True, text=True, timeout=timeout)


def _cases(path: Path) -> dict[str, ET.Element]:
    root = ET.parse(path).getroot()
    assert root.tag == "testsuites"
    (suite,) = root.findall("testsuite")
    cases = {c.get("name"): c for c in suite.findall("testcase")}
    assert int(suite.get("tests")) == len(cases)
    assert int(suite.get("failures")) == sum(c.find("failure") is not None
                                             for c in cases.values())
    return cases


def test_a_passing_job_exits_0_with_junit_a_record_and_its_files(lab, tmp_path):
    out = _run(lab, "--server", lab.app.base, "--job", str(lab.passing), "--wait",
               "--junit", str(tmp_path / "r.xml"), "--json", str(tmp_path / "r.json"),
               "--download", str(tmp_path / "files"))
    assert out.returncode == 0, (out.stdout, out.stderr)
    (line,) = out.stdout.strip().splitlines()
    assert line.startswith("PASS run ") and "/runs/" in line
    run_id = int(line.split()[2])
    run = lab.admin.get(f"/runs/{run_id}").json()
    assert run["verdict"] == "pass"
    cases = _cases(tmp_path / "r.xml")
    assert set(cases) == {r["name"] for r in run["criteria_results"]}
    case = cases["torque_rms_error_pct"]
    props = {p.get("name"): p.get("value") for p in case.iter("property")}
    assert props["limit"] == "max 50.0" and props["unit"] == "%" and props["outcome"] == "pass"
    assert float(props["value"]) == pytest.approx(run["metrics"]["torque_rms_error_pct"])
    record = json.loads((tmp_path / "r.json").read_text())
    assert record["outcome"] == "PASS"
    assert record["dut_id"] == run["snapshot"]["device"]["serial"]
    assert record["start_time_millis"] < record["end_time_millis"]
    crit = record["phases"][-1]
    assert crit["name"] == "criteria"
    m = crit["measurements"]["torque_rms_error_pct"]
    assert m["units"] == "%" and m["validators"] == ["max 50.0"] and m["outcome"] == "PASS"
    segs = [p for p in record["phases"][:-1]]
    assert [p["attributes"]["kind"] for p in segs] == ["ramp", "ramp"]
    files = sorted(p.name for p in (tmp_path / "files").iterdir())
    assert f"run-{run_id}-trace.csv" in files and f"run-{run_id}-can.blf" in files
    assert (tmp_path / "files" / f"run-{run_id}-trace.csv").read_text().startswith("time_s")


def test_a_failing_job_exits_1_and_junit_says_which_criterion_failed(lab, tmp_path):
    out = _run(lab, "--server", lab.app.base, "--job", str(lab.failing), "--wait",
               "--junit", str(tmp_path / "r.xml"))
    assert out.returncode == 1, (out.stdout, out.stderr)
    assert out.stdout.startswith("FAIL run ")
    cases = _cases(tmp_path / "r.xml")
    failure = cases["torque_rms_error_pct"].find("failure")
    assert failure is not None and failure.get("type") == "fail"
    assert "limit max 1e-06" in failure.get("message")


def test_without_wait_it_queues_the_named_unit_and_says_where(lab):
    out = _run(lab, "--server", lab.app.base, "--job", str(lab.passing), "--serial",
               "SN-Q-1")
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("QUEUED run ") and "/runs/" in out.stdout
    run = lab.admin.get(f"/runs/{int(out.stdout.split()[2])}").json()
    assert run["serial"] == "SN-Q-1"  # registered on the fly, a unit of the job's model


def test_the_client_queues_a_lot_follows_it_and_reads_each_units_history(lab, tmp_path):
    from valverig.client import Client

    with Client(lab.app.base, lab.token) as api:
        assert api.job(lab.passing).name == "short ramps"
        assert lab.passing in [j.id for j in api.jobs(limit=500)]
        lot = api.queue_lot(lab.passing, ["CL-1", "CL-2"], name="client lot")
        assert [r.serial for r in lot.runs] == ["CL-1", "CL-2"]
        ends = [api.wait(r.id, timeout_s=300) for r in lot.runs]
        assert [(e.status, e.verdict) for e in ends] == [("finished", "pass")] * 2
        got = api.lot(lot.id)
        assert got.counts.pass_ == 2 and got.yield_pct == 100.0
        assert lot.id in [x.id for x in api.lots()]
        unit = api.device(ends[0].device_id)
        assert unit.serial == "CL-1" and [r.id for r in unit.runs.items] == [ends[0].id]
        assert [r.id for r in api.runs(lot=lot.id, sort="id")] == [e.id for e in ends]
        files = api.download(ends[1].id, tmp_path)
        assert {p.name for p in files} >= {f"run-{ends[1].id}-trace.csv"}


def test_a_run_not_ended_in_time_exits_3_and_goes_on(lab):
    out = _run(lab, "--server", lab.app.base, "--job", str(lab.long), "--wait",
               "--timeout", "3")
    assert out.returncode == 3, (out.stdout, out.stderr)
    assert out.stdout.startswith("TIMEOUT run ")
    run_id = int(out.stdout.split()[2])
    assert lab.admin.post(f"/runs/{run_id}/cancel").status_code == 200  # free the rig


@pytest.mark.parametrize(("args", "token", "says"), [
    (["--job", "999"], None, "no job 999"),
    (["--job", "1"], "vr_made-up-token", "the token was refused"),
    (["--job", "1"], "", "no API token"),
    (["--job", "0"], None, "--job"),
    (["--job", "1", "--junit", "x.xml"], None, "need --wait"),
    (["--job", "1", "--bogus"], None, "--bogus"),
])
def test_each_refusal_is_one_line_and_exit_4(lab, args, token, says):
    out = _run(lab, "--server", lab.app.base, *args, token=token, timeout=60)
    assert out.returncode == 4, (out.stdout, out.stderr)
    assert out.stdout == ""
    (line,) = out.stderr.strip().splitlines()
    assert says in line


def test_a_token_that_may_not_run_jobs_exits_4(lab):
    viewer = lab.app.token("viewer", "ci-viewer")
    out = _run(lab, "--server", lab.app.base, "--job", "1", token=viewer, timeout=60)
    assert out.returncode == 4
    assert "may not run job 1" in out.stderr


def test_no_server_exits_4(lab):
    from helpers.served import free_port

    out = _run(lab, "--server", f"http://127.0.0.1:{free_port()}", "--job", "1", timeout=120)
    assert out.returncode == 4
    assert "cannot reach" in out.stderr and len(out.stderr.strip().splitlines()) == 1
