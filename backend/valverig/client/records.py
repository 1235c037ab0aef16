"""A finished run in the formats CI systems and test executives read: JUnit XML (one
``testsuite`` per run, one ``testcase`` per criterion) and an OpenHTF-style JSON record
(DUT id, start and end, outcome, phases, measurements with their limits and units), and the
exit status a script's verdict maps to."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

from ..api.schemas.runs import RunPublic

# the exit status of ``valverig run --wait`` (DESIGN.md sec. 7)
EXIT_PASS, EXIT_FAIL, EXIT_MARGINAL, EXIT_NOT_JUDGED, EXIT_USAGE = 0, 1, 2, 3, 4

_UNITS = (("_pct", "%"), ("_nm", "N·m"), ("_bar", "bar"), ("_deg", "deg"), ("_ms", "ms"),
          ("_s", "s"), ("_hz", "Hz"), ("_kw", "kW"))


def exit_status(run: RunPublic) -> int:
    """0 pass, 1 fail, 2 marginal, 3 for a run that was not judged (aborted, cancelled,
    finished without a verdict) or whose validity is invalid."""
    validity = getattr(run, "validity", None)
    if run.status != "finished" or run.verdict is None or validity == "invalid":
        return EXIT_NOT_JUDGED
    return {"pass": EXIT_PASS, "fail": EXIT_FAIL, "marginal": EXIT_MARGINAL}[run.verdict]


def outcome_word(run: RunPublic) -> str:
    """The run's outcome in one word: PASS, FAIL, MARGINAL, ABORTED, CANCELLED, ..."""
    if run.status != "finished":
        return run.status.upper()
    return (run.verdict or "no verdict").upper()


def unit_of(metric: str) -> str | None:
    """A metric's unit, from the unit its name ends in (``torque_rms_error_pct``: %)."""
    return next((u for suffix, u in _UNITS if metric.endswith(suffix)), None)


def serial_of(run: RunPublic) -> str | None:
    """The unit under test's serial: the run's own, else its snapshot's device."""
    serial = getattr(run, "serial", None)
    if serial:
        return str(serial)
    device = run.snapshot.get("device") if isinstance(run.snapshot, Mapping) else None
    return str(device["serial"]) if isinstance(device, Mapping) and device.get("serial") \
        else None


def limit_text(limit: Any) -> str:
    """A criterion's limit as a reader wants it (``max 2.0``, ``1.0 .. 3.0``)."""
    if isinstance(limit, Mapping):
        lo, hi, nominal = limit.get("min"), limit.get("max"), limit.get("nominal")
        if nominal is not None:
            text = f"{nominal} ± {limit.get('tolerance')}"
        elif lo is not None and hi is not None:
            text = f"{lo} .. {hi}"
        elif hi is not None:
            text = f"max {hi}"
        elif lo is not None:
            text = f"min {lo}"
        else:
            return json.dumps(dict(limit), sort_keys=True, default=str)
        band = limit.get("marginal")
        return f"{text} (marginal within {band})" if band else text
    return "" if limit is None else str(limit)


def _duration_s(run: RunPublic) -> float:
    if run.started_at is not None and run.finished_at is not None:
        return max((run.finished_at - run.started_at).total_seconds(), 0.0)
    return 0.0


def junit_xml(run: RunPublic, *, url: str | None = None) -> str:
    """JUnit XML of one run: a ``testsuites`` root with one ``testsuite`` (the run) holding
    one ``testcase`` per criterion (its limit, value and outcome; a fail or marginal one as
    ``<failure>``); a run that was not judged holds one ``<error>`` case saying why. The
    run's metrics are the suite's properties."""
    results = list(run.criteria_results or [])
    judged = run.status == "finished" and run.verdict is not None
    suite_name = f"valverig run {run.id} (job {run.job_id})"
    root = ET.Element("testsuites", name="valverig")
    suite = ET.SubElement(root, "testsuite", name=suite_name, hostname=run.rig,
                          timestamp=(run.started_at or run.queued_at).isoformat(),
                          time=f"{_duration_s(run):.3f}")
    props = ET.SubElement(suite, "properties")
    head: dict[str, Any] = {"run_id": run.id, "job_id": run.job_id, "rig": run.rig,
                            "status": run.status, "verdict": run.verdict or "",
                            "serial": serial_of(run) or "", "strategy": run.strategy,
                            "software_version": run.software_version}
    if url:
        head["url"] = url
    for k, v in head.items():
        ET.SubElement(props, "property", name=k, value=str(v))
    for k, v in sorted((run.metrics or {}).items()):
        if isinstance(v, int | float | str | bool) or v is None:
            ET.SubElement(props, "property", name=f"metric.{k}", value="" if v is None
                          else str(v))
    failures = errors = 0
    classname = f"valverig.job{run.job_id}"
    if not judged:
        errors = 1
        case = ET.SubElement(suite, "testcase", classname=classname, name="run",
                             time=f"{_duration_s(run):.3f}")
        reason = run.abort_reason or f"the run ended {run.status} without a verdict"
        ET.SubElement(case, "error", type=run.status, message=reason).text = reason
    for r in results:
        case = ET.SubElement(suite, "testcase", classname=classname, name=r.name, time="0")
        cprops = ET.SubElement(case, "properties")
        for k, v in (("limit", limit_text(r.limit)), ("value", "" if r.value is None
                                                      else repr(r.value)),
                     ("unit", unit_of(r.name) or ""), ("outcome", r.outcome)):
            ET.SubElement(cprops, "property", name=k, value=v)
        if r.outcome != "pass":
            failures += 1
            msg = (f"{r.name} = {r.value} {unit_of(r.name) or ''}".rstrip()
                   + f", limit {limit_text(r.limit)}: {r.outcome}")
            ET.SubElement(case, "failure", type=r.outcome, message=msg).text = \
                r.description or msg
    suite.set("tests", str(len(results) + (0 if judged else 1)))
    suite.set("failures", str(failures))
    suite.set("errors", str(errors))
    suite.set("skipped", "0")
    root.set("tests", suite.get("tests", "0"))
    root.set("failures", str(failures))
    root.set("errors", str(errors))
    ET.indent(root)
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"


