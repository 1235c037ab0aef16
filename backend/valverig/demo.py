"""Demo data for an empty database: the built-in profiles, the simulated rig ``sim-1``, a
simulated scotch-yoke device model with one unit and acceptance jobs that a good run passes
(each pins that unit, so a run is queued without a serial).

Idempotent: each kind is seeded only while its table is empty.
"""

from __future__ import annotations

import logging

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from valverig.auth.principal import SYSTEM
from valverig.criteria import Criteria
from valverig.db import audit, device_models, devices, jobs, profiles, rigs
from valverig.db.models import Device, Job, Profile, Rig, utcnow
from valverig.physics.parameters import PositionerParameters, RigParameters
from valverig.physics.profiles import builtin_names, builtin_profile
from valverig.physics.sequence import default_sequence, parse_sequence

log = logging.getLogger(__name__)

SIM_RIG = "sim-1"
DEMO_SERIAL = "DEMO-SY-5000"
DEMO_JOB = "demo acceptance: paper-nominal"
DEMO_STEP_JOB = "demo step series: ISA-75.25.01 steps at 25, 50, 75 %"
DEMO_LOOP_JOB = "demo ramp loop: dead band and hysteresis"
DEMO_ENDURANCE_JOB = "demo endurance: 20 cycles"
DEMO_STEP_SEQUENCE = [{"type": "step_series", "positions_deg": [22.5, 45.0, 67.5],
                       "step_sizes_pct": [0.5, 1.0, 2.0, 5.0, 10.0],
                       "directions": ["up", "down"], "settle_s": 4.0, "reversal_s": 3.0}]
DEMO_LOOP_SEQUENCE = [{"type": "ramp_loop", "from_deg": 20.0, "to_deg": 70.0,
                       "speed_deg_s": 0.5, "hold_s": 2.0}]
DEMO_ENDURANCE_SEQUENCE = [{"type": "cycles", "count": 20, "dwell_s": 1.5}]
# timing only: the stick/slip actuator cannot resolve the 0.5-1 % steps (its friction jump
# is of the order of a degree, physics.md sec. 8.3), which the per-step table shows
DEMO_STEP_CRITERIA = Criteria.model_validate({"metrics": {
    "step_t86_max_s": {"max": 3.0, "marginal": 0.5},
    "step_dead_time_max_s": {"max": 1.0, "marginal": 0.25},
}})
DEMO_LOOP_CRITERIA = Criteria.model_validate({"metrics": {
    "dead_band_hysteresis_pct": {"max": 5.0, "marginal": 1.0},
    "dynamic_error_band_pct": {"max": 8.0},
}})
DEMO_ENDURANCE_CRITERIA = Criteria.model_validate({
    # scalar limits, not the per-stroke window (40 rows would not fit the one-page report)
    "metrics": {
        "stroke_time_max_s": {"min": 8.0, "max": 14.0},
        "cycles_completed": {"min": 20},
        "torque_margin_min": {"min": 1.25, "marginal": 0.25},
        "stroke_time_drift_s": {"nominal": 0.0, "tolerance": 1.0, "marginal": 0.25},
    },
})
DEMO_CRITERIA = Criteria.model_validate({
    "torque_rms_error_pct": {"max": 5.0, "marginal_above": 4.0},
    "torque_peak_error_pct": {"max": 15.0},
    "stroke_time_s": {"min": 8.0, "max": 14.0},
    "final_position_error_deg": {"max": 1.0},
})


# the first word of each entry seed() returns -> the audit trail's target type
_SEEDED_TYPES = {"rig": "rigs", "built-in": "profiles", "device": "devices", "demo": "jobs"}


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
        model = device_models.create(
            session, model="SY-5000 (simulated)",
            manufacturer="valverig demo", actuator_type="scotch_yoke",
            description="simulated pneumatic single-acting scotch-yoke actuator with a PI "
                        "positioner (physics defaults)",
            # 7.8 kN·m after static yoke friction at 6 bar (physics.md sec. 9): rated 7000,
            # so the paper-nominal profile passes the sizing check with the default 1.25
            rated_torque_nm=7000.0, max_allowable_torque_nm=7500.0, supply_pressure_bar=6.0,
            simulation=PositionerParameters(),
        )
        devices.create(session, serial=DEMO_SERIAL, device_model_id=model.id)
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
            for name, desc, seq, crit in (
                (DEMO_STEP_JOB, "step responses up and down at three positions "
                 "(0.5-10 % of span), strategy B", DEMO_STEP_SEQUENCE, DEMO_STEP_CRITERIA),
                (DEMO_LOOP_JOB, "slow loop 20-70 deg at 0.5 deg/s, strategy B",
                 DEMO_LOOP_SEQUENCE, DEMO_LOOP_CRITERIA),
                (DEMO_ENDURANCE_JOB, "20 open/close cycles (ISO 22153 / EN 15714 style), "
                 "strategy B", DEMO_ENDURANCE_SEQUENCE, DEMO_ENDURANCE_CRITERIA),
            ):
                jobs.create(session, name=name, description=desc, profile_id=profile_id,
                            device_id=device_id, strategy="pressure_limitation",
                            sequence=parse_sequence(seq), criteria=crit,
                            controller_overrides={})
            done.append("demo jobs")
    now = utcnow()
    for what in done:
        log.info("seeded %s", what)
        # the demo data is a write like any other: the audit trail says who made it
        audit.record(session, actor=SYSTEM, action="seed_demo_data",
                     target_type=_SEEDED_TYPES[what.split()[0]], target_id=None,
                     client_address=None, at=now, details={"seeded": what})
    return done
