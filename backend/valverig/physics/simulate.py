"""Fixed-step simulation of test sequences: controllers at the control rate with ZOH and one
period of delay, the plant with RK4 at 0.1 ms (physics.md sec. 8.5), batch over N runs.

One compiled loop (:func:`run_start`, then :func:`run_periods`) per run; a batch runs them on a
thread pool (the loop releases the GIL), so N runs in one call give exactly the numbers of N
single calls. Metrics are streamed inside the loop; full traces are kept only when asked for.
The loop can run in pieces of :data:`CHUNK_S` simulated seconds (all of its state lives in
arrays, so the pieces give the numbers of one call bit for bit): between pieces the caller
hears the progress and receives the trace rows of the piece (``progress``, ``metric_rows``).

**Settle tail.** A sequence that ends with a ramp (the ``stroke`` template, ``cycles`` of it)
ends when the setpoint arrives, while the valve lags it by 0.5-1.7 deg (more than the 1 % of
span a stroke needs), so its last stroke could never be timed. The run therefore goes on after
the sequence's end, holding the last setpoint, until that stroke has arrived, at most
:data:`SETTLE_MAX_S` (the 2 s the nominal run's opening stroke has in its open hold). The
sequence itself, its duration (physics.md sec. 8.6: 24.96918 s nominal) and ``simulated_s``
stay what they were; the tail is a hold (no torque-error samples) and is reported as
``settle_s``; the final position error is still taken at the sequence's end. The control
worker runs the same tail (``prepare`` sizes both loops, :func:`control_period` marks it).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numba import njit

from .actuator_torque import available_torque_nm
from .controllers.base import controller_init, controller_step
from .controllers.common import O_DIR, O_DIST, O_I, O_MFEED, O_MREF, O_PREF, O_PSTAR
from .kinematics import transmission
from .metrics import (
    MT_EMAX,
    MT_FINAL_ERR,
    MT_MMAX,
    MT_N,
    MT_OVERSHOOT,
    MT_PEAK_P,
    MT_STABLE,
    MT_STEPS,
    MT_STOP_T,
    MT_SUM_E2,
    NMT,
    RunMetrics,
    metrics_from_arrays,
)
from .parameters import ControllerSettings, PositionerParameters, RigParameters
from .plant import derivatives, new_discrete, plant_advance, plant_advance_rec
from .profiles import TorqueProfile, check_reach
from .record import SimOptions, build_record, profile_arrays
from .sensors import (
    IO_PREF,
    IO_SETPOINT,
    IO_VALVE,
    angle_in_rad,
    angle_out_deg,
    io_measurements,
    io_round,
    new_rng,
    sample,
    sample_rec,
)
from .sequence import HOLD, RAMP, ExpandedSequence, Step, default_sequence, expand
from .state import (
    D_DIST,
    D_DIST_TGT,
    D_MC,
    D_ONSTOP,
    D_PANN,
    D_PCAP,
    D_POS_CNT,
    D_QD,
    D_STUCK_P,
    D_STUCK_R,
    M_ALPHA,
    M_PANN,
    M_PCAP,
    M_PN,
    M_PS,
    M_TORQUE,
    NM,
    NU,
    U_DIST,
    U_I,
    U_PREF,
    U_THREF,
    X_ALPHA,
    X_PANN,
    X_PCAP,
    X_PN,
    X_PPN,
    X_PS,
    X_TH,
    X_VP,
    X_XP,
    X_Z,
)
from .trace_metrics import trace_metrics
from .units import BAR, DEG, L_MIN, P_ATM_PA

TRACE_CHANNELS = (
    "time_s", "setpoint_deg", "angle_deg", "actuator_angle_deg", "torque_ref_nm", "torque_nm",
    "pressure_ref_bar", "pressure_bar", "pressure_cap_bar", "pressure_annulus_bar",
    "supply_pressure_bar", "air_pressure_bar", "valve_command", "relief_flow_l_min", "on_stop",
    "available_torque_nm",
)
TRACE_UNITS = {
    "time_s": "s", "setpoint_deg": "deg", "angle_deg": "deg", "actuator_angle_deg": "deg",
    "torque_ref_nm": "N·m", "torque_nm": "N·m", "pressure_ref_bar": "bar", "pressure_bar": "bar",
    "pressure_cap_bar": "bar", "pressure_annulus_bar": "bar", "supply_pressure_bar": "bar",
    "air_pressure_bar": "bar", "valve_command": "1", "relief_flow_l_min": "L/min",
    "on_stop": "1", "available_torque_nm": "N·m",
}
NTR = len(TRACE_CHANNELS)
# channels only the offline simulator records, after TRACE_CHANNELS in its trace rows (the
# worker's trace keeps TRACE_CHANNELS): the controller's run direction dir (+1 opening, -1
# closing; Mfeed = dir · M_meas, sec. 4.1), from which a plot recovers what the torque
# transducer reads (dir · torque_nm) without the sign flip of Mfeed at a reversal
OFFLINE_CHANNELS = ("direction",)
OFFLINE_UNITS = {"direction": "1"}
# the channels the trace metrics read (:mod:`.trace_metrics`), in this order
METRIC_CHANNELS = ("time_s", "setpoint_deg", "angle_deg", "torque_ref_nm", "torque_nm",
                   "available_torque_nm")
_METRIC_COLS = [TRACE_CHANNELS.index(c) for c in METRIC_CHANNELS]
STROKE_TOL_FRACTION = 0.01  # a stroke ends when the valve is within 1 % of span of the target
SETTLE_MAX_S = 2.0  # the longest settle tail after a sequence that ends with a ramp
CHUNK_S = 2.0  # simulated seconds per compiled call when progress or trace rows are wanted


@njit(cache=True, error_model="numpy", _nrt=False)
def initial_state(x, d, p, prof_a, prof_o, prof_c) -> float:
    """The shared initial state of physics.md sec. 8.6; returns Mref(0)."""
    for i in range(x.shape[0]):
        x[i] = 0.0
    for i in range(d.shape[0]):
        d[i] = 0.0
    m0 = prof_o[0]
    ac = p.alpha_c
    alpha = ac if p.rigid_c > 0.5 else ac - m0 / p.k_c
    x[X_ALPHA] = alpha
    x[X_TH] = ac
    l, tau, _ = transmission(alpha, p.R, p.xp, p.yc)
    F = -m0 / tau
    xk = l - p.l0
    x[X_XP] = xk if p.rigid_j > 0.5 else xk + F / p.k_j
    x[X_VP] = 0.0
    # air chamber at the frictionless balance of Mref(0) and the spring at θ_c
    c = math.cos(ac)
    F_pin = m0 * c * c / p.a_y
    x[X_PPN] = (F_pin + p.F_s0) / p.A_pn + P_ATM_PA
    x[X_Z] = p.Q_pump
    if p.strategy > 0.5:
        x[X_PS] = p.P_set
        x[X_PCAP] = 10.0e5
        x[X_PANN] = (p.A_cap * x[X_PCAP] - F) / p.A_ann
        if x[X_PANN] > p.P_max:
            # a profile near the limit: the same equilibrium with less cap back-pressure,
            # not an annulus above the safety relief
            x[X_PANN] = p.P_max
            x[X_PCAP] = max(0.0, (F + p.A_ann * p.P_max) / p.A_cap)
    else:
        x[X_PN] = -F / p.A_ann
    d[D_STUCK_R] = 1.0
    d[D_STUCK_P] = 1.0
    d[D_DIST] = 1.0
    d[D_DIST_TGT] = 1.0
    # the positioner's PI first runs pos_phase plant steps after t = 0 (its own clock)
    pe = int(p.pos_every)
    d[D_POS_CNT] = float((pe - int(p.pos_phase)) % pe)
    return m0


# loop bookkeeping shared by the simulator and the control worker
L_SEG, L_STROKE, L_LAST_RAMP, L_DONE = 0, 1, 2, 3
NL = 4


@njit(cache=True, error_model="numpy", _nrt=False)
def new_loop_state(loop) -> None:
    loop[L_SEG] = 0.0
    loop[L_STROKE] = -1.0
    loop[L_LAST_RAMP] = -1.0
    loop[L_DONE] = 0.0


@njit(cache=True, error_model="numpy", _nrt=False)
def sequence_samples(t_end_s, Tc) -> int:
    """Control samples of a sequence of ``t_end_s``: t = 0, Tc, ..., floor(T/Tc) Tc. Samples
    from this index on belong to the settle tail."""
    return math.floor(t_end_s / Tc + 1e-9) + 1


def settled(k: int, n_seq: int, loop) -> bool:
    """Whether a run is over before period ``k``: past its sequence's ``n_seq`` samples (in
    the settle tail) with no stroke waiting for the valve. The simulator's compiled loop and
    the control worker's loop stop on exactly this."""
    return k >= n_seq and loop[L_STROKE] < 0


