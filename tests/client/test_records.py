"""A run as JUnit XML and as an OpenHTF-style record, and the exit status of its verdict."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from valverig.api.schemas.runs import RunPublic
from valverig.client.records import exit_status, junit_xml, limit_text, openhtf_record, unit_of

RUN = json.loads((Path(__file__).parent / "run.json").read_text())


def _run(**changes) -> RunPublic:
    return RunPublic.model_validate({**RUN, **changes})


@pytest.mark.parametrize(("status", "verdict", "code"), [
    ("finished", "pass", 0), ("finished", "fail", 1), ("finished", "marginal", 2),
    ("aborted", None, 3), ("cancelled", None, 3), ("finished", None, 3)])
def test_the_exit_status_is_the_verdict(status, verdict, code):
    assert exit_status(_run(status=status, verdict=verdict)) == code


def test_a_marginal_criterion_is_a_failure_of_type_marginal():
    results = [{"name": "torque_rms_error_pct", "limit": {"max": 2.0, "marginal": 0.5},
                "value": 1.7, "outcome": "marginal", "description": "within the band"},
               {"name": "stroke_time_s[0]", "limit": {"min": 1.0, "max": 30.0},
                "value": 12.0, "outcome": "pass"}]
    root = ET.fromstring(junit_xml(_run(verdict="marginal", criteria_results=results)))
    suite = root.find("testsuite")
    assert (suite.get("tests"), suite.get("failures"), suite.get("errors")) == ("2", "1", "0")
    failure = suite.find("testcase[@name='torque_rms_error_pct']/failure")
    assert failure.get("type") == "marginal"
    assert failure.get("message") == ("torque_rms_error_pct = 1.7 %, limit max 2.0 (marginal "
                                      "within 0.5): marginal")
    assert suite.find("testcase[@name='stroke_time_s[0]']/failure") is None
    props = {p.get("name"): p.get("value") for p in suite.find("properties")}
    assert props["verdict"] == "marginal" and "metric.torque_rms_error_pct" in props


def test_an_aborted_run_is_one_error_case_with_its_reason():
    root = ET.fromstring(junit_xml(_run(status="aborted", verdict=None, criteria_results=None,
                                        abort_reason="rig lost: no sample for 312 ms")))
    suite = root.find("testsuite")
    assert (suite.get("tests"), suite.get("errors")) == ("1", "1")
    assert suite.find("testcase/error").get("message") == "rig lost: no sample for 312 ms"
    rec = openhtf_record(_run(status="aborted", verdict=None,
                              abort_reason="rig lost: no sample for 312 ms"))
    assert rec["outcome"] == "ERROR"
    assert rec["outcome_details"] == [{"code": "aborted",
                                       "description": "rig lost: no sample for 312 ms"}]


def test_the_record_places_segments_in_the_run_and_measures_the_criteria():
    segs = [{"kind": "hold", "t0_s": 0.0, "t1_s": 1.0, "from_deg": 0.0, "to_deg": 0.0,
             "role": "plain"},
            {"kind": "ramp", "t0_s": 1.0, "t1_s": 4.5, "from_deg": 0.0, "to_deg": 90.0,
             "role": "plain"}]
    rec = openhtf_record(_run(), segments=segs)
    start = rec["start_time_millis"]
    assert [(p["start_time_millis"] - start, p["end_time_millis"] - start)
            for p in rec["phases"][:2]] == [(0, 1000), (1000, 4500)]
    assert rec["dut_id"] == RUN["snapshot"]["device"]["serial"]
    assert rec["phases"][-1]["measurements"]


@pytest.mark.parametrize(("name", "unit"), [("torque_rms_error_pct", "%"),
                                            ("peak_pressure_bar", "bar"),
                                            ("overshoot_deg", "deg"), ("count", None)])
def test_units_come_from_the_metric_names(name, unit):
    assert unit_of(name) == unit


@pytest.mark.parametrize(("limit", "text"), [
    ({"max": 2.0}, "max 2.0"), ({"min": 1.0}, "min 1.0"), ({"min": 1, "max": 3}, "1 .. 3"),
    ({"nominal": 90.0, "tolerance": 0.5}, "90.0 ± 0.5"), (None, "")])
def test_limits_read_as_a_reader_wants_them(limit, text):
    assert limit_text(limit) == text
