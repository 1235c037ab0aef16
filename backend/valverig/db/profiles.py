"""Torque profiles: immutable versions under a name."""

from __future__ import annotations

import csv
from collections.abc import Sequence

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, undefer

from valverig.errors import Issue
from valverig.physics.errors import ProfileError
from valverig.physics.profiles import (
    MAX_CSV_ROWS,
    MAX_POINTS,
    Curve,
    TorqueProfile,
    make_profile,
    profile_from_csv_runs,
    read_profile_csv,
)

from . import tracecodec
from .errors import ConflictError, InvalidError, NotFoundError, TooLargeError, invalid
from .models import Profile

MAX_NAME_LEN = 200
MAX_CSV_BYTES = 2 * 1024 * 1024


def _check_sizes(curves: dict[str, Sequence[float]]) -> None:
    # more points than the physics accepts is a payload-size problem (413), not a value one
    for key, values in curves.items():
        if len(values) > MAX_POINTS:
            run, fld = key.split(".")
            raise TooLargeError([Issue((run, fld), f"has {len(values)} points, more than the "
                                       f"limit of {MAX_POINTS}")])


def build_profile(
    *,
    name: str,
    description: str,
    valve_type: str,
    opening_angle_deg: Sequence[float],
    opening_torque_nm: Sequence[float],
    closing_angle_deg: Sequence[float],
    closing_torque_nm: Sequence[float],
) -> TorqueProfile:
    """Validate through the physics package; raise InvalidError/TooLargeError."""
    _check_sizes({
        "opening.angle_deg": opening_angle_deg, "opening.torque_nm": opening_torque_nm,
        "closing.angle_deg": closing_angle_deg, "closing.torque_nm": closing_torque_nm,
    })
    try:
        return make_profile(name, opening_angle_deg, opening_torque_nm, closing_angle_deg,
                            closing_torque_nm, description=description, valve_type=valve_type)
    except ProfileError as err:
        raise invalid(err) from err


def build_profile_from_csv(
    text: str, *, name: str, description: str = "", valve_type: str = "ball",
    delimiter: str = ",", decimal: str = "."
) -> TorqueProfile:
    """The one CSV parser (physics), with the service's size limits in front of it: at most
    :data:`MAX_CSV_BYTES`, at most :data:`MAX_CSV_ROWS` data rows (two runs of
    :data:`MAX_POINTS` points on different angle grids) and :data:`MAX_POINTS` per run."""
    if len(text.encode("utf-8")) > MAX_CSV_BYTES:
        raise TooLargeError(f"the CSV is larger than {MAX_CSV_BYTES // 1024} KiB")
    rows = sum(1 for line in text.splitlines() if line.strip())
    if rows - 1 > MAX_CSV_ROWS:
        raise TooLargeError([Issue((), f"the CSV has {rows - 1} data rows, more than the limit "
                                   f"of {MAX_CSV_ROWS} ({MAX_POINTS} points per run, the two "
                                   "runs on different angles)")])
    # csv.reader refuses a lone CR inside a StringIO; editors show it as a line break, so
    # normalise line ends first (line numbers stay those an editor shows)
    text = text.replace("\r\n", "\n").replace("\r", "\n")
    try:
        runs = read_profile_csv(text, delimiter=delimiter, decimal=decimal)
        for run in ("opening", "closing"):
            if runs.points(run) > MAX_POINTS:
                raise TooLargeError([Issue(
                    ("csv", f"{run}_torque_nm"),
                    f"the {run} run has {runs.points(run)} points (rows with an {run}_torque_nm "
                    f"value), more than the limit of {MAX_POINTS} points per run")])
        return profile_from_csv_runs(runs, name, description=description, valve_type=valve_type)
    except ProfileError as err:
        raise invalid(err, type="csv_error") from err
    except csv.Error as err:
        raise InvalidError([Issue((), f"the CSV cannot be read: {err}")],
                           type="csv_error") from err


def _encode_curve(c: Curve) -> bytes:
    return tracecodec.encode({"angle_deg": np.asarray(c.angle_deg, dtype=np.float64),
                              "torque_nm": np.asarray(c.torque_nm, dtype=np.float64)})


def _decode_curve(blob: bytes) -> Curve:
    ch = tracecodec.decode(blob).channels
    return Curve(ch["angle_deg"], ch["torque_nm"])


def to_torque_profile(row: Profile) -> TorqueProfile:
    return TorqueProfile(name=row.name, opening=_decode_curve(row.opening_data),
                         closing=_decode_curve(row.closing_data), description=row.description,
                         valve_type=row.valve_type)


