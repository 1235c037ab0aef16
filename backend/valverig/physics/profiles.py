"""Valve torque profiles Mref(φ): the paper's default, Table I scalings, six torque points,
CSV input, and whether a rig can reach a profile (eq. (4), Pstat = Mref / (τ A)).

Angles are the valve opening angle φ [deg] (0 = closed, the run's end = open). Both curves
are stored against φ; the opening run is traversed 0 → run, the closing run run → 0.
"""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import PchipInterpolator

from .errors import Issue, ProfileError, ReachError
from .kinematics import opening_to_alpha_rad, tau_m
from .parameters import RigParameters

MAX_POINTS = 10_000  # per run
# a CSV writes both runs on the union of their angles, so it may hold twice as many rows
MAX_CSV_ROWS = 2 * MAX_POINTS
# The largest torque a profile point may have [N·m]: 10 MN·m, ten times the largest rated
# torque a device may have in the service (1 MN·m, itself above the largest quarter-turn
# valve actuators of the manufacturers' ranges, some 10^5-10^6 N·m) and a thousand times
# Table I's largest class (10 kN·m). Above it a number is a typo or an attack, not a valve,
# and downstream arithmetic (pressure = T / (τ A)) could overflow.
MAX_TORQUE_NM = 1e7
MIN_RUN_DEG = 60.0
MAX_RUN_DEG = 100.0
CSV_HEADER = ("angle_deg", "opening_torque_nm", "closing_torque_nm")
SIX_POINTS = ("BTO", "RTO", "ETO", "BTC", "RTC", "ETC")

# physics.md sec. 6.5: travel fraction u and the assumed Fig. 3 shape [N·m] at s_M = 1
_U = np.array([0.0, 0.05, 0.15, 0.30, 0.50, 0.70, 0.85, 0.95, 1.0])
_OPEN = np.array([5000, 4300, 3000, 2000, 1600, 1750, 2400, 3300, 4000], dtype=float)
_CLOSE = np.array([5000, 3900, 2700, 1900, 1600, 1800, 2300, 2900, 3200], dtype=float)
BUILTIN_SCALES = {"paper-nominal": 1.0, "table1-nominal": 1.0, "table1-min": 0.2, "table1-max": 2.0}
BUILTIN_DESCRIPTIONS = {
    "paper-nominal": "Default valve of the paper (sec. 6.5): Fig. 3 shape, 5000 N·m, 90-deg run",
    "table1-nominal": "Table I nominal actuator class (5000 N·m), Fig. 3 shape",
    "table1-min": "Table I minimum class: the default shape x0.2 (1000 N·m)",
    "table1-max": "Table I maximum class: the default shape x2 (10000 N·m, a 400-bar rig)",
}


def fmt_number(x: float, decimals: int = 0) -> str:
    """``x`` for a message: fixed-point with ``decimals`` below 10^7 in magnitude, else four
    significant digits (``1.7e+308``), so that a huge finite input never prints hundreds of
    digits."""
    x = float(x)
    if math.isfinite(x) and abs(x) < 1e7:
        return f"{x:.{decimals}f}"
    return f"{x:.4g}"


def fmt_exact(x: float) -> str:
    """``x`` for a message: short (``%g``) when that is exact, else the shortest repr that
    reads back as ``x``, so that 90 and 90.0000001 never both print as "90"."""
    x = float(x)
    short = f"{x:g}"
    return short if float(short) == x else repr(x)


@dataclass(frozen=True)
class Curve:
    """One run's torque magnitude against the opening angle."""

    angle_deg: np.ndarray
    torque_nm: np.ndarray

    def __call__(self, opening_deg):
        return np.interp(opening_deg, self.angle_deg, self.torque_nm)