@njit(nogil=True, cache=True, error_model="numpy", _nrt=False)
def control_period(k, p, prof_a, prof_o, prof_c, kinds, t0s, t1s, a0s, a1s, dirs, ndirs, m,
                   cs, o, loop, metrics, strokes, on_stop) -> float:
    """One control period at t_k = k Tc from the measurements ``m``: sequencer (the positioner
    setpoint), torque controller (outputs in ``o``) and the streamed metrics. Returns the
    setpoint as rig angle α_ref [rad]. The offline simulator and the control worker both call
    exactly this. Past the sequence's last sample (the settle tail) the last setpoint is held:
    a hold for the controller and the metrics, the final position error stays that of the
    sequence's end."""
    Tc = p.Tc
    t = k * Tc
    nseg = kinds.shape[0]
    seg = int(loop[L_SEG])
    while seg < nseg - 1 and t >= t1s[seg] - 1e-9:
        seg += 1
    loop[L_SEG] = seg
    settling = k >= sequence_samples(t1s[nseg - 1], Tc)
    kind = HOLD if settling else kinds[seg]
    dur = t1s[seg] - t0s[seg]
    frac = min(max((t - t0s[seg]) / dur, 0.0), 1.0) if dur > 0 else 1.0
    a_ref = a0s[seg] + frac * (a1s[seg] - a0s[seg])
    stroke_pending = int(loop[L_STROKE])
    last_ramp = int(loop[L_LAST_RAMP])
    if kind == RAMP and last_ramp != seg:
        if stroke_pending >= 0:
            strokes[stroke_pending] = np.nan
        stroke_pending = seg
        last_ramp = seg
    controller_step(cs, m, p, prof_a, prof_o, prof_c, seg, kind, float(dirs[seg]),
                    float(ndirs[seg]), t - t0s[seg], o)
    am = m[M_ALPHA]
    if stroke_pending >= 0 and abs(am - a1s[stroke_pending]) <= STROKE_TOL_FRACTION * p.run:
        strokes[stroke_pending] = t - t0s[stroke_pending]
        stroke_pending = -1
    if kind == RAMP:
        e = (o[O_MREF] - o[O_MFEED]) / metrics[MT_MMAX]
        metrics[MT_SUM_E2] += e * e
        metrics[MT_N] += 1.0
        if abs(e) > metrics[MT_EMAX]:
            metrics[MT_EMAX] = abs(e)
        if on_stop:
            metrics[MT_STOP_T] += Tc
    elif last_ramp >= 0:
        ov = dirs[last_ramp] * (am - a1s[last_ramp]) / DEG
        if ov > metrics[MT_OVERSHOOT]:
            metrics[MT_OVERSHOOT] = ov
    if p.strategy > 0.5:
        p_ctrl = max(m[M_PCAP], m[M_PANN])
    else:
        p_ctrl = m[M_PN]
    if p_ctrl > metrics[MT_PEAK_P]:
        metrics[MT_PEAK_P] = p_ctrl
    if not settling:
        metrics[MT_FINAL_ERR] = abs(a_ref - am) / DEG
    metrics[MT_STEPS] = k + 1
    loop[L_STROKE] = stroke_pending
    loop[L_LAST_RAMP] = last_ramp
    return a_ref


