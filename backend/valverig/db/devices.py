"""Devices under test: units, each a serial of a device model (:mod:`.device_models`).

A unit is created with its model's id, or (clients written before device models) with the
type fields, which name the model that has exactly them or a new one
(:func:`resolve_model`). It is also registered on the fly when a run is queued for a serial
no unit has (:func:`register`).

A serial is stored as typed (trimmed), and is unique by its *key*: the serial under Unicode
NFKC case folding (:func:`serial_key`), so that "ABC-1", "abc-1" and the fullwidth "ＡＢＣ-1",
which a person reads as one serial, cannot name two devices. Characters that nobody sees or
types on purpose (control and format characters such as U+200B ZERO WIDTH SPACE, and the
other default-ignorable code points) are refused in a serial (:func:`serial_problem`): they
would make two serials that look the same differ.
"""

from __future__ import annotations

import unicodedata
from collections.abc import Callable
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from valverig.errors import Issue
from valverig.physics.parameters import PositionerParameters

from . import device_models
from .common import check_revision, set_retired_row
from .errors import ConflictError, InvalidError, NotFoundError
from .models import SERIAL_KEY_LENGTH, Device, DeviceModel, utcnow

# the type fields a client may still send for a device (all but description and simulation
# required then); they name a model (resolve_model)
TYPE_FIELDS = device_models.FIELDS
REQUIRED_TYPE_FIELDS = tuple(k for k in TYPE_FIELDS if k != "description")

# control (Cc), format (Cf: U+200B-U+200F, U+2060, U+FEFF, bidi controls, ...), surrogate
# (Cs), unassigned (Cn: a later Unicode could give it a different key) and the line and
# paragraph separators
_REFUSED_CATEGORIES = frozenset({"Cc", "Cf", "Cs", "Cn", "Zl", "Zp"})
# default-ignorable code points outside those categories (Unicode's DerivedCoreProperties):
# the combining grapheme joiner, Hangul fillers, Khmer inherent vowels, Mongolian and other
# variation selectors; all render as nothing
_IGNORABLE_RANGES = ((0x034F, 0x034F), (0x115F, 0x1160), (0x17B4, 0x17B5), (0x180B, 0x180F),
                     (0x3164, 0x3164), (0xFE00, 0xFE0F), (0xFFA0, 0xFFA0),
                     (0xE0100, 0xE01EF))


def _invisible(ch: str) -> bool:
    code = ord(ch)
    return (unicodedata.category(ch) in _REFUSED_CATEGORIES
            or any(lo <= code <= hi for lo, hi in _IGNORABLE_RANGES))


def serial_key(serial: str) -> str:
    """The form in which serials are compared, after Unicode's NFKC_Casefold: without
    invisible characters, NFKC, case-folded, NFKC again (case folding can undo NFKC).
    Migration 0008 computed the stored keys with a frozen copy of this function: changing
    it needs a new migration that recomputes them (a test compares the two)."""
    visible = "".join(ch for ch in serial.strip() if not _invisible(ch))
    return unicodedata.normalize(
        "NFKC", unicodedata.normalize("NFKC", visible).casefold())


def serial_problem(serial: str) -> str | None:
    """Why ``serial`` cannot be a device's serial, or None."""
    for ch in serial:
        if _invisible(ch):
            name = unicodedata.name(ch, "")
            return (f"must not contain the invisible or control character U+{ord(ch):04X}"
                    + (f" ({name})" if name else ""))
    if not serial_key(serial):
        return "must not be blank"
    if len(serial_key(serial)) > SERIAL_KEY_LENGTH:
        return (f"is longer than {SERIAL_KEY_LENGTH} characters once normalised "
                "(NFKC expands some characters)")
    return None


def _check_serial(serial: str) -> str:
    serial = serial.strip()
    problem = serial_problem(serial)
    if problem:
        raise InvalidError([Issue(("serial",), problem)])
    return serial


def _duplicate(serial: str, holder: Device) -> ConflictError:
    same = "" if holder.serial == serial else f" ({holder.serial!r})"
    return ConflictError(
        [Issue(("serial",), f"device {holder.id} has the serial {serial!r}{same}: serials "
                            "are compared ignoring case and Unicode compatibility forms "
                            "(fullwidth letters, ligatures)")],
        type="duplicate", ctx={"device_id": holder.id, "serial": holder.serial})


def _holder(session: Session, key: str, but: int | None = None) -> Device | None:
    """The device whose serial has ``key``, other than ``but``."""
    stmt = select(Device).where(Device.serial_key == key)
    if but is not None:
        stmt = stmt.where(Device.id != but)
    return session.scalar(stmt)


def _write(session: Session, row: Device, change: Callable[[], None]) -> None:
    """Apply ``change`` to ``row`` and flush, inside a savepoint: when the unique index
    refuses the serial (another transaction took its key between our check and this write),
    the savepoint alone is rolled back and the answer is a 409 naming that device. The
    change must happen inside the savepoint: SQLAlchemy cannot undo a failed flush of
    changes made before it began, and would doom the whole transaction."""
    try:
        with session.begin_nested():
            change()
            session.flush()
    except IntegrityError as err:
        holder = _holder(session, row.serial_key, but=row.id)
        if holder is None:
            raise
        raise _duplicate(row.serial, holder) from err