@dataclass(frozen=True)
class TorqueProfile:
    """A valve's resisting torque Mref for the opening and the closing run (magnitudes)."""

    name: str
    opening: Curve
    closing: Curve
    description: str = ""
    valve_type: str = "ball"
    meta: dict = field(default_factory=dict, compare=False)

    @property
    def run_deg(self) -> float:
        return float(self.opening.angle_deg[-1])

    @property
    def max_torque_nm(self) -> float:
        return float(max(self.opening.torque_nm.max(), self.closing.torque_nm.max()))

    def torque_nm(self, opening_deg, direction: int):
        """Mref at ``opening_deg`` on the opening (direction +1) or closing (-1) run."""
        return (self.opening if direction > 0 else self.closing)(opening_deg)

    def six_points(self) -> dict[str, float]:
        """BTO/ETO = opening curve at u = 0/1; BTC/ETC = closing curve at u = 1/0;
        RTO/RTC = minimum of the opening/closing curve over u in [0.1, 0.9] (sec. 6.5)."""
        run = self.run_deg
        lo, hi = 0.1 * run, 0.9 * run

        def running_min(c: Curve) -> float:
            inside = (c.angle_deg >= lo) & (c.angle_deg <= hi)
            vals = np.concatenate([c.torque_nm[inside], c([lo, hi])])
            return float(vals.min())

        return {
            "BTO": float(self.opening(0.0)),
            "RTO": running_min(self.opening),
            "ETO": float(self.opening(run)),
            "BTC": float(self.closing(run)),
            "RTC": running_min(self.closing),
            "ETC": float(self.closing(0.0)),
        }

    def scaled(self, s_m: float, name: str | None = None) -> TorqueProfile:
        return TorqueProfile(
            name=name or f"{self.name} x{s_m:g}",
            opening=Curve(self.opening.angle_deg, self.opening.torque_nm * s_m),
            closing=Curve(self.closing.angle_deg, self.closing.torque_nm * s_m),
            description=self.description,
            valve_type=self.valve_type,
        )

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "description": self.description,
            "valve_type": self.valve_type,
            "opening": {
                "angle_deg": self.opening.angle_deg.tolist(),
                "torque_nm": self.opening.torque_nm.tolist(),
            },
            "closing": {
                "angle_deg": self.closing.angle_deg.tolist(),
                "torque_nm": self.closing.torque_nm.tolist(),
            },
        }

    def to_csv(self) -> str:
        """The profile as CSV (``angle_deg,opening_torque_nm,closing_torque_nm``), lossless:
        one row per angle of either run (the union of both grids), each number as the
        shortest text that reads back as the same float (``repr``), and an empty cell where
        a run has no point at that angle (nothing is interpolated). :func:`parse_profile_csv`
        reads it back to the identical curves."""
        runs = [dict(zip(c.angle_deg.tolist(), c.torque_nm.tolist(), strict=True))
                for c in (self.opening, self.closing)]
        angles = np.union1d(self.opening.angle_deg, self.closing.angle_deg).tolist()
        out = io.StringIO()
        out.write(",".join(CSV_HEADER) + "\n")
        for a in angles:
            cells = [repr(r[a]) if a in r else "" for r in runs]
            out.write(f"{a!r},{cells[0]},{cells[1]}\n")
        return out.getvalue()


def builtin_profile(name: str) -> TorqueProfile:
    """``paper-nominal``, ``table1-nominal``, ``table1-min`` or ``table1-max`` (sec. 6.5):
    the table interpolated with PCHIP in the travel fraction u, sampled every 0.5 deg."""
    if name not in BUILTIN_SCALES:
        raise ProfileError(
            [Issue(("profile",), f"unknown built-in profile {name!r}; choose one of "
                   + ", ".join(BUILTIN_SCALES))]
        )
    s_m = BUILTIN_SCALES[name]
    run = 90.0
    angles = np.linspace(0.0, run, 181)
    u = angles / run
    opening = PchipInterpolator(_U, _OPEN)(u) * s_m
    closing = PchipInterpolator(_U, _CLOSE)(u) * s_m
    return TorqueProfile(
        name=name,
        opening=Curve(angles, opening),
        closing=Curve(angles, closing),
        description=BUILTIN_DESCRIPTIONS[name],
        valve_type="ball",
        meta={"s_m": s_m},
    )


