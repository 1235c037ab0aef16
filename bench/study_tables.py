"""Markdown tables of bench/results/study.json (bench/study_paper.py) for docs/physics-study.md.

    .venv/bin/python bench/study_tables.py > /tmp/tables.md
"""

from __future__ import annotations

import json

from _common import RESULTS

NAMES = {"flow_control": "A", "pressure_limitation": "B"}
SHORT = {"robust": "R", "less_sensitive": "LS", "sensitive": "S", "very_sensitive": "VS"}


def _v(v: str | None) -> str:
    return SHORT.get(v or "", "-")


def main() -> None:
    st = json.loads((RESULTS / "study.json").read_text())
    base = st["base"]
    print(f"Seeds {st['seeds']} for the nominal runs and the paired extremes, "
          f"{st['samples']} Monte Carlo samples per row and strategy; machine: {st['machine']}; "
          f"{st['wall_s']:.0f} s in all.\n")
    nom = base["nominal"]
    print("Nominal e_rms (mean of the seeds): " + ", ".join(
        f"{NAMES[s]} {v['mean_pct']:.2f} % (seeds {', '.join(f'{x:.2f}' for x in v['seeds_pct'])})"
        for s, v in nom.items()) + "\n")
    print("| table | parameter | strategy | paper | verdict (paired extremes) | degradation | "
          "confidence over seeds | extremes e_rms [%] | samples in R / LS / S / VS | band of "
          "the median / p95 ratio | unstable |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for row in base["rows"]:
        for s in ("pressure_limitation", "flow_control"):
            r = row[s]
            share = r["band_share"]
            shares = " / ".join(f"{100 * share.get(k, 0.0):.0f}" for k in SHORT)
            ext = " ; ".join(", ".join(f"{x:.2f}" for x in e) for e in r["extremes_pct"])
            mark = "" if r["verdict"] == row["paper"][s] else " ✗"
            print(f"| {row['table']} | {row['parameter']} ({row['perturbation']}) | "
                  f"{NAMES[s]} | {_v(row['paper'][s])} | **{_v(r['verdict'])}**{mark} | "
                  f"{r['degradation_pct']:+.0f} % | {100 * r['confidence']:.0f} % | {ext} | "
                  f"{shares} % | {_v(r['verdict_median'])} / {_v(r['verdict_p95'])} | "
                  f"{r['unstable']}/{r['samples']} |")
    print(f"\nAgreement with the paper: **{base['agree']} of 16**.\n")
    print("| variant | assumption | agreement | nominal e_rms B / A | verdicts that change "
          "(base → variant) |")
    print("|---|---|---|---|---|")
    base_v = {(r["table"], r["parameter"], NAMES[s]): r[s]["verdict"] for r in base["rows"]
              for s in NAMES}
    paper = {(r["table"], r["parameter"], NAMES[s]): r["paper"][s] for r in base["rows"]
             for s in NAMES}
    for var in st["variants"]:
        changes = []
        for r in var["rows"]:
            for k in ("B", "A"):
                key = (r["table"], r["parameter"], k)
                v = r[k]["verdict"]
                if v != base_v[key]:
                    tick = "✓" if v == paper[key] else ("✗" if base_v[key] == paper[key] else "")
                    changes.append(f"{k} {r['table']} {r['parameter']}: {_v(base_v[key])} → "
                                   f"{_v(v)} {tick}".strip())
        n = var["nominal"]
        print(f"| {var['name']} | {var['assumption']} | {var['agree']} of 16 | "
              f"{n['pressure_limitation']['mean_pct']:.2f} / {n['flow_control']['mean_pct']:.2f}"
              f" % | {'; '.join(changes) or 'none'} |")
    for b in st["bands"]:
        changes = []
        for name, vs in b["verdicts"].items():
            table, parameter = name.split(" ", 1)
            for k in ("B", "A"):
                key = (table, parameter, k)
                if vs[k] != base_v[key]:
                    tick = "✓" if vs[k] == paper[key] else ("✗" if base_v[key] == paper[key]
                                                          else "")
                    changes.append(f"{k} {table} {parameter}: {_v(base_v[key])} → "
                                   f"{_v(vs[k])} {tick}".strip())
        print(f"| {b['name']} | the verdict bands | {b['agree']} of 16 | (the base runs) | "
              f"{'; '.join(changes) or 'none'} |")


if __name__ == "__main__":
    main()
