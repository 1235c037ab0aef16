"""The PDF report: a run with more criteria than a page holds goes on over further pages,
every criterion printed and every page footed with its true number."""

from __future__ import annotations

import io
from datetime import UTC, datetime

import numpy as np
from pypdf import PdfReader

from valverig.reports.identity import RunIdentity
from valverig.reports.pdf import report_pdf

IDENT = RunIdentity(
    run_id=42, status="finished", verdict="marginal", device_serial="SN-PDF-1",
    device_model="SY-9", profile_name="endurance-profile", profile_version=3,
    job_name="endurance 200 cycles", job_id=7, job_revision=2, rig="sim-2",
    operator="qa-tech", strategy="pressure_limitation", software_version="0.1.0",
    dbc_version="1.0", started_at=datetime(2026, 12, 1, 8, 0, tzinfo=UTC),
    finished_at=datetime(2026, 12, 1, 9, 0, tzinfo=UTC), abort_reason=None)
T = np.linspace(0.0, 20.0, 2001)
TRACE = {"time_s": T, "angle_deg": 45 * (1 - np.cos(T / 3)), "torque_ref_nm": 1000 + 0 * T,
         "torque_nm": 990 + 0 * T}


def _pages(criteria: list[dict]) -> list[str]:
    pdf = PdfReader(io.BytesIO(report_pdf(ident=IDENT, trace=TRACE, metrics={"x": 1.0},
                                          criteria=criteria)))
    return [p.extract_text() for p in pdf.pages]


def test_a_usual_report_is_one_page_footed_page_1_of_1():
    pages = _pages([{"name": "torque_rms_error", "limit": {"max": 5}, "value": 1.0,
                     "outcome": "pass"}])
    assert len(pages) == 1 and "page 1 of 1" in pages[0]


def test_many_criteria_go_on_over_pages_each_footed_with_its_number():
    crit = [{"name": f"stroke_{k:03d}_time", "description": f"stroke {k:03d} time",
             "limit": {"max": 30.0}, "value": 20.0 + k / 100, "outcome": "pass"}
            for k in range(1, 161)]
    pages = _pages(crit)
    n = len(pages)
    assert n >= 3
    for i, text in enumerate(pages, start=1):
        assert f"page {i} of {n}" in text
    whole = "\n".join(pages)
    assert all(f"stroke {k:03d} time" in whole for k in range(1, 161))
    assert "Verdict: MARGINAL" in pages[-1]