def builtin_names() -> list[str]:
    return list(BUILTIN_SCALES)


# ---------------------------------------------------------------------------------------------
# validation


def _validate_curve(
    run: str, angle, torque, issues: list[Issue], lines: list[int] | None = None
) -> tuple[np.ndarray, np.ndarray] | None:
    def add(idx: int | None, fld: str, reason: str) -> None:
        loc: tuple[str | int, ...] = (run, fld) if idx is None else (run, fld, idx)
        if lines is not None and idx is not None:
            col = "angle_deg" if fld == "angle_deg" else f"{run}_torque_nm"
            issues.append(Issue(loc, reason, line=lines[idx], column=col))
        else:
            issues.append(Issue(loc, reason))

    try:
        a = np.asarray(angle, dtype=float)
        t = np.asarray(torque, dtype=float)
    except (TypeError, ValueError):
        add(None, "angle_deg", "must be a list of numbers")
        return None
    if a.ndim != 1 or t.ndim != 1:
        add(None, "angle_deg", "must be a flat list of numbers")
        return None
    if len(a) != len(t):
        add(None, "torque_nm", f"has {len(t)} values but angle_deg has {len(a)}")
        return None
    if len(a) < 2:
        add(None, "angle_deg", f"needs at least 2 points, got {len(a)}")
        return None
    if len(a) > MAX_POINTS:
        add(None, "angle_deg", f"has {len(a)} points, more than the limit of {MAX_POINTS}")
        return None
    n_before = len(issues)
    for i in np.flatnonzero(~np.isfinite(a))[:20]:
        add(int(i), "angle_deg", "must be a finite number")
    for i in np.flatnonzero(~np.isfinite(t))[:20]:
        add(int(i), "torque_nm", "must be a finite number")
    for i in np.flatnonzero(np.isfinite(t) & (t < 0))[:20]:
        add(int(i), "torque_nm", f"must be >= 0 (torques are magnitudes), got {t[i]:g}")
    for i in np.flatnonzero(np.isfinite(t) & (t > MAX_TORQUE_NM))[:20]:
        add(int(i), "torque_nm", f"must be at most {MAX_TORQUE_NM:g} N·m (10 MN·m, ten times "
            f"the largest rated torque of a device), got {fmt_number(t[i])}")
    if len(issues) > n_before:
        return None
    # -0.0 is stored, and shown, as 0.0 (a copy: the caller's arrays are left alone)
    a = a + 0.0
    t = t + 0.0
    if a[0] != 0.0:
        add(0, "angle_deg", f"the run must start at 0 deg (closed), got {fmt_exact(a[0])}")
    d = np.diff(a)
    for i in np.flatnonzero(d <= 0)[:20]:
        add(int(i) + 1, "angle_deg", "angles must increase strictly "
            f"({fmt_exact(a[i])} then {fmt_exact(a[i + 1])})")
    if not (MIN_RUN_DEG <= a[-1] <= MAX_RUN_DEG):
        add(len(a) - 1, "angle_deg", f"the run must end between {MIN_RUN_DEG:g} and "
            f"{MAX_RUN_DEG:g} deg, got {fmt_exact(a[-1])}")
    if len(issues) > n_before:
        return None
    return a, t