def _millis(t: datetime | None) -> int | None:
    return None if t is None else int(t.timestamp() * 1000)


def openhtf_record(run: RunPublic, *, segments: Sequence[Mapping[str, Any]] = (),
                   url: str | None = None) -> dict[str, Any]:
    """The run as an OpenHTF-style test record: ``dut_id``, ``start_time_millis``,
    ``end_time_millis``, ``outcome`` (PASS, FAIL, MARGINAL, ABORTED, ERROR), ``phases``
    (the sequence's segments at their times in the run, then a ``criteria`` phase whose
    ``measurements`` are the criteria with their limits, values, units and outcomes) and
    ``metadata``."""
    start = _millis(run.started_at)
    end = _millis(run.finished_at)
    outcome = ("ABORTED" if run.status == "cancelled" else "ERROR" if run.status != "finished"
               else {"pass": "PASS", "fail": "FAIL", "marginal": "MARGINAL"}.get(
                   run.verdict or "", "ERROR"))
    phases: list[dict[str, Any]] = []
    for i, seg in enumerate(segments):
        t0, t1 = float(seg["t0_s"]), float(seg["t1_s"])
        phases.append({
            "name": f"{i + 1:04d} {seg['kind']} {seg['from_deg']:g} -> {seg['to_deg']:g} deg",
            "start_time_millis": None if start is None else start + int(t0 * 1000),
            "end_time_millis": None if start is None else start + int(t1 * 1000),
            "outcome": "PASS" if run.status == "finished" else "SKIP",
            "measurements": {}, "attributes": {"kind": seg["kind"], "role": seg["role"]}})
    measurements = {}
    for r in run.criteria_results or []:
        measurements[r.name] = {
            "name": r.name, "measured_value": r.value, "units": unit_of(r.name),
            "validators": [limit_text(r.limit)] if r.limit is not None else [],
            "outcome": {"pass": "PASS", "fail": "FAIL", "marginal": "PASS"}[r.outcome],
            "marginal": r.outcome == "marginal", "docstring": r.description}
    phases.append({"name": "criteria", "start_time_millis": end, "end_time_millis": end,
                   "outcome": "PASS" if outcome in ("PASS", "MARGINAL") else
                   "FAIL" if outcome == "FAIL" else "ERROR", "measurements": measurements})
    return {
        "dut_id": serial_of(run), "station_id": run.rig,
        "start_time_millis": start, "end_time_millis": end, "outcome": outcome,
        "outcome_details": [{"code": run.status, "description": run.abort_reason}]
        if run.abort_reason else [],
        "phases": phases,
        "metadata": {"test_name": f"job {run.job_id}", "run_id": run.id, "job_id": run.job_id,
                     "verdict": run.verdict, "status": run.status, "strategy": run.strategy,
                     "operator": run.operator, "software_version": run.software_version,
                     "url": url, "metrics": run.metrics or {}},
    }


def write_junit(path: str | Path, run: RunPublic, *, url: str | None = None) -> None:
    Path(path).write_text(junit_xml(run, url=url), encoding="utf-8")


def write_record(path: str | Path, run: RunPublic, *,
                 segments: Sequence[Mapping[str, Any]] = (), url: str | None = None) -> None:
    Path(path).write_text(json.dumps(openhtf_record(run, segments=segments, url=url),
                                     indent=2, default=str) + "\n", encoding="utf-8")
