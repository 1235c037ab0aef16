"""`make bench`: run every benchmark in bench/ and print one table of figures.

Each script writes bench/results/NAME.json; this collects them into bench/results/ALL.md.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).parent
SCRIPTS = ["bench_simulation.py", "bench_robustness.py", "bench_campaigns.py", "validation.py",
           "bench_api.py", "bench_stats.py", "bench_worker.py", "bench_endurance_metrics.py",
           "load.py", "bench_burst.py", "bench_rig_node.py", "bench_make_run.py",
           "bench_frontend.py"]


def _api_rows(data: dict) -> list[dict]:
    """bench_api.py writes per-backend results; turn them into table rows."""
    rows = []
    for r in data.get("results", []):
        b = r["backend"]
        lst, prof = r["list"], r["profile"]
        rows.append({"figure": f"GET /runs, 10,000 runs, filtered and paged ({b}), p95",
                     "value": f"{lst['p95_ms']:.1f} ms (p50 {lst['p50_ms']:.1f})",
                     "goal": "< 50 ms", "met": lst["ok"]})
        rows.append({"figure": f"create + read back a 10,000-point profile ({b}), median",
                     "value": f"{prof['create_and_read_median_ms']:.0f} ms (max "
                              f"{prof['create_and_read_max_ms']:.0f})",
                     "goal": "< 200 ms", "met": prof["ok"]})
    return rows


def main() -> int:
    failed = []
    for s in SCRIPTS:
        if not (HERE / s).exists():
            continue
        print(f"== {s}", flush=True)
        rc = subprocess.call([sys.executable, str(HERE / s)], cwd=HERE)
        if rc != 0:
            failed.append(s)
    lines = ["| figure | value | goal | met |", "| --- | --- | --- | --- |"]
    machine = ""
    for f in sorted((HERE / "results").glob("*.json")):
        data = json.loads(f.read_text())
        machine = data.get("machine", machine)
        for r in data.get("rows", []) + _api_rows(data):
            lines.append(f"| {r['figure']} | {r['value']} | {r['goal']} | "
                         f"{'yes' if r['met'] else 'NO'} |")
    table = "\n".join(lines) + f"\n\nMachine: {machine}\n"
    (HERE / "results" / "ALL.md").write_text(table)
    print(table)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