def make_profile(
    name: str,
    opening_angle_deg,
    opening_torque_nm,
    closing_angle_deg,
    closing_torque_nm,
    *,
    description: str = "",
    valve_type: str = "ball",
    lines: list[int] | None = None,
    opening_lines: list[int] | None = None,
    closing_lines: list[int] | None = None,
) -> TorqueProfile:
    """Validate and build a profile; raise :class:`ProfileError` listing every issue.

    ``lines`` (both runs) or ``opening_lines``/``closing_lines`` give the CSV line of each
    point, so that an issue names its line and column. A torque of -0.0 is stored as 0.0."""
    issues: list[Issue] = []
    if not isinstance(name, str) or not name.strip():
        issues.append(Issue(("name",), "must be a non-empty string"))
    op = _validate_curve("opening", opening_angle_deg, opening_torque_nm, issues,
                         opening_lines if opening_lines is not None else lines)
    cl = _validate_curve("closing", closing_angle_deg, closing_torque_nm, issues,
                         closing_lines if closing_lines is not None else lines)
    if op is not None and cl is not None and op[0][-1] != cl[0][-1]:
        issues.append(Issue(("closing", "angle_deg"),
                            f"both runs must end at the same angle ({fmt_exact(op[0][-1])} "
                            f"vs {fmt_exact(cl[0][-1])} deg)"))
    if issues:
        raise ProfileError(issues)
    assert op is not None and cl is not None
    return TorqueProfile(name=name, opening=Curve(*op), closing=Curve(*cl),
                         description=description, valve_type=valve_type)


def profile_from_dict(d: dict) -> TorqueProfile:
    """Build from the REST shape ``{name, description, valve_type, opening: {angle_deg,
    torque_nm}, closing: {...}}``."""
    try:
        return make_profile(
            d["name"], d["opening"]["angle_deg"], d["opening"]["torque_nm"],
            d["closing"]["angle_deg"], d["closing"]["torque_nm"],
            description=d.get("description", ""), valve_type=d.get("valve_type", "ball"),
        )
    except (KeyError, TypeError) as err:
        raise ProfileError([Issue((str(err),), "is missing")]) from err


# ---------------------------------------------------------------------------------------------
# CSV


@dataclass(frozen=True)
class CsvRuns:
    """The cells of a profile CSV, read but not yet validated as a profile: each run's
    angles and torques with the CSV line of each point; ``rows``, the data rows."""

    opening_angle_deg: list[float]
    opening_torque_nm: list[float]
    opening_lines: list[int]
    closing_angle_deg: list[float]
    closing_torque_nm: list[float]
    closing_lines: list[int]
    rows: int

    def points(self, run: str) -> int:
        return len(self.opening_angle_deg if run == "opening" else self.closing_angle_deg)