def _new_row(profile: TorqueProfile, *, version: int, source: str) -> Profile:
    return Profile(
        name=profile.name, version=version, description=profile.description,
        valve_type=profile.valve_type, source=source, run_deg=profile.run_deg,
        max_torque_nm=profile.max_torque_nm,
        # + 0.0: a -0.0 is stored as 0.0 (make_profile already normalises the curves)
        six_points_nm={k: v + 0.0 for k, v in profile.six_points().items()},
        n_points_opening=len(profile.opening.angle_deg),
        n_points_closing=len(profile.closing.angle_deg),
        opening_data=_encode_curve(profile.opening), closing_data=_encode_curve(profile.closing),
    )


def _check_name(name: str) -> None:
    if len(name) > MAX_NAME_LEN:
        raise InvalidError([Issue(("name",), f"must have at most {MAX_NAME_LEN} characters")])


def latest_version(session: Session, name: str) -> int | None:
    return session.scalar(select(func.max(Profile.version)).where(Profile.name == name))


def create(session: Session, *, profile: TorqueProfile, source: str = "json") -> Profile:
    """Version 1 of a new name; an existing name is a conflict (PUT makes new versions)."""
    _check_name(profile.name)
    existing = session.scalar(
        select(Profile.id).where(Profile.name == profile.name).order_by(Profile.version.desc())
    )
    if existing is not None:
        raise ConflictError([Issue(("name",), f"a profile named {profile.name!r} exists (id "
                                   f"{existing}); PUT /profiles/{existing} creates a new version")],
                            type="duplicate")
    return _insert(session, _new_row(profile, version=1, source=source))


def new_version(session: Session, *, base_id: int, profile: TorqueProfile,
                if_match: int | None, source: str = "json") -> Profile:
    """Version n+1 of the base's name. ``if_match`` is the version the edit started from:
    if it is no longer the latest, someone else's version would be lost (409)."""
    base = get(session, base_id)
    if profile.name != base.name:
        raise InvalidError([Issue(("name",), f"a new version keeps the name {base.name!r}; "
                                  "POST /profiles to create a profile under another name")])
    latest = latest_version(session, base.name) or base.version
    if if_match is not None and if_match != latest:
        raise ConflictError([Issue(("If-Match",), f"version {if_match} of {base.name!r} is no "
                                   f"longer the latest (version {latest}); reload and retry")],
                            where="header", type="stale")
    return _insert(session, _new_row(profile, version=latest + 1, source=source))


def _insert(session: Session, row: Profile) -> Profile:
    try:
        with session.begin_nested():
            session.add(row)
            session.flush()
    except IntegrityError as err:
        # two writers took the same (name, version) at once: the second one is stale
        raise ConflictError([Issue(("name",), f"profile {row.name!r} version {row.version} was "
                                   "just created by another request; reload and retry")],
                            type="stale") from err
    return row


def get(session: Session, profile_id: int, *, with_curves: bool = True) -> Profile:
    stmt = select(Profile).where(Profile.id == profile_id)
    if with_curves:
        stmt = stmt.options(undefer(Profile.opening_data), undefer(Profile.closing_data))
    row = session.scalar(stmt)
    if row is None:
        raise NotFoundError([Issue(("profile_id",), f"profile {profile_id} does not exist")],
                            where="path")
    return row


def is_latest(session: Session, row: Profile) -> bool:
    return latest_version(session, row.name) == row.version


def list_(session: Session, *, include_retired: bool = False, name: str | None = None,
          latest_only: bool = False, limit: int = 50, offset: int = 0
          ) -> tuple[list[tuple[Profile, bool]], int]:
    """Rows (without curves) and whether each is its name's latest version; and the total."""
    latest = (select(Profile.name, func.max(Profile.version).label("v"))
              .group_by(Profile.name).subquery())
    flag = (Profile.version == latest.c.v).label("latest")
    stmt = select(Profile, flag).join(latest, latest.c.name == Profile.name)
    if not include_retired:
        stmt = stmt.where(Profile.retired.is_(False))
    if name is not None:
        stmt = stmt.where(Profile.name == name)
    if latest_only:
        stmt = stmt.where(Profile.version == latest.c.v)
    total = session.scalar(select(func.count()).select_from(stmt.subquery())) or 0
    rows = session.execute(stmt.order_by(Profile.name, Profile.version.desc())
                           .limit(limit).offset(offset)).all()
    return [(r[0], bool(r[1])) for r in rows], total


def set_retired(session: Session, profile_id: int, retired: bool) -> Profile:
    row = get(session, profile_id, with_curves=False)
    row.retired = retired
    session.flush()
    return row
