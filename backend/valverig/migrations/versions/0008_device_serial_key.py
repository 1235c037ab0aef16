"""devices: serials unique after Unicode normalisation (``devices.serial_key``)

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-18

A released migration is never edited: change the schema with a new one.

``devices.serial_key`` is the serial under NFKC case folding without invisible characters
(``valverig.db.devices.serial_key``), with a unique index: "ABC-1", "abc-1" and the
fullwidth "ＡＢＣ-1" are one serial. The serial itself stays as it was typed.

Rows stored before this revision get their key computed here. Older versions compared
serials exactly, so two rows may have the same key: the row with the lowest id keeps the
plain key, every later one gets ``<key>#<id>`` (the suffix makes it unique; it is never
shown, and such a device keeps it until its serial is changed). A key that would be empty (a
serial of invisible characters only) is ``#<id>``, and one longer than the column is cut
before its suffix. Nothing is refused and no row is changed but for its new key.
"""

from __future__ import annotations

import sqlite3
import unicodedata
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0008"
down_revision: str | None = "0007"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

KEY_LENGTH = 400
INDEX = "ix_devices_serial_key"

_devices = sa.table("devices", sa.column("id", sa.Integer()), sa.column("serial", sa.String()),
                    sa.column("serial_key", sa.String()))

# a frozen copy of valverig.db.devices.serial_key as of this revision: the keys stored here
# must not change when that function does (a later change needs a migration of its own)
_REFUSED_CATEGORIES = frozenset({"Cc", "Cf", "Cs", "Cn", "Zl", "Zp"})
_IGNORABLE_RANGES = ((0x034F, 0x034F), (0x115F, 0x1160), (0x17B4, 0x17B5), (0x180B, 0x180F),
                     (0x3164, 0x3164), (0xFE00, 0xFE0F), (0xFFA0, 0xFFA0),
                     (0xE0100, 0xE01EF))


def _invisible(ch: str) -> bool:
    code = ord(ch)
    return (unicodedata.category(ch) in _REFUSED_CATEGORIES
            or any(lo <= code <= hi for lo, hi in _IGNORABLE_RANGES))


def serial_key(serial: str) -> str:
    visible = "".join(ch for ch in serial.strip() if not _invisible(ch))
    return unicodedata.normalize("NFKC", unicodedata.normalize("NFKC", visible).casefold())


def backfill_keys(rows: Sequence[tuple[int, str]]) -> dict[int, str]:
    """Each row's key (``rows``: id and serial): plain for the lowest id of each key, else
    suffixed with ``#<id>`` (and ``#`` again, in the unlikely case that a suffixed key is
    some other serial's plain key)."""
    plain = {device_id: serial_key(serial) for device_id, serial in rows}
    taken: set[str] = set()
    keys: dict[int, str] = {}
    for device_id in sorted(plain):  # the oldest row keeps its key
        key = plain[device_id]
        if key and len(key) <= KEY_LENGTH and key not in taken:
            keys[device_id] = key
            taken.add(key)
    every_plain = set(plain.values())
    for device_id in sorted(set(plain) - set(keys)):
        suffix = f"#{device_id}"
        key = plain[device_id][:KEY_LENGTH - len(suffix) - 8] + suffix
        while key in taken or key in every_plain:
            key += "#"
        keys[device_id] = key
        taken.add(key)
    return keys


def upgrade() -> None:
    bind = op.get_bind()
    # ADD COLUMN only (no table copy on SQLite, whose jobs refer to devices): NOT NULL needs a
    # default there, which stays on SQLite (dropping it would copy the table) and goes on
    # PostgreSQL below; every row gets its key before the unique index exists
    with op.batch_alter_table("devices") as batch:
        batch.add_column(sa.Column("serial_key", sa.String(length=KEY_LENGTH), nullable=False,
                                   server_default=""))
    rows = [(r.id, r.serial) for r in bind.execute(sa.select(_devices.c.id, _devices.c.serial))]
    keys = backfill_keys(rows)
    if keys:
        bind.execute(sa.update(_devices).where(_devices.c.id == sa.bindparam("b_id"))
                     .values(serial_key=sa.bindparam("b_key")),
                     [{"b_id": i, "b_key": k} for i, k in keys.items()])
    if bind.dialect.name == "postgresql":
        op.alter_column("devices", "serial_key", server_default=None)
    op.create_index(INDEX, "devices", ["serial_key"], unique=True)


def downgrade() -> None:
    op.drop_index(INDEX, table_name="devices")
    if op.get_bind().dialect.name == "sqlite" and sqlite3.sqlite_version_info >= (3, 35):
        # SQLite's own DROP COLUMN: batch mode would copy the table, which jobs refer to
        op.execute("ALTER TABLE devices DROP COLUMN serial_key")
    else:
        with op.batch_alter_table("devices") as batch:
            batch.drop_column("serial_key")