def read_profile_csv(text: str, *, delimiter: str = ",", decimal: str = ".") -> CsvRuns:
    """Read ``angle_deg,opening_torque_nm,closing_torque_nm`` CSV into each run's points
    (the first half of :func:`parse_profile_csv`, for a caller that checks sizes first).

    A header row is required; a UTF-8 BOM and blank lines are accepted; ``;`` separators and
    decimal commas are refused with a clear message unless asked for with ``delimiter=";"`` /
    ``decimal=","``. Numbers are plain decimals (``12``, ``-0.5``, ``1.5e3``): no digit
    separators (``1_000``, ``1,000``), no hex, no non-ASCII digits. An empty torque cell
    means "this run has no point at this angle" (the two runs may have different angle grids,
    as :meth:`TorqueProfile.to_csv` writes them); an empty angle, or a row with both torque
    cells empty, is an error. Errors name the line (1-based, as an editor shows it), the
    column and the reason.
    """
    if delimiter not in (",", ";", "\t"):
        raise ProfileError([Issue(("delimiter",), "must be ',', ';' or a tab")])
    if decimal not in (".", ","):
        raise ProfileError([Issue(("decimal",), "must be '.' or ','")])
    if decimal == "," and delimiter == ",":
        raise ProfileError([Issue(("decimal",), "a decimal comma needs delimiter ';' or a tab")])
    if text.startswith("\ufeff"):
        text = text[1:]
    # old Mac line ends (a lone CR) would stop the csv module mid-file
    text = text.replace("\r\n", "\n").replace("\r", "\n")
    issues: list[Issue] = []
    try:
        rows = list(csv.reader(io.StringIO(text), delimiter=delimiter))
    except csv.Error as err:
        raise ProfileError([Issue((), f"not readable as CSV: {err}", line=1)]) from err
    numbered = [(i + 1, r) for i, r in enumerate(rows) if any(c.strip() for c in r)]
    if not numbered:
        raise ProfileError([Issue((), "the CSV is empty", line=1)])
    hline, header = numbered[0]
    cols = [c.strip().lower() for c in header]
    if tuple(cols) != CSV_HEADER:
        joined = delimiter.join(header)
        if delimiter == "," and ";" in joined:
            reason = ("the file uses ';' as separator; save it with ',' or import it with "
                      "delimiter ';' (and decimal ',' for decimal commas)")
        elif all(_is_number(c, decimal) for c in header if c.strip()):
            reason = "the header row is missing: the first line must be " + ",".join(CSV_HEADER)
        else:
            reason = f"the header must be {','.join(CSV_HEADER)}, got {joined!r}"
        raise ProfileError([Issue((), reason, line=hline)])
    out = CsvRuns([], [], [], [], [], [], rows=len(numbered) - 1)
    runs = ((out.opening_angle_deg, out.opening_torque_nm, out.opening_lines),
            (out.closing_angle_deg, out.closing_torque_nm, out.closing_lines))
    for line, row in numbered[1:]:
        if len(row) != 3:
            hint = ""
            if delimiter == "," and len(row) > 3 and decimal == ".":
                hint = " (decimal commas? use '.' or import with delimiter ';' and decimal ',')"
            issues.append(Issue((), f"expected 3 cells, got {len(row)}{hint}", line=line))
            continue
        vals: list[float | None] = []  # None: an empty torque cell
        ok = True
        for col, cell in zip(CSV_HEADER, row, strict=True):
            if not cell.strip() and col != "angle_deg":
                vals.append(None)
                continue
            v = _parse_number(cell, decimal)
            if v is None:
                if not cell.strip():
                    reason = "the angle is empty: every row needs its angle"
                else:
                    reason = f"{cell.strip()!r} is not a number"
                    if "_" in cell:
                        reason += " (no digit separators: write 1000, not 1_000)"
                    elif decimal == "." and "," in cell:
                        reason += " (decimal comma? use '.' or import with decimal ',')"
                issues.append(Issue((), reason, line=line, column=col))
                ok = False
            elif not math.isfinite(v):
                issues.append(Issue((), "must be a finite number", line=line, column=col))
                ok = False
            else:
                vals.append(v)
        if ok and vals[1] is None and vals[2] is None:
            issues.append(Issue((), f"both torque cells ({CSV_HEADER[1]}, {CSV_HEADER[2]}) "
                                "are empty: a row needs at least one run's torque",
                                line=line, column=CSV_HEADER[1]))
        elif ok:
            angle = vals[0]
            assert angle is not None
            for (angles, torques, lines), v in zip(runs, vals[1:], strict=True):
                if v is not None:
                    angles.append(angle)
                    torques.append(v)
                    lines.append(line)
        if len(issues) >= 50:
            break
    if issues:
        raise ProfileError(issues)
    return out


def parse_profile_csv(
    text: str, name: str, *, delimiter: str = ",", decimal: str = ".", description: str = "",
    valve_type: str = "ball",
) -> TorqueProfile:
    """Parse ``angle_deg,opening_torque_nm,closing_torque_nm`` CSV into a validated profile.

    The one CSV parser of the project (CLI and API): :func:`read_profile_csv` (what it
    accepts), then :func:`profile_from_csv_runs`.
    """
    return profile_from_csv_runs(read_profile_csv(text, delimiter=delimiter, decimal=decimal),
                                 name, description=description, valve_type=valve_type)


def profile_from_csv_runs(runs: CsvRuns, name: str, *, description: str = "",
                          valve_type: str = "ball") -> TorqueProfile:
    """Validate the points read from a CSV as a profile; issues name their CSV line."""
    return make_profile(name, runs.opening_angle_deg, runs.opening_torque_nm,
                        runs.closing_angle_deg, runs.closing_torque_nm,
                        description=description, valve_type=valve_type,
                        opening_lines=runs.opening_lines, closing_lines=runs.closing_lines)


