"""The full Radau validation window of physics.md sec. 8.5 (strategy B nominal, t = 1-6 s):
RK4 at 0.1 ms against Radau (rtol 1e-9). Tolerance: |ΔM_c|, |ΔMfeed| <= 5 N·m, |ΔP_n| <= 0.1 bar.

    .venv/bin/python bench/validation.py
"""

from __future__ import annotations

import time

from _common import write
from valverig.physics.validation import radau_validation


def main() -> None:
    t0 = time.perf_counter()
    r = radau_validation(1.0, 6.0)
    wall = time.perf_counter() - t0
    write("validation", [
        {"figure": "Radau validation, max |ΔM_c| over 1-6 s", "value":
         f"{r.max_meter_diff_nm:.2e} N·m", "goal": "<= 5 N·m", "met": r.max_meter_diff_nm <= 5},
        {"figure": "Radau validation, max |ΔMfeed| over 1-6 s", "value":
         f"{r.max_mfeed_diff_nm:.2e} N·m", "goal": "<= 5 N·m", "met": r.max_mfeed_diff_nm <= 5},
        {"figure": "Radau validation, max |ΔP_n| over 1-6 s", "value":
         f"{r.max_pn_diff_bar:.2e} bar", "goal": "<= 0.1 bar", "met": r.max_pn_diff_bar <= 0.1},
        {"figure": "Radau validation wall time", "value": f"{wall:.0f} s", "goal": "-",
         "met": True},
    ])


if __name__ == "__main__":
    main()
