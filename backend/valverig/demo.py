"""Demo data for an empty database: the built-in profiles, the simulated rig ``sim-1``, a
simulated scotch-yoke device and an acceptance job that a good run passes.

Idempotent: each kind is seeded only while its table is empty.
"""

from __future__ import annotations

import logging

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from valverig.criteria import Criteria
from valverig.db import devices, jobs, profiles, rigs
from valverig.db.models import Device, Job, Profile, Rig
from valverig.physics.parameters import PositionerParameters, RigParameters
from valverig.physics.profiles import builtin_names, builtin_profile
from valverig.physics.sequence import default_sequence

log = logging.getLogger(__name__)

SIM_RIG = "sim-1"
DEMO_SERIAL = "DEMO-SY-5000"
DEMO_JOB = "demo acceptance: paper-nominal"
DEMO_CRITERIA = Criteria.model_validate({
    "torque_rms_error_pct": {"max": 5.0, "marginal_above": 4.0},
    "torque_peak_error_pct": {"max": 15.0},
    "stroke_time_s": {"min": 8.0, "max": 14.0},
    "final_position_error_deg": {"max": 1.0},
})


def _empty(session: Session, model: type) -> bool:
    return not session.scalar(select(func.count()).select_from(model))


def seed(session: Session) -> list[str]:
    """Seed what is missing; return what was seeded (for the log)."""
    done: list[str] = []
    if _empty(session, Rig):
        rigs.put(session, SIM_RIG, simulated=True, parameters=RigParameters(),
                 description="simulated rig (plant and positioner models), paper defaults")
        done.append(f"rig {SIM_RIG}")
    if _empty(session, Profile):
        for name in builtin_names():
            profiles.create(session, profile=builtin_profile(name), source="builtin")
        done.append("built-in profiles " + ", ".join(builtin_names()))
    if _empty(session, Device):
        devices.create(
            session, serial=DEMO_SERIAL, model="SY-5000 (simulated)",
            manufacturer="valverig demo", actuator_type="scotch_yoke",
            description="simulated pneumatic single-acting scotch-yoke actuator with a PI "
                        "positioner (physics defaults)",
            rated_torque_nm=7000.0, max_allowable_torque_nm=7500.0, supply_pressure_bar=6.0,
            simulation=PositionerParameters(),
        )
        done.append(f"device {DEMO_SERIAL}")
    if _empty(session, Job):
        profile_id = session.scalar(select(Profile.id).where(Profile.name == "paper-nominal")
                                    .order_by(Profile.version.desc()))
        device_id = session.scalar(select(Device.id).where(Device.serial == DEMO_SERIAL))
        if profile_id is not None and device_id is not None:
            jobs.create(session, name=DEMO_JOB,
                        description="nominal open/close stroke under the paper's default "
                                    "profile, strategy B (pressure limitation)",
                        profile_id=profile_id, device_id=device_id,
                        strategy="pressure_limitation", sequence=default_sequence(),
                        criteria=DEMO_CRITERIA, controller_overrides={})
            done.append("demo job")
    for what in done:
        log.info("seeded %s", what)
    return done
