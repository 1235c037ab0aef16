"""Who and what a run was: the identity printed on its report and written into its MDF4
header, taken from the run's row and the snapshot it ran with (no SQL here)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from datetime import datetime
from typing import Any


@dataclass(frozen=True)
class RunIdentity:
    run_id: int
    status: str
    verdict: str | None
    device_serial: str
    device_model: str
    profile_name: str
    profile_version: int | None
    job_name: str
    job_id: int | None
    job_revision: int | None
    rig: str
    operator: str | None
    strategy: str
    software_version: str
    dbc_version: str | None
    started_at: datetime | None
    finished_at: datetime | None
    abort_reason: str | None
    calibration: str = "not recorded (queued before calibration records)"
    calibration_expired: bool = False
    validity: str | None = None  # valverig.validity: valid | degraded | invalid (None: not judged)
    validity_reasons: tuple[str, ...] = ()

    @classmethod
    def from_run(cls, *, run_id: int, status: str, verdict: str | None, rig: str,
                 operator: str | None, strategy: str, software_version: str,
                 started_at: datetime | None, finished_at: datetime | None,
                 abort_reason: str | None, snapshot: Mapping[str, Any],
                 validity: str | None = None,
                 validity_reasons: list[str] | None = None) -> RunIdentity:
        dev = snapshot.get("device") or {}
        prof = snapshot.get("profile") or {}
        job = snapshot.get("job") or {}
        return cls(run_id=run_id, status=status, verdict=verdict,
                   device_serial=str(dev.get("serial", "?")),
                   device_model=str(dev.get("model", "?")),
                   profile_name=str(prof.get("name", "?")),
                   profile_version=prof.get("version"),
                   job_name=str(job.get("name", "?")), job_id=job.get("id"),
                   job_revision=job.get("revision"), rig=rig, operator=operator,
                   strategy=strategy, software_version=software_version,
                   dbc_version=snapshot.get("dbc_version"), started_at=started_at,
                   finished_at=finished_at, abort_reason=abort_reason,
                   validity=validity, validity_reasons=tuple(validity_reasons or ()),
                   **_calibration(snapshot.get("calibration")))

    @property
    def profile_label(self) -> str:
        return f"{self.profile_name} v{self.profile_version}" if self.profile_version else \
            self.profile_name

    @property
    def job_label(self) -> str:
        rev = f" rev {self.job_revision}" if self.job_revision else ""
        return f"{self.job_name} (job {self.job_id}{rev})" if self.job_id else self.job_name


def _calibration(cal: Mapping[str, Any] | None) -> dict[str, Any]:
    """The calibration line of the report from the snapshot's calibration state."""
    if not cal:
        return {}
    state = str(cal.get("state", "?"))
    sensors = cal.get("sensors") or []
    due = ", ".join(f"{s.get('sensor')} {s.get('certificate_id')} due {s.get('due_on')}"
                    + (" EXPIRED" if s.get("status") == "expired" else "") for s in sensors)
    text = {"none": "no calibration records for this rig",
            "valid": "valid", "incomplete": "incomplete (missing: "
            + ", ".join(cal.get("missing_sensors") or []) + ")",
            "expired": "EXPIRED (" + ", ".join(cal.get("expired_sensors") or []) + ")"
            }.get(state, state)
    return {"calibration": text + (f"; {due}" if due else ""),
            "calibration_expired": bool(cal.get("expired"))}


def local_time(t: datetime | None) -> str:
    """``2026-12-13 07:23:52 +01:00``: the service's local time with its UTC offset."""
    if t is None:
        return "-"
    local = t.astimezone()
    off = local.strftime("%z")
    return local.strftime("%Y-%m-%d %H:%M:%S ") + (f"{off[:3]}:{off[3:]}" if off else "")