@njit(cache=True, error_model="numpy", _nrt=False)
def close_strokes(loop, strokes) -> None:
    """A stroke still pending when the sequence ends did not reach its target."""
    if loop[L_STROKE] >= 0:
        strokes[int(loop[L_STROKE])] = np.nan


@njit(cache=True, error_model="numpy", _nrt=False)
def measured_trace_row(tr, t, a_ref, m, o, p) -> None:
    """Trace channels 0-12 from what a rig measures and commands (the worker's trace)."""
    half = 0.5 * p.run
    tr[0] = t
    tr[1] = (a_ref + half) / DEG
    tr[2] = (m[M_ALPHA] + half) / DEG
    tr[4] = o[O_MREF]
    tr[5] = o[O_MFEED]
    if p.strategy > 0.5:
        tr[6] = np.nan
        tr[7] = (m[M_PANN] if o[O_DIR] > 0 else m[M_PCAP]) / BAR
        tr[10] = m[M_PS] / BAR
        tr[12] = o[O_I]
    else:
        tr[6] = o[O_PSTAR] / BAR
        tr[7] = m[M_PN] / BAR
        tr[10] = np.nan
        tr[12] = o[O_DIST]
    tr[8] = m[M_PCAP] / BAR
    tr[9] = m[M_PANN] / BAR


