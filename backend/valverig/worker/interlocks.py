"""The worker's interlocks (DESIGN.md sec. 4): over-pressure, over-torque, angle outside the
run, tracking error beyond the abort limit. Hardware interlocks and the rig node's watchdog
arrive in the status frame; stale measurements are judged by the runner's receive path.

Each check returns the abort reason in words, or None; the runner commands the safe state
first and records the reason after.
"""

from __future__ import annotations

from dataclasses import dataclass

PRESSURE_MARGIN = 1.02  # the relief limits at P_max; a reading 2 % above it is a fault
ANGLE_MARGIN_DEG = 5.0
TRACKING_ABORT_FRACTION = 0.5  # of the profile's maximum torque
TRACKING_ABORT_S = 0.5


@dataclass
class Interlocks:
    pressure_limit_bar: float
    rig_torque_limit_nm: float
    device_max_torque_nm: float | None
    run_deg: float
    max_torque_nm: float
    period_s: float
    _tracking_s: float = 0.0

    source_name: str = "node"

    def check(self, *, cap_bar: float, annulus_bar: float, source_bar: float, torque_nm: float,
              angle_deg: float, ramp: bool, torque_error_nm: float) -> str | None:
        limit = self.pressure_limit_bar * PRESSURE_MARGIN
        if cap_bar > limit or annulus_bar > limit or source_bar > limit:
            name, p = max((("cap", cap_bar), ("annulus", annulus_bar),
                           (self.source_name, source_bar)), key=lambda v: v[1])
            return (f"over-pressure: {p:.1f} bar on the {name}, above the rig's "
                    f"{self.pressure_limit_bar:g} bar limit")
        if abs(torque_nm) > self.rig_torque_limit_nm:
            return (f"over-torque: {abs(torque_nm):.0f} N·m, above the rig's limit of "
                    f"{self.rig_torque_limit_nm:.0f} N·m")
        if self.device_max_torque_nm is not None and abs(torque_nm) > self.device_max_torque_nm:
            return (f"over-torque: {abs(torque_nm):.0f} N·m, above the device's maximum "
                    f"allowable torque of {self.device_max_torque_nm:.0f} N·m")
        if angle_deg < -ANGLE_MARGIN_DEG or angle_deg > self.run_deg + ANGLE_MARGIN_DEG:
            return (f"angle outside the run: {angle_deg:.1f} deg (run 0-{self.run_deg:g} deg)")
        if ramp and abs(torque_error_nm) > TRACKING_ABORT_FRACTION * self.max_torque_nm:
            self._tracking_s += self.period_s
            if self._tracking_s >= TRACKING_ABORT_S:
                return (f"tracking error beyond the abort limit: {abs(torque_error_nm):.0f} N·m "
                        f"for {self._tracking_s:.2f} s (limit "
                        f"{TRACKING_ABORT_FRACTION * self.max_torque_nm:.0f} N·m)")
        else:
            self._tracking_s = 0.0
        return None
