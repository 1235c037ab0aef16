"""Device serials (issue 14, item 8): unique after NFKC case folding, so that serials which
read the same cannot name two devices; invisible and control characters refused. SQLite and
PostgreSQL."""

from __future__ import annotations

import pytest
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError

from helpers.api_builders import device_body
from valverig.db import devices
from valverig.db.errors import ConflictError, InvalidError
from valverig.db.models import Device

D = "/api/v1/devices"

# each reads as "ABC-1": case, fullwidth letters, digit and hyphen, modifier letters, a
# circled digit (NFKC), spaces around (trimmed)
SAME_AS_ABC_1 = ["abc-1", "Abc-1", "\uff21\uff22\uff23-1", "\uff41\uff42\uff43\uff0d\uff11",
                 "  abc-1  ", "\u1d2c\u1d2e\u1d9c-1", "ABC-\u2460"]
INVISIBLE = ["\u200b", "\u200c", "\u200d", "\u2060", "\ufeff", "\u00ad", "\u202e", "\u2066",
             "\u034f", "\ufe0f", "\u3164", "\t", "\n", "\r", "\x07", "\x1b", "\x7f", "\x85",
             "\u2028", "\u2029", "\U000e0041"]


def _only(r, status: int) -> dict:
    assert r.status_code == status, r.text
    detail = r.json()["detail"]
    assert len(detail) == 1, detail
    return detail[0]


def test_serials_that_read_the_same_are_one_serial(client):
    r = client.post(D, json=device_body(serial="ABC-1"))
    assert r.status_code == 201, r.text
    first = r.json()
    for serial in SAME_AS_ABC_1:
        d = _only(client.post(D, json=device_body(serial=serial)), 409)
        assert d["loc"] == ["body", "serial"] and d["type"] == "duplicate"
        assert f"device {first['id']} has the serial" in d["msg"] and "'ABC-1'" in d["msg"]
        assert d["ctx"] == {"device_id": first["id"], "serial": "ABC-1"}
    assert client.get(D).json()["total"] == 2  # the demo device and ABC-1


def test_a_serial_is_stored_as_typed(client):
    r = client.post(D, json=device_body(serial="  \uff38\uff39-9 "))
    assert r.status_code == 201, r.text
    assert r.json()["serial"] == "\uff38\uff39-9"
    assert client.get(f"{D}/{r.json()['id']}").json()["serial"] == "\uff38\uff39-9"
    d = _only(client.post(D, json=device_body(serial="xy-9")), 409)
    assert d["ctx"]["device_id"] == r.json()["id"]


def test_a_new_serial_that_reads_like_another_devices_is_a_conflict(client):
    a = client.post(D, json=device_body(serial="ABC-1")).json()
    b = client.post(D, json=device_body(serial="XYZ-2")).json()
    d = _only(client.put(f"{D}/{b['id']}", json=device_body(serial="\uff41bc-1")), 409)
    assert d["ctx"]["device_id"] == a["id"] and d["loc"] == ["body", "serial"]
    assert client.get(f"{D}/{b['id']}").json()["serial"] == "XYZ-2"
    # a device's own serial, retyped in another case, is no conflict
    r = client.put(f"{D}/{a['id']}", json=device_body(serial="abc-1"))
    assert r.status_code == 200, r.text
    assert r.json()["serial"] == "abc-1"
    assert _only(client.post(D, json=device_body(serial="ABC-1")), 409)["ctx"] == {
        "device_id": a["id"], "serial": "abc-1"}


@pytest.mark.parametrize("ch", INVISIBLE, ids=lambda c: f"U+{ord(c):04X}")
def test_invisible_and_control_characters_are_refused(client, ch):
    before = client.get(D).json()["total"]
    d = _only(client.post(D, json=device_body(serial=f"ABC{ch}-1")), 422)
    assert d["loc"] == ["body", "serial"]
    assert f"U+{ord(ch):04X}" in d["msg"] and "invisible or control character" in d["msg"]
    demo = client.get(D).json()["items"][0]
    d = _only(client.put(f"{D}/{demo['id']}", json=device_body(serial=f"DE{ch}MO")), 422)
    assert d["loc"] == ["body", "serial"]
    assert client.get(D).json()["total"] == before


def test_the_service_checks_serials_too(session):
    kw = {"model": "m", "manufacturer": "x", "actuator_type": "scotch_yoke",
          "rated_torque_nm": 1.0, "max_allowable_torque_nm": 2.0, "supply_pressure_bar": 6.0}
    with pytest.raises(InvalidError) as err:
        devices.create(session, serial="ABC\u200b-1", **kw)
    assert err.value.issues[0].loc == ("serial",)
    with pytest.raises(InvalidError, match="longer than 400"):
        devices.create(session, serial="\ufdfa" * 30, **kw)  # 30 characters, 540 once NFKC
    row = devices.create(session, serial=" ABC-1 ", **kw)
    assert (row.serial, row.serial_key) == ("ABC-1", "abc-1")
    with pytest.raises(ConflictError) as conflict:
        devices.create(session, serial="\uff21bc-1", **kw)
    assert conflict.value.ctx == {"device_id": row.id, "serial": "ABC-1"}


def test_the_database_refuses_two_devices_with_one_key(session, monkeypatch):
    """The unique index is the last word: a device written between the check and the
    insert (another transaction) still makes a 409 naming it, not a 500."""
    kw = {"model": "m", "manufacturer": "x", "actuator_type": "scotch_yoke",
          "rated_torque_nm": 1.0, "max_allowable_torque_nm": 2.0, "supply_pressure_bar": 6.0}
    first = devices.create(session, serial="RACE-1", **kw)
    real = devices._holder
    calls: list[str] = []

    def blind_first_look(s, key, but=None):  # the check before the insert sees nothing
        calls.append(key)
        return None if len(calls) == 1 else real(s, key, but)

    monkeypatch.setattr(devices, "_holder", blind_first_look)
    with pytest.raises(ConflictError) as conflict:
        devices.create(session, serial="race-1", **kw)
    assert conflict.value.ctx == {"device_id": first.id, "serial": "RACE-1"}
    assert session.scalar(select(func.count(Device.id)).where(
        Device.serial_key == "race-1")) == 1
    session.add(Device(serial="Race-1", serial_key="race-1",
                       device_model_id=first.device_model_id))
    with pytest.raises(IntegrityError):
        session.flush()


def test_serial_key_is_nfkc_casefold_without_invisibles():
    assert devices.serial_key("ABC-1") == devices.serial_key("\uff41\uff42\uff43\uff0d\uff11")
    assert devices.serial_key("Stra\u00dfe-1") == devices.serial_key("STRASSE-1")
    assert devices.serial_key("\ufb01-2") == "fi-2"  # the ligature
    assert devices.serial_key("A\u200bB") == "ab"
    assert devices.serial_key("ABC-1") != devices.serial_key("ABC\u20131")  # an en dash
