"""Migration 0008 (issue 14, item 8): devices stored before it get their ``serial_key``;
serials that older versions let in although they read the same (case, fullwidth, invisible
characters) do not make it crash: the oldest keeps the plain key, later ones a suffixed one.
SQLite and PostgreSQL, on a database made at the revision before."""

from __future__ import annotations

import importlib.util
from datetime import UTC, datetime

import pytest
from alembic import command
from alembic.script import ScriptDirectory
from sqlalchemy import MetaData, Table, insert, inspect, select

from valverig.db import devices, migrate
from valverig.db.errors import ConflictError
from valverig.db.models import Job
from valverig.db.session import make_engine, make_sessionmaker, transaction
from valverig.demo import DEMO_SERIAL, seed

REVISION = "0008"
# id -> serial, as versions before 0008 let them in (serials compared exactly)
LEGACY = {101: "ABC-1", 102: "abc-1", 103: "\uff21\uff22\uff23-1", 104: "XYZ\u200b-9",
          105: "xyz-9", 106: "\u200b", 107: "abc-1#102", 108: "\ufdfa" * 30,
          109: "\ufdfa" * 30 + "x", 110: "Stra\u00dfe-1", 111: "STRASSE-1"}


def _migration():
    path = migrate.MIGRATIONS_DIR / "versions" / "0008_device_serial_key.py"
    spec = importlib.util.spec_from_file_location("migration_0008", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_devices_stored_before_0008_get_unique_keys(empty_url):
    url = empty_url
    before = ScriptDirectory.from_config(migrate.alembic_config()).get_revision(
        REVISION).down_revision
    assert isinstance(before, str)
    engine = make_engine(url)
    try:
        # the demo data at head, then down to the revision before: jobs refer to a device
        # while its table loses and regains the column (no table copy on SQLite)
        migrate.upgrade(engine)
        with transaction(make_sessionmaker(engine)) as s:
            seed(s)
        command.downgrade(migrate.alembic_config(engine), before)
        assert "serial_key" not in {c["name"] for c in inspect(engine).get_columns("devices")}
        now = datetime(2026, 1, 1, tzinfo=UTC)
        # the devices table as the revision before has it (the models' is today's)
        legacy_devices = Table("devices", MetaData(), autoload_with=engine)
        with engine.begin() as conn:
            for device_id, serial in LEGACY.items():
                conn.execute(insert(legacy_devices).values(
                    id=device_id, serial=serial, model="m", manufacturer="x",
                    actuator_type="scotch_yoke", description="", rated_torque_nm=1.0,
                    max_allowable_torque_nm=2.0, supply_pressure_bar=6.0, revision=1,
                    retired=False, created_at=now, updated_at=now))
        migrate.upgrade(engine, REVISION)
        keyed = Table("devices", MetaData(), autoload_with=engine)  # now with serial_key
        with engine.connect() as conn:
            rows = {d.id: d for d in conn.execute(select(keyed))}
            jobs = conn.scalar(select(Job.id).limit(1))
        assert jobs is not None  # the demo jobs survived both ways
        assert {i: rows[i].serial for i in LEGACY} == LEGACY  # serials stay as typed
        long = devices.serial_key("\ufdfa" * 30)
        assert len(long) == 540
        assert {i: rows[i].serial_key for i in LEGACY} == {
            101: "abc-1", 102: "abc-1#102#", 103: "abc-1#103", 104: "xyz-9", 105: "xyz-9#105",
            106: "#106", 107: "abc-1#102", 108: long[:388] + "#108",
            109: long[:388] + "#109", 110: "strasse-1", 111: "strasse-1#111"}
        demo = next(d for d in rows.values() if d.serial == DEMO_SERIAL)
        assert demo.serial_key == devices.serial_key(DEMO_SERIAL)
        # from now on (today's code, at head), a serial that reads like an older one names
        # the oldest
        migrate.upgrade(engine)
        kw = {"model": "m", "manufacturer": "x", "actuator_type": "scotch_yoke",
              "rated_torque_nm": 1.0, "max_allowable_torque_nm": 2.0,
              "supply_pressure_bar": 6.0}
        with make_sessionmaker(engine)() as s, pytest.raises(ConflictError) as err:
            devices.create(s, serial="\uff41bc-1", **kw)
        assert err.value.ctx == {"device_id": 101, "serial": "ABC-1"}
        # a device whose key got a suffix keeps it while its serial stays the same
        with transaction(make_sessionmaker(engine)) as s:
            row = devices.replace(s, 102, simulation=None, model="m2",
                                  **{k: v for k, v in kw.items() if k != "model"},
                                  serial="abc-1", description="")
            assert row.serial_key == "abc-1#102#"
        command.downgrade(migrate.alembic_config(engine), before)
        assert migrate.upgrade(engine, REVISION) == REVISION
        assert migrate.upgrade(engine) == migrate.head_revision()
    finally:
        engine.dispose()


def test_the_migrations_key_is_the_services_key():
    """The migration holds a frozen copy of ``serial_key``: as of this revision, the same."""
    frozen = _migration().serial_key
    samples = [*LEGACY.values(), DEMO_SERIAL, " SN-0001 ", "\u1d2c\u1d2e\u1d9c-1", "\ufb01-2",
               "A\u034fB\ufe0fC\u3164", "\u0130stanbul-1", "\u212b-3", "\u00c5-3"]
    assert [frozen(s) for s in samples] == [devices.serial_key(s) for s in samples]


def test_backfill_keys_are_unique_whatever_the_collisions():
    keys = _migration().backfill_keys([(3, "a"), (1, "A"), (2, "\uff41"), (4, "a#2"),
                                       (5, "a#2#")])
    assert keys[1] == "a" and len(set(keys.values())) == 5