@njit(nogil=True, cache=True, error_model="numpy", _nrt=False)
def worker_period(k, p, prof_a, prof_o, prof_c, kinds, t0s, t1s, a0s, a1s, dirs, ndirs, io, m,
                  cs, o, loop, metrics, strokes, block, row) -> float:
    """The control worker's period in one compiled call: the rig's measurements ``io``
    (opening angle [deg], shaft torque [N·m], cap, annulus and source pressures [bar]) into
    ``m``, :func:`control_period`, and the trace row ``block[row]``."""
    m[M_ALPHA] = angle_in_rad(io[0], p.run)
    m[M_TORQUE] = io[1]
    m[M_PCAP] = io[2] * BAR
    m[M_PANN] = io[3] * BAR
    m[M_PS] = io[4] * BAR
    m[M_PN] = io[4] * BAR
    a_ref = control_period(k, p, prof_a, prof_o, prof_c, kinds, t0s, t1s, a0s, a1s, dirs,
                           ndirs, m, cs, o, loop, metrics, strokes, False)
    measured_trace_row(block[row], k * p.Tc, a_ref, m, o, p)
    return a_ref


@njit(cache=True, error_model="numpy", _nrt=False)
def worker_period_rec(k, pa, prof_a, prof_o, prof_c, kinds, t0s, t1s, a0s, a1s, dirs, ndirs,
                      io, m, cs, o, loop, metrics, strokes, block, row) -> float:
    """:func:`worker_period` with the record passed as a one-element array: numba types an
    array from Python far faster than a record scalar, and this runs 500-1000 times a second."""
    return worker_period(k, pa[0], prof_a, prof_o, prof_c, kinds, t0s, t1s, a0s, a1s, dirs,
                         ndirs, io, m, cs, o, loop, metrics, strokes, block, row)


