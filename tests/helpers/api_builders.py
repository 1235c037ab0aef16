"""Request bodies for the API tests."""

from __future__ import annotations

from typing import Any

import numpy as np


def profile_body(name: str = "test-valve", n: int = 91, run_deg: float = 90.0,
                 scale: float = 1.0, **extra: Any) -> dict[str, Any]:
    a = np.linspace(0.0, run_deg, n)
    opening = (3000.0 + 1000.0 * np.cos(a / run_deg * np.pi)) * scale
    closing = (2800.0 + 900.0 * np.cos(a / run_deg * np.pi)) * scale
    return {"name": name, "description": "test profile", "valve_type": "ball",
            "opening": {"angle_deg": a.tolist(), "torque_nm": opening.tolist()},
            "closing": {"angle_deg": a.tolist(), "torque_nm": closing.tolist()}, **extra}


def device_body(serial: str = "SN-0001", **extra: Any) -> dict[str, Any]:
    return {"serial": serial, "model": "SY-1", "manufacturer": "ACME",
            "actuator_type": "scotch_yoke", "rated_torque_nm": 5000.0,
            "max_allowable_torque_nm": 7000.0, "supply_pressure_bar": 6.0, **extra}


def job_body(profile_id: int, device_id: int, **extra: Any) -> dict[str, Any]:
    return {"name": "acceptance", "profile_id": profile_id, "device_id": device_id,
            "strategy": "pressure_limitation",
            "criteria": {"torque_rms_error_pct": {"max": 5, "marginal_above": 4}},
            **extra}


def ids_by(client: Any, path: str, key: str) -> dict[str, int]:
    items = client.get(path, params={"limit": 500, "include_retired": True}).json()["items"]
    return {it[key]: it["id"] for it in items}


def demo_ids(client: Any) -> dict[str, int]:
    profiles = ids_by(client, "/api/v1/profiles", "name")
    devices = ids_by(client, "/api/v1/devices", "serial")
    jobs = client.get("/api/v1/jobs").json()["items"]
    return {**{f"profile:{k}": v for k, v in profiles.items()},
            "device": devices["DEMO-SY-5000"], "job": jobs[0]["id"]}