# a plain decimal number: ASCII digits, an optional point and exponent (float() would also
# take digit separators, 1_000, and non-ASCII digits); spelled-out non-finite values are
# recognised so that the message says "must be a finite number"
_DECIMAL = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_NON_FINITE = re.compile(r"[+-]?(?:inf|infinity|nan)", re.IGNORECASE)


def _parse_number(cell: str, decimal: str) -> float | None:
    s = cell.strip()
    if decimal == ",":
        if "." in s:
            return None
        s = s.replace(",", ".")
    if not (_DECIMAL.fullmatch(s) or _NON_FINITE.fullmatch(s)):
        return None
    return float(s)


def _is_number(cell: str, decimal: str) -> bool:
    return _parse_number(cell, decimal) is not None


def load_profile(name_or_path: str) -> TorqueProfile:
    """A built-in profile by name, or a CSV file by path (the CLI's ``--profile``)."""
    if name_or_path in BUILTIN_SCALES:
        return builtin_profile(name_or_path)
    import pathlib

    path = pathlib.Path(name_or_path)
    if not path.is_file():
        raise ProfileError([Issue(("profile",), f"{name_or_path!r} is neither a built-in profile "
                                  f"({', '.join(BUILTIN_SCALES)}) nor a readable CSV file")])
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise ProfileError([Issue(("profile",), f"{path} is not UTF-8 text")]) from err
    return parse_profile_csv(text, path.stem)


# ---------------------------------------------------------------------------------------------
# reach: eq. (4)


# a moment arm under a micrometre is a dead centre, not a lever [m]
TAU_MIN_M = 1e-6


@dataclass(frozen=True)
class PressureNeed:
    """The highest pressure one run needs (eq. (4)), where, and on which chamber.
    ``pressure_bar`` is ``inf`` when no pressure reaches that point: the transmission ratio
    ``tau_m`` is not positive there (below :data:`TAU_MIN_M`), or T / (τ A) overflows."""

    run: str
    angle_deg: float
    torque_nm: float
    pressure_bar: float
    chamber: str
    tau_m: float = math.nan

    @property
    def finite_pressure_bar(self) -> float | None:
        return self.pressure_bar if math.isfinite(self.pressure_bar) else None


class RigReachError(ReachError):
    """A :class:`ReachError` that also says what the profile would need:
    ``pressure_needed_bar`` (``None`` when no pressure reaches it)."""

    def __init__(self, issues: list[Issue], *, pressure_needed_bar: float | None):
        super().__init__(issues)
        self.pressure_needed_bar = pressure_needed_bar


def pressure_needs(profile: TorqueProfile, rig: RigParameters) -> list[PressureNeed]:
    """Pstat = Mref/(τ A) at every profile point (eq. (4)): opening on the annulus (the rig
    pulls), closing on the cap (sec. 2.3); the highest of each run. The controllers drive
    the same chambers (a positive τ is what they assume), so a point where τ <= 0 (past a
    dead centre) needs an infinite pressure, as does one whose T / (τ A) overflows."""
    out: list[PressureNeed] = []
    for run, curve, area, chamber in (
        ("opening", profile.opening, rig.annulus_area_m2, "annulus"),
        ("closing", profile.closing, rig.cap_area_m2, "cap"),
    ):
        alpha = opening_to_alpha_rad(curve.angle_deg, profile.run_deg)
        tau = np.asarray(tau_m(alpha, rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m),
                         dtype=float)
        torque = np.asarray(curve.torque_nm, dtype=float)
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            p_bar = torque / (tau * area) / 1e5
        p_bar = np.where((tau > TAU_MIN_M) & np.isfinite(p_bar), p_bar, np.inf)
        i = int(np.argmax(p_bar))
        out.append(PressureNeed(run, float(curve.angle_deg[i]), float(torque[i]),
                                float(p_bar[i]), chamber, float(tau[i])))
    return out