@njit(nogil=True, cache=True, error_model="numpy", _nrt=False)
def run_start(p, prof_a, prof_o, prof_c, rng, x, d, m, u, pending, cs, loop, scratch) -> None:
    """Set up one run: the shared initial state (physics.md sec. 8.6), the first measurement,
    the controller's start, the commands in force. Every array is the caller's: the run then
    goes on in :func:`run_periods`, in one call or in pieces."""
    new_loop_state(loop)
    m0 = initial_state(x, d, p, prof_a, prof_o, prof_c)
    u[U_THREF] = p.alpha_c
    u[U_DIST] = 1.0
    u[U_PREF] = x[X_PN] - p.Q_pump / p.k_rv
    aux = scratch[5]
    derivatives(x, p, u, d, scratch[0], aux)
    d[D_MC] = aux[4]
    d[D_PCAP] = aux[5]
    d[D_PANN] = aux[6]
    sample(x, d, p, rng, m)
    m[M_TORQUE] = m0  # the filter starts at Mref(0)
    if p.io_q > 0.5:
        io_measurements(m, p)
    controller_init(cs, m, p, m[M_TORQUE])
    pending[U_PREF] = u[U_PREF]
    pending[U_DIST] = 1.0
    pending[U_THREF] = p.alpha_c


@njit(nogil=True, cache=True, error_model="numpy", _nrt=False)
def run_periods(k0, k1, p, prof_a, prof_o, prof_c, kinds, t0s, t1s, a0s, a1s, dirs, ndirs, rng,
                trace, row0, record, metrics, strokes, x, d, m, u, pending, cs, o, loop,
                scratch) -> None:
    """Control periods ``k0 .. k1-1`` of one run (angles a0s/a1s in rad of α); with ``record``
    the trace row of period k goes to ``trace[k - row0]``. Sets ``loop[L_DONE]`` when the run
    is over before ``k1``: it diverged, or the settle tail is done (:func:`settled`)."""
    n_sub = int(p.n_sub)
    io_q = p.io_q > 0.5
    n_seq = sequence_samples(t1s[t1s.shape[0] - 1], p.Tc)
    for k in range(k0, k1):
        if k >= n_seq and loop[L_STROKE] < 0:  # settled(): the last stroke has arrived
            loop[L_DONE] = 1.0
            return
        sample(x, d, p, rng, m)
        if io_q:
            io_measurements(m, p)
        a_ref = control_period(k, p, prof_a, prof_o, prof_c, kinds, t0s, t1s, a0s, a1s, dirs,
                               ndirs, m, cs, o, loop, metrics, strokes, d[D_ONSTOP] > 0.5)
        if record:
            tr = trace[k - row0]
            measured_trace_row(tr, k * p.Tc, a_ref, m, o, p)
            tr[3] = x[X_TH] / DEG + 0.5 * p.run / DEG
            tr[11] = (x[X_PPN] - P_ATM_PA) / BAR
            tr[13] = d[D_QD] / L_MIN
            tr[14] = d[D_ONSTOP]
            if p.strategy < 0.5:
                tr[12] = d[D_DIST]
            if tr.shape[0] > NTR:
                tr[NTR] = o[O_DIR]
        # ZOH with one period of delay: apply what was computed at the previous sample
        u[U_I] = pending[U_I]
        u[U_PREF] = pending[U_PREF]
        u[U_DIST] = pending[U_DIST]
        if io_q:
            pending[U_I] = io_round(o[O_I], IO_VALVE[0], IO_VALVE[1], IO_VALVE[2], IO_VALVE[3])
            pending[U_PREF] = io_round(o[O_PREF] / BAR, IO_PREF[0], IO_PREF[1], IO_PREF[2],
                                       IO_PREF[3]) * BAR
            u[U_THREF] = angle_in_rad(io_round(angle_out_deg(a_ref, p.run), IO_SETPOINT[0],
                                               IO_SETPOINT[1], IO_SETPOINT[2], IO_SETPOINT[3]),
                                      p.run)
        else:
            pending[U_I] = o[O_I]
            pending[U_PREF] = o[O_PREF]
            u[U_THREF] = a_ref
        pending[U_DIST] = o[O_DIST]
        plant_advance(x, d, p, u, n_sub, scratch)
        finite = True
        for i in range(x.shape[0]):
            if not np.isfinite(x[i]):
                finite = False
        if not finite or abs(x[X_ALPHA]) > 3.0:
            metrics[MT_STABLE] = 0.0
            loop[L_DONE] = 1.0
            return


