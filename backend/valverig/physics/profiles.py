"""Valve torque profiles Mref(φ): the paper's default, Table I scalings, six torque points,
CSV input, and whether a rig can reach a profile (eq. (4), Pstat = Mref / (τ A)).

Angles are the valve opening angle φ [deg] (0 = closed, the run's end = open). Both curves
are stored against φ; the opening run is traversed 0 → run, the closing run run → 0.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import PchipInterpolator

from .errors import Issue, ProfileError, ReachError
from .kinematics import opening_to_alpha_rad, tau_m
from .parameters import RigParameters

MAX_POINTS = 10_000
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
        """The profile as CSV (``angle_deg,opening_torque_nm,closing_torque_nm``) on the union
        of both runs' angles, so that :func:`parse_profile_csv` reads it back."""
        angles = np.union1d(self.opening.angle_deg, self.closing.angle_deg)
        out = io.StringIO()
        out.write(",".join(CSV_HEADER) + "\n")
        for a, o, c in zip(angles, self.opening(angles), self.closing(angles), strict=True):
            out.write(f"{a:.10g},{o:.10g},{c:.10g}\n")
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
    if len(issues) > n_before:
        return None
    if a[0] != 0.0:
        add(0, "angle_deg", f"the run must start at 0 deg (closed), got {a[0]:g}")
    d = np.diff(a)
    for i in np.flatnonzero(d <= 0)[:20]:
        add(int(i) + 1, "angle_deg", f"angles must increase strictly ({a[i]:g} then {a[i + 1]:g})")
    if not (MIN_RUN_DEG <= a[-1] <= MAX_RUN_DEG):
        add(len(a) - 1, "angle_deg",
            f"the run must end between {MIN_RUN_DEG:g} and {MAX_RUN_DEG:g} deg, got {a[-1]:g}")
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
) -> TorqueProfile:
    """Validate and build a profile; raise :class:`ProfileError` listing every issue."""
    issues: list[Issue] = []
    if not isinstance(name, str) or not name.strip():
        issues.append(Issue(("name",), "must be a non-empty string"))
    op = _validate_curve("opening", opening_angle_deg, opening_torque_nm, issues, lines)
    cl = _validate_curve("closing", closing_angle_deg, closing_torque_nm, issues, lines)
    if op is not None and cl is not None and op[0][-1] != cl[0][-1]:
        issues.append(Issue(("closing", "angle_deg"),
                            f"both runs must end at the same angle ({op[0][-1]:g} "
                            f"vs {cl[0][-1]:g} deg)"))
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


def parse_profile_csv(
    text: str, name: str, *, delimiter: str = ",", decimal: str = ".", description: str = ""
) -> TorqueProfile:
    """Parse ``angle_deg,opening_torque_nm,closing_torque_nm`` CSV into a validated profile.

    The one CSV parser of the project (CLI and API). A header row is required; a UTF-8 BOM and
    blank lines are accepted; ``;`` separators and decimal commas are refused with a clear
    message unless asked for with ``delimiter=";"`` / ``decimal=","``. Errors name the line
    (1-based, as an editor shows it), the column and the reason.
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
    angle: list[float] = []
    opening: list[float] = []
    closing: list[float] = []
    lines: list[int] = []
    for line, row in numbered[1:]:
        if len(row) != 3:
            hint = ""
            if delimiter == "," and len(row) > 3 and decimal == ".":
                hint = " (decimal commas? use '.' or import with delimiter ';' and decimal ',')"
            issues.append(Issue((), f"expected 3 cells, got {len(row)}{hint}", line=line))
            continue
        vals: list[float] = []
        for col, cell in zip(CSV_HEADER, row, strict=True):
            v = _parse_number(cell, decimal)
            if v is None:
                reason = f"{cell.strip()!r} is not a number"
                if decimal == "." and "," in cell:
                    reason += " (decimal comma? use '.' or import with decimal ',')"
                issues.append(Issue((), reason, line=line, column=col))
            elif not math.isfinite(v):
                issues.append(Issue((), "must be a finite number", line=line, column=col))
            else:
                vals.append(v)
        if len(vals) == 3:
            angle.append(vals[0])
            opening.append(vals[1])
            closing.append(vals[2])
            lines.append(line)
        if len(issues) >= 50:
            break
    if issues:
        raise ProfileError(issues)
    return make_profile(name, angle, opening, angle, closing, description=description,
                        lines=lines)


def _parse_number(cell: str, decimal: str) -> float | None:
    s = cell.strip()
    if decimal == ",":
        if "." in s:
            return None
        s = s.replace(",", ".")
    try:
        return float(s)
    except ValueError:
        return None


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


@dataclass(frozen=True)
class PressureNeed:
    run: str
    angle_deg: float
    torque_nm: float
    pressure_bar: float
    chamber: str


def pressure_needs(profile: TorqueProfile, rig: RigParameters) -> list[PressureNeed]:
    """Pstat = Mref/(τ A) at every profile point (eq. (4)): opening on the annulus (the rig
    pulls), closing on the cap (sec. 2.3)."""
    out: list[PressureNeed] = []
    for run, curve, area, chamber in (
        ("opening", profile.opening, rig.annulus_area_m2, "annulus"),
        ("closing", profile.closing, rig.cap_area_m2, "cap"),
    ):
        alpha = opening_to_alpha_rad(curve.angle_deg, profile.run_deg)
        tau = tau_m(alpha, rig.crank_radius_m, rig.pivot_x_m, rig.pivot_y_m)
        p_bar = curve.torque_nm / (tau * area) / 1e5
        i = int(np.argmax(p_bar))
        out.append(PressureNeed(run, float(curve.angle_deg[i]), float(curve.torque_nm[i]),
                                float(p_bar[i]), chamber))
    return out


def check_reach(profile: TorqueProfile, rig: RigParameters) -> float:
    """Raise :class:`ReachError` if any point needs more than the rig's pressure limit; return
    the highest pressure needed [bar]."""
    needs = pressure_needs(profile, rig)
    worst = max(needs, key=lambda n: n.pressure_bar)
    if worst.pressure_bar > rig.pressure_limit_bar:
        raise ReachError([Issue(
            ("profile", worst.run, "torque_nm"),
            f"the rig cannot reach {worst.torque_nm:.0f} N·m at {worst.angle_deg:g} deg on the "
            f"{worst.run} run: it needs {worst.pressure_bar:.1f} bar on the {worst.chamber}, "
            f"above the rig's pressure limit of {rig.pressure_limit_bar:g} bar",
        )])
    return worst.pressure_bar