def dead_centre_deg(rig: RigParameters, run_deg: float) -> float | None:
    """The opening angle in [0, run_deg] at which the rig's transmission ratio vanishes, or
    None. τ(α) = R ρ cos(α - β) / l(α) by eq. (1b), with ρ = |(xp, yc)| and β = atan2(yc, xp):
    a dead centre (the cylinder axis through the valve axis) at α = β ± 90°, where the
    cylinder cannot drive the valve whatever the pressure and beyond which τ changes sign.
    A zero within 1e-9 rad of a run's end counts (it would leave τ ~ 0 at that end)."""
    half = 0.5 * math.radians(run_deg)
    xp, yc = rig.pivot_x_m, rig.pivot_y_m
    if math.hypot(xp, yc) == 0.0:
        return 0.0  # the pivot on the valve axis: τ ≡ 0
    beta = math.atan2(yc, xp)
    zeros = [beta + 0.5 * math.pi + k * math.pi for k in range(-3, 3)]
    inside = [a for a in zeros if -half - 1e-9 <= a <= half + 1e-9]
    if not inside:
        return None
    a = min(inside, key=abs)
    return float(min(max(math.degrees(a) + 0.5 * run_deg, 0.0), run_deg))


def check_reach(profile: TorqueProfile, rig: RigParameters) -> float:
    """Raise :class:`RigReachError` (a :class:`ReachError`) if the rig's geometry has a dead
    centre inside the run or any point needs more than the rig's pressure limit; return the
    highest pressure needed [bar]. Robust to any finite input: a need beyond floating point
    is reported as such, never as ``inf`` or a number of hundreds of digits."""
    needs = pressure_needs(profile, rig)
    worst = max(needs, key=lambda n: n.pressure_bar)
    limit = rig.pressure_limit_bar
    run = profile.run_deg
    dead = dead_centre_deg(rig, run)
    if dead is not None:
        half = 0.5 * math.radians(run)
        ends = [(0.0, float(tau_m(-half, rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m))),
                (run, float(tau_m(half, rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m)))]
        end_deg, end_tau = min(ends, key=lambda e: e[1])
        beyond = (f" and is negative beyond it ({end_tau:.3g} m at {end_deg:g} deg)"
                  if end_tau < 0 else "")
        bound = (f": τ stays positive over a {run:g}-deg run only while |pivot_y_m| < "
                 f"pivot_x_m / tan({0.5 * run:g} deg) = "
                 f"{rig.pivot_x_m / math.tan(half):.3g} m" if rig.pivot_x_m > 0 else "")
        raise RigReachError([Issue(
            ("rig", "pivot_y_m"),
            f"the rig cannot drive this {run:g}-deg run: its geometry (pivot_x_m "
            f"{rig.pivot_x_m:g}, pivot_y_m {rig.pivot_y_m:g}) has a dead centre at "
            f"{fmt_exact(round(dead, 2))} deg, where the transmission ratio τ (eq. (1b), the "
            f"cylinder's moment arm) vanishes{beyond}, so no pressure drives the valve there"
            f"{bound}",
        )], pressure_needed_bar=None)
    if worst.pressure_bar > limit:
        where = (f"{fmt_number(worst.torque_nm)} N·m at {worst.angle_deg:g} deg on the "
                 f"{worst.run} run")
        if not worst.tau_m > TAU_MIN_M:
            reason = (f"the rig cannot reach {where}: its transmission ratio τ there is "
                      f"{worst.tau_m:.3g} m (eq. (1b)), not positive, so no pressure on the "
                      f"{worst.chamber} produces the torque")
        elif not math.isfinite(worst.pressure_bar):
            reason = (f"the rig cannot reach {where}: it needs more than "
                      f"{fmt_number(np.finfo(float).max)} bar on the {worst.chamber}, above "
                      f"the rig's pressure limit of {limit:g} bar")
        else:
            reason = (f"the rig cannot reach {where}: it needs "
                      f"{fmt_number(worst.pressure_bar, 1)} bar on the {worst.chamber}, above "
                      f"the rig's pressure limit of {limit:g} bar")
        raise RigReachError([Issue(("profile", worst.run, "torque_nm"), reason)],
                             pressure_needed_bar=worst.finite_pressure_bar)
    return worst.pressure_bar