@dataclass(frozen=True)
class RunSpec:
    """Everything one simulated run needs."""

    strategy: str = "pressure_limitation"
    profile: TorqueProfile | None = None
    rig: RigParameters = field(default_factory=RigParameters)
    positioner: PositionerParameters = field(default_factory=PositionerParameters)
    controller: ControllerSettings = field(default_factory=ControllerSettings)
    sequence: Sequence[Step] = field(default_factory=default_sequence)
    options: SimOptions = field(default_factory=SimOptions)
    check_reach: bool = True


@dataclass
class SimResult:
    spec: RunSpec
    metrics: RunMetrics
    trace: dict[str, np.ndarray] | None
    simulated_s: float
    wall_s: float
    sequence: ExpandedSequence
    test_metrics: dict | None = None  # trace_metrics (steps, loops, strokes, endurance)
    settle_s: float = 0.0  # simulated after the sequence's end (the settle tail)


@dataclass
class _Prepared:
    spec: RunSpec
    rec: np.void
    prof: tuple[np.ndarray, np.ndarray, np.ndarray]
    seq: ExpandedSequence
    seg: tuple[np.ndarray, ...]
    n_ctrl: int  # control periods at most: the sequence's and the settle tail's
    max_torque_nm: float
    n_seq: int  # control periods of the sequence itself

    @property
    def tc(self) -> float:
        return float(self.rec["Tc"])


def prepare(spec: RunSpec) -> _Prepared:
    from .profiles import builtin_profile

    profile = spec.profile or builtin_profile("paper-nominal")
    if spec.check_reach:
        check_reach(profile, spec.rig)
    rec = build_record(strategy=spec.strategy, rig=spec.rig, positioner=spec.positioner,
                       controller=spec.controller, profile=profile, options=spec.options)
    seq = expand(list(spec.sequence), profile.run_deg)
    half = 0.5 * profile.run_deg
    seg = (
        seq.kind.astype(np.int64), seq.t0_s, seq.t1_s,
        (seq.phi0_deg - half) * DEG, (seq.phi1_deg - half) * DEG,
        seq.dir.astype(np.float64), seq.next_dir.astype(np.float64),
    )
    # samples at t = 0, Tc, ..., floor(T/Tc) Tc: floor(T f) + 1 of them; a sequence ending
    # with a ramp gets the settle tail, so that its last stroke can be timed (module doc)
    n_seq = sequence_samples(seq.duration_s, float(rec["Tc"]))
    n_tail = round(SETTLE_MAX_S / float(rec["Tc"])) if seq.kind[-1] == RAMP else 0
    return _Prepared(spec, rec, profile_arrays(profile), seq, seg, n_seq + n_tail,
                     profile.max_torque_nm, n_seq)


class MetricRows(Protocol):
    """Where :func:`simulate` streams the rows of :data:`METRIC_CHANNELS` when no trace is
    kept (``valverig.worker.metric_buffer.MetricBuffer`` is one: a scratch file)."""

    def append(self, block: np.ndarray) -> None: ...
    def array(self) -> np.ndarray: ...


ProgressHook = Callable[[float, float], None]  # (simulated s done, simulated s in all)


