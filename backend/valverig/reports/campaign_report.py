"""A robustness campaign as a PDF: Tables IV and V in the paper's layout (parameter,
perturbation, per strategy our verdict beside the paper's, colour-coded), the degradation
box plots of the Monte Carlo samples, the nominal traces and metrics (physics.md sec. 8.6).

Input is the campaign as the API answers it (``GET /campaigns/{id}``, JSON).
"""

from __future__ import annotations

import io
from collections.abc import Mapping
from datetime import UTC, datetime
from typing import Any
from xml.sax.saxutils import escape

from matplotlib.figure import Figure
from reportlab.lib import colors
from reportlab.lib.pagesizes import A4, landscape
from reportlab.lib.styles import getSampleStyleSheet
from reportlab.lib.units import mm
from reportlab.platypus import (
    Image,
    PageBreak,
    Paragraph,
    SimpleDocTemplate,
    Spacer,
    Table,
    TableStyle,
)

STRATEGY_LABELS = {"flow_control": "A (flow controller)",
                   "pressure_limitation": "B (pressure limitation)"}
VERDICT_COLOURS = {"robust": "#1b7f3b", "less_sensitive": "#7a9a01", "sensitive": "#c77700",
                   "very_sensitive": "#b3261e"}
TABLE_TITLES = {"IV": "Table IV: variations of the tested positioner",
                "V": "Table V: variations of the rig"}


def _p(text: str, style: Any) -> Paragraph:
    return Paragraph(escape(text), style)


def _num(v: Any, fmt: str = "{:+.0f} %") -> str:
    return "-" if v is None else fmt.format(v)