def resolve_model(session: Session, *, device_model_id: int | None,
                  simulation: PositionerParameters | None, current: DeviceModel | None = None,
                  **type_fields: Any) -> tuple[DeviceModel, bool]:
    """The model a device is to be a unit of, and whether it was created: the one named by
    ``device_model_id``, or (type fields instead) ``current`` when it has exactly them, else
    the model (not retired) that has exactly them, else a new one. 422 naming the field for
    both or neither, or some type fields missing."""
    given = {k: v for k, v in type_fields.items() if v is not None}
    if device_model_id is not None:
        if given or simulation is not None:
            raise InvalidError([Issue(("device_model_id",), "give device_model_id or the type "
                                      "fields (" + ", ".join(sorted(given) or ["simulation"])
                                      + "), not both: a device model's fields are changed "
                                      "with PUT /device-models/{id}")])
        if current is not None and current.id == device_model_id:
            return current, False  # a unit stays with its model, retired or not
        return device_models.referenced(session, device_model_id), False
    if not given:
        raise InvalidError([Issue(("device_model_id",), "Field required: give the id of the "
                                  "device model this unit is of (GET /device-models); or, as "
                                  "before device models, the type fields (model, "
                                  "manufacturer, ...)")], type="missing")
    missing = [k for k in REQUIRED_TYPE_FIELDS if k not in given]
    if missing:
        raise InvalidError([Issue((k,), "Field required (or give device_model_id instead of "
                                  "the type fields)") for k in missing], type="missing")
    fields = {"description": "", **given}
    if current is not None and _same_type(current, fields, simulation):
        return current, False
    return device_models.find_or_create(session, simulation=simulation, **fields)


def _same_type(model: DeviceModel, fields: dict[str, Any],
               simulation: PositionerParameters | None) -> bool:
    sim = None if simulation is None else simulation.model_dump(mode="json")
    return (all(getattr(model, k) == fields[k] for k in TYPE_FIELDS)
            and model.simulation == sim)


def find(session: Session, serial: str) -> Device | None:
    """The unit whose serial reads as ``serial`` (normalised: :func:`serial_key`)."""
    return _holder(session, serial_key(serial))


def register(session: Session, *, serial: str, device_model: DeviceModel) -> Device:
    """A new unit of ``device_model`` (409 when its serial is taken meanwhile)."""
    serial = _check_serial(serial)
    row = Device(serial=serial, serial_key=serial_key(serial), device_model=device_model,
                 revision=1)
    _write(session, row, lambda: session.add(row))
    return row


def create_unit(session: Session, *, serial: str, device_model_id: int | None = None,
                simulation: PositionerParameters | None = None, **type_fields: Any
                ) -> tuple[Device, bool]:
    """A new unit and whether its model was created with it (type fields, no model had
    them). 409 when the serial exists."""
    serial = _check_serial(serial)
    key = serial_key(serial)
    holder = _holder(session, key)
    if holder is not None:
        raise _duplicate(serial, holder)
    model, created = resolve_model(session, device_model_id=device_model_id,
                                   simulation=simulation, **type_fields)
    row = Device(serial=serial, serial_key=key, device_model=model, revision=1)
    _write(session, row, lambda: session.add(row))
    return row, created


def create(session: Session, *, serial: str, device_model_id: int | None = None,
           simulation: PositionerParameters | None = None, **type_fields: Any) -> Device:
    return create_unit(session, serial=serial, device_model_id=device_model_id,
                       simulation=simulation, **type_fields)[0]


def replace(session: Session, device_id: int, *, if_match: int | None = None, serial: str,
            device_model_id: int | None = None, simulation: PositionerParameters | None = None,
            **type_fields: Any) -> Device:
    """Replace the unit's serial and model. With type fields instead of ``device_model_id``
    (clients written before device models): the unit keeps its model when it has exactly
    them, else becomes a unit of the model that has them (or a new one); the model it leaves
    is not changed (its other units, and archived runs, keep what it says)."""
    row = get(session, device_id)
    check_revision(f"device {device_id}", row.revision, if_match)
    serial = _check_serial(serial)
    key = row.serial_key
    # a device whose key was suffixed by migration 0008 (a collision) keeps it while its
    # serial stays the same; a new serial gets its plain key
    if serial != row.serial:
        key = serial_key(serial)
        holder = _holder(session, key, but=device_id)
        if holder is not None:
            raise _duplicate(serial, holder)
    model, _ = resolve_model(session, device_model_id=device_model_id, simulation=simulation,
                             current=row.device_model, **type_fields)

    def change() -> None:
        row.serial = serial
        row.serial_key = key
        row.device_model = model
        row.revision += 1
        row.updated_at = utcnow()

    _write(session, row, change)
    return row


def get(session: Session, device_id: int) -> Device:
    row = session.get(Device, device_id)
    if row is None:
        raise NotFoundError([Issue(("device_id",), f"device {device_id} does not exist")],
                            where="path")
    return row


def list_(session: Session, *, include_retired: bool = False, limit: int = 50,
          offset: int = 0, device_model_id: int | None = None) -> tuple[list[Device], int]:
    stmt = select(Device)
    if device_model_id is not None:
        stmt = stmt.where(Device.device_model_id == device_model_id)
    if not include_retired:
        stmt = stmt.where(Device.retired.is_(False))
    total = session.scalar(select(func.count()).select_from(stmt.subquery())) or 0
    return list(session.scalars(stmt.order_by(Device.id).limit(limit).offset(offset))), total


def set_retired(session: Session, device_id: int, retired: bool) -> Device:
    return set_retired_row(session, get(session, device_id), retired)