def _run(prep: _Prepared, record: bool, progress: ProgressHook | None = None,
         metric_rows: MetricRows | None = None) -> SimResult:
    metrics = np.zeros(NMT)
    metrics[MT_MMAX] = prep.max_torque_nm
    metrics[MT_STABLE] = 1.0
    strokes = np.full(prep.seq.n, np.nan)
    tc = prep.tc
    n = prep.n_ctrl
    rows = record or metric_rows is not None
    # one compiled call, or pieces of CHUNK_S: the trace rows of a piece land in `block`
    chunk = max(1, round(CHUNK_S / tc)) if (rows or progress is not None) else n
    names = TRACE_CHANNELS + OFFLINE_CHANNELS
    block = np.full((min(chunk, n) if rows else 1, len(names)), np.nan)
    cols = {name: np.full(n, np.nan) for name in names} if record else None
    x = np.zeros(16)
    d = new_discrete()
    rng = new_rng(prep.spec.options.seed)
    m = np.zeros(NM)
    u = np.zeros(NU)
    pending = np.zeros(NU)
    cs = np.zeros(20)
    o = np.zeros(8)
    loop = np.zeros(NL)
    scratch = np.zeros((6, 16))
    total_s = prep.n_seq * tc
    t0 = time.perf_counter()
    run_start(prep.rec, *prep.prof, rng, x, d, m, u, pending, cs, loop, scratch)
    k = 0
    while k < n and loop[L_DONE] < 0.5:
        k1 = min(k + chunk, n)
        run_periods(k, k1, prep.rec, *prep.prof, *prep.seg, rng, block, k, rows, metrics,
                    strokes, x, d, m, u, pending, cs, o, loop, scratch)
        done = int(metrics[MT_STEPS])
        if done > k:
            if cols is not None:
                for i, name in enumerate(names):
                    cols[name][k:done] = block[:done - k, i]
            if metric_rows is not None:
                metric_rows.append(_metric_block(block[:done - k], prep))
        if progress is not None:
            progress(min(done, prep.n_seq) * tc, total_s)
        k = k1
    close_strokes(loop, strokes)
    wall = time.perf_counter() - t0
    steps = int(metrics[MT_STEPS])
    tr = None
    tm = None
    if cols is not None:
        tr = {name: cols[name][:steps] for name in names}
        tr["available_torque_nm"] = available_torque_channel(
            tr["time_s"], tr["angle_deg"], prep.seq, prep.spec.positioner)
        tm = trace_metrics(tr, prep.seq)
    elif metric_rows is not None:
        kept = metric_rows.array()
        tm = trace_metrics({c: kept[:, j] for j, c in enumerate(METRIC_CHANNELS)}, prep.seq)
        del kept
    rm = metrics_from_arrays(metrics, strokes, prep.seq)
    return SimResult(prep.spec, rm, tr, min(steps, prep.n_seq) * tc, wall, prep.seq, tm,
                     max(steps - prep.n_seq, 0) * tc)


def _metric_block(rows: np.ndarray, prep: _Prepared) -> np.ndarray:
    """The :data:`METRIC_CHANNELS` of trace rows (the available torque computed here, as the
    worker computes it block by block)."""
    out = rows[:, _METRIC_COLS].copy()
    out[:, -1] = available_torque_channel(out[:, 0], out[:, 2], prep.seq,
                                          prep.spec.positioner)
    return out


def available_torque_channel(t_s, angle_deg, seq: ExpandedSequence,
                             positioner: PositionerParameters | None,
                             rated_torque_nm: float | None = None) -> np.ndarray:
    """The ``available_torque_nm`` channel (:mod:`.actuator_torque`) at the measured angle,
    with the run direction in force at each sample; the worker computes the same."""
    i = np.clip(np.searchsorted(seq.t1_s, np.asarray(t_s, float), side="right"), 0, seq.n - 1)
    return available_torque_nm(angle_deg, seq.dir[i], seq.run_deg, positioner, rated_torque_nm)


