"""The one-page PDF report of a run: identity, the torque plot (matplotlib), metrics,
criteria with their outcomes and the verdict (page set with reportlab).

The report cannot carry its own hash; the service stores the SHA-256 of the bytes made here
with the run (``run_artifacts.sha256``) and serves those same bytes ever after, so a copy is
verified by hashing it and comparing with ``GET /api/v1/runs/{id}/artifacts``.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from typing import Any
from xml.sax.saxutils import escape

import numpy as np
from matplotlib.figure import Figure
from reportlab.lib import colors
from reportlab.lib.pagesizes import A4
from reportlab.lib.styles import getSampleStyleSheet
from reportlab.lib.units import mm
from reportlab.pdfgen.canvas import Canvas
from reportlab.platypus import Image, Paragraph, SimpleDocTemplate, Spacer, Table, TableStyle

from ..validity import verdict_label
from .decimate import minmax_decimate
from .identity import RunIdentity, local_time

OUTCOME_COLOURS = {"pass": colors.HexColor("#1b7f3b"), "marginal": colors.HexColor("#b26a00"),
                   "fail": colors.HexColor("#b3261e")}
PLOT_POINTS = 4000


def torque_figure_png(trace: Mapping[str, np.ndarray], dpi: int = 150) -> bytes:
    """Reference and measured torque against time and against the valve angle."""
    keep = [c for c in ("time_s", "angle_deg", "torque_ref_nm", "torque_nm") if c in trace]
    data, _ = minmax_decimate({c: np.asarray(trace[c]) for c in keep}, PLOT_POINTS)
    fig = Figure(figsize=(7.2, 2.7), dpi=dpi, layout="constrained")
    ax_t, ax_a = fig.subplots(1, 2)
    t = data.get("time_s", np.empty(0))
    for ax, x, xlabel in ((ax_t, t, "time [s]"),
                          (ax_a, data.get("angle_deg", np.empty(0)), "valve angle [deg]")):
        if "torque_ref_nm" in data:
            ax.plot(x, data["torque_ref_nm"], lw=1.6, alpha=0.6, color="tab:blue",
                    label="reference Mref")
        if "torque_nm" in data:
            ax.plot(x, data["torque_nm"], lw=0.7, color="tab:red", label="measured M")
        ax.set_xlabel(xlabel, fontsize=8)
        ax.set_ylabel("torque [N·m]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    ax_t.set_title("torque against time", fontsize=9)
    ax_a.set_title("torque against angle", fontsize=9)
    ax_t.legend(fontsize=7, loc="best")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        return ", ".join(_fmt(x) for x in v)
    if isinstance(v, dict):
        return ", ".join(f"{k} {_fmt(x)}" for k, x in v.items() if x is not None)
    return "-" if v is None else str(v)


def _p(text: str, style: Any) -> Paragraph:
    return Paragraph(escape(text), style)


def report_pdf(*, ident: RunIdentity, trace: Mapping[str, np.ndarray],
               metrics: Mapping[str, Any] | None, criteria: Sequence[Mapping[str, Any]] | None,
               generated_at: datetime | None = None) -> bytes:
    """The PDF's bytes: one A4 page for a usual run. A run with more criteria or metrics
    than a page holds goes on over further pages, each footed "page i of n" (the layout is
    built twice: the first pass counts the pages)."""
    generated_at = generated_at or datetime.now(UTC)
    png = torque_figure_png(trace) if trace.get("time_s") is not None and \
        len(trace["time_s"]) else None
    pages = [0]

    def story() -> list[Any]:
        return _story(ident, png, metrics, criteria)

    def footer(total: int | None) -> Any:
        def draw(canvas: Canvas, doc: Any) -> None:
            pages[0] = max(pages[0], doc.page)
            canvas.saveState()
            canvas.setFont("Helvetica", 7)
            canvas.drawString(15 * mm, 9 * mm, f"valverig run {ident.run_id} - report "
                              f"generated {local_time(generated_at)} - page {doc.page} of "
                              f"{total or '?'}")
            canvas.drawRightString(195 * mm, 9 * mm, "Verify a copy: its SHA-256 is stored "
                                   f"with the run (GET /api/v1/runs/{ident.run_id}/artifacts)")
            canvas.restoreState()
        return draw

    def build(total: int | None) -> bytes:
        buf = io.BytesIO()
        doc = SimpleDocTemplate(buf, pagesize=A4, leftMargin=15 * mm, rightMargin=15 * mm,
                                topMargin=12 * mm, bottomMargin=15 * mm,
                                title=f"valverig run {ident.run_id} report",
                                author=ident.operator or "", subject=ident.device_serial,
                                creator=f"valverig {ident.software_version}")
        doc.build(story(), onFirstPage=footer(total), onLaterPages=footer(total))
        return buf.getvalue()

    build(None)
    return build(pages[0])


def _story(ident: RunIdentity, png: bytes | None, metrics: Mapping[str, Any] | None,
           criteria: Sequence[Mapping[str, Any]] | None) -> list[Any]:
    styles = getSampleStyleSheet()
    small = styles["BodyText"].clone("small", fontSize=8, leading=10)
    h1 = styles["Title"].clone("h1", fontSize=15, leading=18, spaceAfter=2)
    h2 = styles["Heading2"].clone("h2", fontSize=10, leading=12, spaceBefore=4, spaceAfter=2)
    grid = TableStyle([("FONTSIZE", (0, 0), (-1, -1), 8), ("VALIGN", (0, 0), (-1, -1), "TOP"),
                       ("GRID", (0, 0), (-1, -1), 0.25, colors.grey),
                       ("TOPPADDING", (0, 0), (-1, -1), 1.5),
                       ("BOTTOMPADDING", (0, 0), (-1, -1), 1.5)])
    story: list[Any] = [_p(f"Test report: run {ident.run_id}", h1)]
    verdict = (ident.verdict or "none (no criteria)") if ident.status == "finished" \
        else f"none (run {ident.status})"
    # the verdict with the validity of its measurement, first: never a bare PASS for a run
    # that was not measured as it should have been (issue 18)
    label = verdict_label(ident.verdict, ident.validity, list(ident.validity_reasons)) \
        if ident.verdict else verdict
    vstyle = styles["Heading1"].clone("verdict", fontSize=14, spaceBefore=2,
                                      textColor=OUTCOME_COLOURS.get(ident.verdict or "",
                                                                    colors.black))
    story.append(_p(f"Verdict: {label}", vstyle))
    validity = ident.validity or "not judged (recorded before validity was judged)"
    story.append(_p(f"Measurement validity: {validity}"
                    + (": " + "; ".join(ident.validity_reasons) if ident.validity_reasons
                       else ""), small))
    ident_rows = [
        ("device", f"{ident.device_serial} ({ident.device_model})"),
        ("profile", ident.profile_label), ("job", ident.job_label), ("rig", ident.rig),
        ("operator", ident.operator or "-"), ("strategy", ident.strategy),
        ("started", local_time(ident.started_at)), ("ended", local_time(ident.finished_at)),
        ("status", ident.status), ("software", f"valverig {ident.software_version}"
                                   + (f", DBC {ident.dbc_version}" if ident.dbc_version else "")),
    ]
    if ident.abort_reason:
        ident_rows.append(("abort reason", ident.abort_reason))
    ident_rows.append(("calibration", ident.calibration))
    half = (len(ident_rows) + 1) // 2
    left, right = ident_rows[:half], ident_rows[half:]
    rows = [[_p(a[0], small), _p(a[1], small),
             _p(b[0], small) if b else "", _p(b[1], small) if b else ""]
            for a, b in zip(left, right + [None] * (len(left) - len(right)), strict=True)]
    t = Table(rows, colWidths=[20 * mm, 68 * mm, 20 * mm, 68 * mm])
    t.setStyle(grid)
    story += [t, Spacer(1, 3 * mm)]
    if png:
        story.append(Image(io.BytesIO(png), width=176 * mm, height=66 * mm))
    else:
        story.append(_p("No trace was recorded.", small))
    story.append(_p("Metrics", h2))
    # scalar metrics only (the per-step, per-loop and per-stroke lists stay in the archive)
    m_rows = [[_p(k, small), _p(_fmt(v), small)] for k, v in (metrics or {}).items()
              if v is not None and not isinstance(v, dict)
              and not (isinstance(v, list) and any(isinstance(x, dict) for x in v))]
    if m_rows:
        mt = Table(m_rows, colWidths=[60 * mm, 116 * mm])
        mt.setStyle(grid)
        story.append(mt)
    else:
        story.append(_p("No metrics (the run did not finish).", small))
    story.append(_p("Criteria", h2))
    if criteria:
        c_rows = [[_p(h, small) for h in ("criterion", "limit", "value", "outcome")]]
        style = TableStyle([*grid.getCommands(),
                            ("BACKGROUND", (0, 0), (-1, 0), colors.HexColor("#eeeeee"))])
        for i, c in enumerate(criteria, start=1):
            outcome = str(c.get("outcome", ""))
            c_rows.append([_p(str(c.get("description") or c.get("name")), small),
                           _p(_fmt(c.get("limit")), small), _p(_fmt(c.get("value")), small),
                           _p(outcome.upper(), small)])
            if outcome in OUTCOME_COLOURS:
                style.add("TEXTCOLOR", (3, i), (3, i), OUTCOME_COLOURS[outcome])
        ct = Table(c_rows, colWidths=[76 * mm, 50 * mm, 25 * mm, 25 * mm])
        ct.setStyle(style)
        story.append(ct)
    else:
        story.append(_p("No criteria.", small))
    story.append(_p(f"Verdict: {label}", vstyle))
    if ident.calibration_expired:
        warn = styles["Heading2"].clone("warn", textColor=OUTCOME_COLOURS.get("fail",
                                                                             colors.red))
        story.append(_p("Made on an EXPIRED sensor calibration: " + ident.calibration, warn))

    return story
