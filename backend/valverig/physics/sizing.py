"""Sizing check of a device against a profile: the six torque points (physics.md sec. 6.5:
BTO, RTO, ETO, BTC, RTC, ETC) against the device's rated torque with a safety factor and
against its maximum allowable torque.

    required_i = SF · T_i ≤ T_rated          (the actuator can drive the valve with margin)
    T_i ≤ T_max,allowable                    (the valve's torque never overloads the device)

with SF the job's safety factor (default 1.25, a common actuator-sizing margin). The margin
of a point is T_rated / T_i; the device is undersized when any point fails either test.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from .profiles import fmt_number

DEFAULT_SAFETY_FACTOR = 1.25
POINTS = ("BTO", "RTO", "ETO", "BTC", "RTC", "ETC")


@dataclass(frozen=True)
class SizingPoint:
    name: str
    torque_nm: float
    required_nm: float
    margin: float | None  # rated / torque
    within_rated: bool
    within_max_allowable: bool


@dataclass(frozen=True)
class SizingResult:
    ok: bool
    safety_factor: float
    rated_torque_nm: float
    max_allowable_torque_nm: float
    points: list[SizingPoint]
    reasons: list[str]

    def to_dict(self) -> dict:
        return asdict(self)


def sizing_check(six_points_nm: dict[str, float], *, rated_torque_nm: float,
                 max_allowable_torque_nm: float,
                 safety_factor: float = DEFAULT_SAFETY_FACTOR) -> SizingResult:
    """Check every one of the six points; ``reasons`` names each failing point."""
    if not safety_factor >= 1.0:
        raise ValueError("safety_factor must be at least 1")
    pts, reasons = [], []
    for name in POINTS:
        if name not in six_points_nm:
            continue
        tq = float(six_points_nm[name])
        req = safety_factor * tq
        ok_r = req <= rated_torque_nm + 1e-9
        ok_m = tq <= max_allowable_torque_nm + 1e-9
        pts.append(SizingPoint(name, tq, req, rated_torque_nm / tq if tq > 0 else None, ok_r,
                               ok_m))
        if not ok_r:
            reasons.append(f"{name} {fmt_number(tq)} N·m × safety factor {safety_factor:g} = "
                           f"{fmt_number(req)} N·m exceeds the rated torque "
                           f"{fmt_number(rated_torque_nm)} N·m")
        if not ok_m:
            reasons.append(f"{name} {fmt_number(tq)} N·m exceeds the maximum allowable torque "
                           f"{fmt_number(max_allowable_torque_nm)} N·m")
    return SizingResult(not reasons, safety_factor, rated_torque_nm, max_allowable_torque_nm,
                        pts, reasons)