def simulate(spec: RunSpec | None = None, *, record: bool = True,
             progress: ProgressHook | None = None,
             metric_rows: MetricRows | None = None) -> SimResult:
    """One simulated run; ``record`` keeps the full trace at the control rate (16 channels,
    128 bytes a sample: 230 MB an hour at 500 Hz). Without it, the trace metrics
    (``test_metrics``) need ``metric_rows``, which receives the rows of
    :data:`METRIC_CHANNELS` piece by piece (48 bytes a sample; a disk-backed store keeps memory
    flat however long the run); without either, only the streamed metrics are computed.
    ``progress(done_s, total_s)`` is called every :data:`CHUNK_S` simulated seconds. None of
    this changes a number: the loop runs in pieces that add up to the one call."""
    return _run(prepare(spec or RunSpec()), record, progress, metric_rows)


def simulate_batch(
    specs: Sequence[RunSpec],
    *,
    record: bool = False,
    workers: int | None = None,
    progress: Callable[[int], None] | None = None,
) -> list[SimResult]:
    """N runs in one call (leading axis = ``specs``); results in order, identical to N single
    :func:`simulate` calls with the same specs. ``progress(n_done)`` is called as runs end."""
    preps = [prepare(s) for s in specs]
    n_workers = workers or min(len(preps), os.cpu_count() or 1) or 1
    if n_workers <= 1 or len(preps) <= 1:
        out = []
        for i, pr in enumerate(preps):
            out.append(_run(pr, record))
            if progress:
                progress(i + 1)
        return out
    results: list[SimResult | None] = [None] * len(preps)
    done = 0
    with ThreadPoolExecutor(max_workers=n_workers) as pool:
        futures = {pool.submit(_run, pr, record): i for i, pr in enumerate(preps)}
        from concurrent.futures import as_completed

        for fut in as_completed(futures):
            results[futures[fut]] = fut.result()
            done += 1
            if progress:
                progress(done)
    return [r for r in results if r is not None]


def warm_up() -> None:
    """Compile (or load from cache) everything a run calls, before the first run: the offline
    loop, and the pieces the simulated rig node and the control worker call one period at a
    time from Python (a compile in the middle of a run would look like a dead rig)."""
    from .controllers.base import controller_init
    from .sequence import Hold

    for strategy in ("pressure_limitation", "flow_control"):
        spec = RunSpec(strategy=strategy, sequence=[Hold(duration_s=0.01)])
        simulate(spec, record=True)
        prep = prepare(spec)
        p = prep.rec
        x = np.zeros(16)
        d = new_discrete()
        scratch = np.zeros((6, 16))
        u = np.zeros(NU)
        m = np.zeros(NM)
        initial_state(x, d, p, *prep.prof)
        derivatives(x, p, u, d, scratch[0], scratch[5])
        plant_advance(x, d, p, u, 1, scratch)
        plant_advance_rec(x, d, np.array([p]), u, 1, scratch)
        sample(x, d, p, new_rng(1), m)
        sample_rec(x, d, np.array([p]), new_rng(1), m)
        cs = np.zeros(20)
        o = np.zeros(8)
        loop = np.zeros(NL)
        new_loop_state(loop)
        controller_init(cs, m, p, 0.0)
        metrics = np.zeros(NMT)
        metrics[MT_MMAX] = 1.0
        block = np.zeros((1, NTR))
        worker_period_rec(0, np.array([p]), *prep.prof, *prep.seg, np.zeros(5), m, cs, o,
                          loop, metrics, np.zeros(prep.seq.n), block, 0)
        close_strokes(loop, np.zeros(prep.seq.n))
        angle_in_rad(0.0, p["run"])
        angle_out_deg(0.0, p["run"])


__all__ = [
    "CHUNK_S", "HOLD", "METRIC_CHANNELS", "RAMP", "SETTLE_MAX_S", "TRACE_CHANNELS",
    "TRACE_UNITS", "MetricRows", "RunSpec", "SimOptions", "SimResult", "prepare", "settled",
    "simulate", "simulate_batch", "warm_up",
]