def box_figure_png(rows: list[Mapping[str, Any]], strategies: list[str], table: str,
                   dpi: int = 130) -> bytes | None:
    """One box plot per row and strategy of the samples' degradation [%] (whiskers min-max,
    box q1-q3, line median, dot p95)."""
    items = [(r, s) for r in rows if r["table"] == table for s in strategies
             if r.get(s) and r[s]["box_degradation_pct"]["median"] is not None]
    if not items:
        return None
    fig = Figure(figsize=(9.5, 0.35 * len(items) + 1.0), dpi=dpi, layout="constrained")
    ax = fig.subplots()
    stats = []
    labels = []
    for r, s in items:
        b = r[s]["box_degradation_pct"]
        stats.append({"med": b["median"], "q1": b["q1"], "q3": b["q3"], "whislo": b["min"],
                      "whishi": b["max"], "fliers": [], "label": ""})
        labels.append(f"{r['parameter']} · {'A' if s == 'flow_control' else 'B'}")
    ax.bxp(stats, orientation="horizontal", showfliers=False, widths=0.6)
    for i, (r, s) in enumerate(items, start=1):
        ax.plot(r[s]["box_degradation_pct"]["p95"], i, "k.", ms=4)
    ax.set_yticks(range(1, len(items) + 1), labels, fontsize=7)
    ax.axvline(0, color="grey", lw=0.6)
    ax.set_xlabel("degradation of e_rms against nominal [%] (dot: p95)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3, axis="x")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def traces_figure_png(traces: Mapping[str, Mapping[str, list[float | None]]],
                      dpi: int = 130) -> bytes | None:
    if not traces:
        return None
    fig = Figure(figsize=(9.5, 2.6), dpi=dpi, layout="constrained")
    axes = fig.subplots(1, len(traces), squeeze=False)[0]
    for ax, (s, tr) in zip(axes, traces.items(), strict=True):
        t = tr.get("time_s") or []
        ax.plot(t, tr.get("torque_ref_nm") or [], lw=1.5, alpha=0.6, label="Mref")
        ax.plot(t, tr.get("torque_nm") or [], lw=0.7, color="tab:red", label="measured M")
        ax.set_title(f"nominal run, {STRATEGY_LABELS.get(s, s)}", fontsize=8)
        ax.set_xlabel("time [s]", fontsize=7)
        ax.set_ylabel("torque [N·m]", fontsize=7)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def campaign_pdf(campaign: Mapping[str, Any], *, generated_at: datetime | None = None) -> bytes:
    """The PDF's bytes (A4 landscape)."""
    generated_at = generated_at or datetime.now(UTC)
    styles = getSampleStyleSheet()
    small = styles["BodyText"].clone("small", fontSize=7.5, leading=9)
    h1 = styles["Title"].clone("h1", fontSize=15, leading=18, spaceAfter=2)
    h2 = styles["Heading2"].clone("h2", fontSize=10, leading=12, spaceBefore=4, spaceAfter=2)
    grid = [("FONTSIZE", (0, 0), (-1, -1), 7.5), ("VALIGN", (0, 0), (-1, -1), "TOP"),
            ("GRID", (0, 0), (-1, -1), 0.25, colors.grey),
            ("BACKGROUND", (0, 0), (-1, 0), colors.HexColor("#eeeeee"))]
    res = campaign.get("results") or {}
    rows = res.get("rows") or []
    strategies = list(campaign.get("strategies") or [])
    prog = campaign.get("progress") or {}
    story: list[Any] = [_p(f"Robustness campaign {campaign['id']}: {campaign['name']}", h1)]
    profile = (campaign.get("definition") or {}).get("profile", {}).get("name", "-")
    story.append(_p(
        f"status {campaign['status']} · {prog.get('units_done', 0)} of "
        f"{prog.get('units_total', 0)} runs · profile {profile} · samples per row "
        f"{campaign['samples_per_row']} · seed {campaign['seed']} · software valverig "
        f"{campaign['software_version']} · generated {generated_at:%Y-%m-%d %H:%M} UTC", small))
    nom = res.get("nominal") or {}
    nom_txt = "; ".join(
        f"{STRATEGY_LABELS.get(s, s)}: e_rms {v['torque_rms_error_pct']:.2f} %, e_max "
        f"{v['torque_peak_error_pct']:.1f} %" for s, v in nom.items()
        if v and v.get("torque_rms_error_pct") is not None)
    story.append(_p("Nominal: " + (nom_txt or "not computed yet"), small))
    agr = res.get("agreement") or {}
    story.append(_p(f"Verdicts agreeing with the paper: {agr.get('agree', 0)} of "
                    f"{agr.get('of', 0)} (verdict bands of physics.md sec. 8.6, relative to "
                    "the nominal e_rms; the paper's verdicts are qualitative).", small))
    for table in ("IV", "V"):
        trows = [r for r in rows if r["table"] == table]
        if not trows:
            continue
        story.append(_p(TABLE_TITLES[table], h2))
        head = ["parameter", "perturbation"]
        for s in strategies:
            lab = "A" if s == "flow_control" else "B"
            head += [f"{lab}: verdict", f"{lab}: paper", f"{lab}: worst extreme",
                     f"{lab}: median / p95 / worst", f"{lab}: unstable"]
        data = [head]
        style = TableStyle(grid)
        for i, r in enumerate(trows, start=1):
            cells = [r["parameter"], r["perturbation"]]
            for j, s in enumerate(strategies):
                e = r.get(s) or {}
                v = e.get("verdict") or "pending"
                cells += [v.replace("_", " "), (e.get("paper_verdict") or "-").replace("_", " "),
                          _num(e.get("degradation_pct")),
                          f"{_num(e.get('degradation_median_pct'))} / "
                          f"{_num(e.get('degradation_p95_pct'))} / "
                          f"{_num(e.get('degradation_worst_pct'))}",
                          f"{e.get('unstable_count', 0)}/{e.get('samples', 0)}"]
                col = 2 + 5 * j
                if v in VERDICT_COLOURS:
                    style.add("TEXTCOLOR", (col, i), (col, i), colors.HexColor(VERDICT_COLOURS[v]))
                pv = e.get("paper_verdict")
                if pv in VERDICT_COLOURS:
                    style.add("TEXTCOLOR", (col + 1, i), (col + 1, i),
                              colors.HexColor(VERDICT_COLOURS[pv]))
            data.append([_p(str(c), small) for c in cells])
        n = len(strategies)
        widths = [42 * mm, 30 * mm] + [20 * mm, 20 * mm, 16 * mm, 28 * mm, 14 * mm] * n
        t = Table(data, colWidths=widths[:len(head)], repeatRows=1)
        t.setStyle(style)
        story.append(t)
        png = box_figure_png(rows, strategies, table)
        if png:
            story.append(Spacer(1, 2 * mm))
            w = 250 * mm
            img = Image(io.BytesIO(png))
            story.append(Image(io.BytesIO(png), width=w, height=w * img.imageHeight
                               / img.imageWidth))
        story.append(PageBreak())
    png = traces_figure_png(campaign.get("nominal_traces") or {})
    if png:
        story.append(_p("Nominal traces", h2))
        img = Image(io.BytesIO(png))
        story.append(Image(io.BytesIO(png), width=250 * mm,
                           height=250 * mm * img.imageHeight / img.imageWidth))
    buf = io.BytesIO()
    doc = SimpleDocTemplate(buf, pagesize=landscape(A4), leftMargin=12 * mm,
                            rightMargin=12 * mm, topMargin=10 * mm, bottomMargin=10 * mm,
                            title=f"valverig campaign {campaign['id']}", author="valverig")
    doc.build(story)
    return buf.getvalue()
