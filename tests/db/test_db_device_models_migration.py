"""Migration 0011 (issue 17, item 1): every device stored before it becomes a device model
(same id, same type data) plus itself as that model's unit; every job tests its device's
model and pins its device; stored runs keep their unit and their snapshots read as before.
SQLite and PostgreSQL, on a database at the revision before, with rows written in the shape
of that revision (its tables as reflected, version 1 snapshots as the service stored them)."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path

import pytest
from alembic import command
from sqlalchemy import MetaData, Table, func, insert, inspect, select, text

from valverig.criteria import Criteria
from valverig.db import device_models, devices, jobs, migrate, profiles
from valverig.db.models import Device, DeviceModel, Job, Run
from valverig.db.session import make_engine, make_sessionmaker, transaction
from valverig.demo import seed
from valverig.physics.parameters import PositionerParameters, RigParameters
from valverig.physics.profiles import builtin_profile
from valverig.physics.sequence import default_sequence
from valverig.services import run_queue
from valverig.snapshot import read_snapshot, run_spec

BEFORE = "0010"
DATA = Path(__file__).parents[1] / "data" / "snapshots"
NOW = datetime(2026, 12, 1, 8, 0, tzinfo=UTC)
SIM = PositionerParameters(kp_per_rad=25.0).model_dump(mode="json")
# id -> the device as revision 0010 stored it
LEGACY = {
    1: dict(serial="DEMO-SY-5000", serial_key="demo-sy-5000", model="SY-5000 (simulated)",
            manufacturer="valverig demo", actuator_type="scotch_yoke", description="demo",
            rated_torque_nm=7000.0, max_allowable_torque_nm=7500.0, supply_pressure_bar=6.0,
            simulation=SIM, revision=3, retired=False),
    2: dict(serial="RP-1", serial_key="rp-1", model="RP-200", manufacturer="ACME",
            actuator_type="rack_and_pinion", description="", rated_torque_nm=2000.0,
            max_allowable_torque_nm=2500.0, supply_pressure_bar=5.5, simulation=None,
            revision=1, retired=False),
    # the same type as device 2, a unit of its own model after the migration (nothing merged)
    3: dict(serial="RP-2", serial_key="rp-2", model="RP-200", manufacturer="ACME",
            actuator_type="rack_and_pinion", description="", rated_torque_nm=2000.0,
            max_allowable_torque_nm=2500.0, supply_pressure_bar=5.5, simulation=None,
            revision=2, retired=True),
}


def _snapshot(name: str, device_id: int, job_id: int) -> dict:
    snap = json.loads((DATA / f"{name}.json").read_text())
    snap["device"] = {**snap["device"], "id": device_id, "serial": LEGACY[device_id]["serial"]}
    snap["job"] = {**snap["job"], "id": job_id}
    return snap


def _build_at_0010(engine) -> dict[int, dict]:
    """Rows at revision 0010: a rig and a profile (tables 0011 does not change, written with
    today's models), devices, jobs and runs written through the tables as 0010 has them."""
    migrate.upgrade(engine, BEFORE)
    with transaction(make_sessionmaker(engine)) as s:
        profile_id = profiles.create(s, profile=builtin_profile("paper-nominal"),
                                     source="builtin").id
    meta = MetaData()
    t = {n: Table(n, meta, autoload_with=engine) for n in ("devices", "jobs", "runs", "rigs")}
    # the rig through its table as 0010 has it too (later revisions add columns to rigs)
    with engine.begin() as conn:
        rig_id = conn.execute(insert(t["rigs"]).values(
            name="sim-1", description="", simulated=True,
            parameters=RigParameters().model_dump(mode="json"), status="offline", revision=1,
            created_at=NOW, updated_at=NOW).returning(t["rigs"].c.id)).scalar_one()
    assert {"model", "rated_torque_nm", "simulation"} <= set(t["devices"].c.keys())
    snaps = {}
    with engine.begin() as conn:
        for device_id, row in LEGACY.items():
            conn.execute(insert(t["devices"]).values(id=device_id, created_at=NOW,
                                                     updated_at=NOW, **row))
        for job_id, device_id in ((10, 1), (11, 2)):
            conn.execute(insert(t["jobs"]).values(
                id=job_id, name=f"job {job_id}", description="", profile_id=profile_id,
                device_id=device_id, strategy="pressure_limitation",
                sequence=[{"type": "stroke"}], sequence_steps=1, sequence_segments=4,
                sequence_duration_s=25.0, criteria={}, controller_overrides={},
                safety_factor=None, revision=1, retired=False, created_at=NOW,
                updated_at=NOW))
        for run_id, (name, device_id, job_id) in {
                100: ("v1_demo_job_sim1", 1, 10),
                101: ("v1_custom_job_default_actuator", 2, 11),
                102: ("v1_custom_job_default_actuator", 3, 11)}.items():
            snaps[run_id] = _snapshot(name, device_id, job_id)
            conn.execute(insert(t["runs"]).values(
                id=run_id, job_id=job_id, profile_id=profile_id, device_id=device_id,
                rig_id=rig_id, status="finished", verdict="pass", strategy="pressure_limitation",
                cancel_requested=False, queued_at=NOW, started_at=NOW, finished_at=NOW,
                operator="tech", software_version="0.1.0", expected_duration_s=25.0,
                metrics={"torque_rms_error_pct": 1.0}, snapshot=snaps[run_id]))
        if engine.dialect.name == "postgresql":  # explicit ids: move the sequences past them
            for name in ("devices", "jobs", "runs"):
                conn.execute(text(f"SELECT setval(pg_get_serial_sequence('{name}', 'id'), "
                                  f"(SELECT MAX(id) FROM {name}))"))
    return snaps


def test_devices_become_models_and_units_jobs_and_runs_keep_their_meaning(empty_url):
    engine = make_engine(empty_url)
    try:
        snaps = _build_at_0010(engine)
        assert migrate.upgrade(engine) == migrate.head_revision()
        assert "model" not in {c["name"] for c in inspect(engine).get_columns("devices")}
        with make_sessionmaker(engine)() as s:
            models = {m.id: m for m in s.scalars(select(DeviceModel))}
            units = {d.id: d for d in s.scalars(select(Device))}
            # each device: a model of its own with its id and type data, and itself its unit
            assert set(models) == set(units) == set(LEGACY)
            for i, old in LEGACY.items():
                m, u = models[i], units[i]
                assert u.device_model_id == i
                assert (u.serial, u.serial_key, u.revision, u.retired) == (
                    old["serial"], old["serial_key"], old["revision"], old["retired"])
                for k in ("model", "manufacturer", "actuator_type", "description",
                          "rated_torque_nm", "max_allowable_torque_nm",
                          "supply_pressure_bar", "simulation"):
                    assert getattr(m, k) == old[k], k
                    assert getattr(u, k) == old[k], k  # read through, as devices had them
                assert (m.revision, m.retired) == (old["revision"], old["retired"])
            # jobs: the device's model, the device pinned
            assert {j.id: (j.device_model_id, j.device_id) for j in s.scalars(select(Job))} == {
                10: (1, 1), 11: (2, 2)}
            # runs: the same unit; the snapshot as stored, read with the same meaning
            for run_id, stored in snaps.items():
                run = s.scalar(select(Run).where(Run.id == run_id))
                assert run is not None and run.device_id == stored["device"]["id"]
                assert run.snapshot == stored
                snap = read_snapshot(run.snapshot)
                assert snap.device.serial == stored["device"]["serial"]
                assert snap.device.rated_torque_nm == stored["device"]["rated_torque_nm"]
                assert snap == read_snapshot(stored)
                spec, then = run_spec(run.snapshot, seed=3), run_spec(stored, seed=3)
                assert (spec.positioner, spec.controller, spec.rig, spec.sequence) == (
                    then.positioner, then.controller, then.rig, then.sequence)
                assert run.lot_id is None and run.device.serial == stored["device"]["serial"]
        with transaction(make_sessionmaker(engine)) as s:
            # the id sequence continues after the copied ids (PostgreSQL)
            new = devices.create(s, serial="NEW-1", model="N", manufacturer="x",
                                 actuator_type="electric", rated_torque_nm=1.0,
                                 max_allowable_torque_nm=2.0, supply_pressure_bar=6.0)
            assert new.device_model_id == max(LEGACY) + 1
            # a migrated job queues as before: no serial, its pinned unit, the model's data
            run = run_queue.queue(s, job_id=10, rig_name=None, control_rate_hz=500.0)
            assert run.device_id == 1
            snap = read_snapshot(run.snapshot)
            assert (snap.device.id, snap.device.serial, snap.device.device_model_id) == (
                1, "DEMO-SY-5000", 1)
            assert snap.device.simulation == SIM
            job = jobs.get(s, 11)
            assert job.device_model.model == "RP-200"
        # and down again: one table of devices, each with its model's data
        command.downgrade(migrate.alembic_config(engine), BEFORE)
        meta = MetaData()
        old_devices = Table("devices", meta, autoload_with=engine)
        with engine.connect() as conn:
            rows = {r.id: r for r in conn.execute(select(old_devices))}
            assert conn.scalar(select(func.count()).select_from(
                Table("runs", meta, autoload_with=engine))) == 4
        assert rows[1].model == "SY-5000 (simulated)" and rows[1].simulation == SIM
        assert rows[4].serial == "NEW-1"
        assert migrate.upgrade(engine) == migrate.head_revision()
    finally:
        engine.dispose()


def test_a_job_of_a_model_without_units_refuses_the_downgrade(empty_url):
    engine = make_engine(empty_url)
    try:
        migrate.upgrade(engine)
        with transaction(make_sessionmaker(engine)) as s:
            seed(s)
            m = device_models.create(s, model="X", manufacturer="x", actuator_type="electric",
                                     rated_torque_nm=1e4, max_allowable_torque_nm=2e4,
                                     supply_pressure_bar=6.0)
            jobs.create(s, name="no unit", profile_id=jobs.get(s, 1).profile_id,
                        device_model_id=m.id, strategy="flow_control",
                        sequence=default_sequence(), criteria=Criteria(),
                        controller_overrides={})
        command.downgrade(migrate.alembic_config(engine), "0011")  # the later ones go
        with pytest.raises(RuntimeError, match="without a unit"):
            command.downgrade(migrate.alembic_config(engine), BEFORE)
        assert migrate.current_revision(engine) == "0011"  # 0011's downgrade refused
    finally:
        engine.dispose()
