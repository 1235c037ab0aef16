"""Offline simulation commands: ``simulate``, ``analyze``, ``robustness``."""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from ..config import get_settings
from ..errors import Issue
from ..physics.errors import PhysicsError

err_console = Console(stderr=True)
out_console = Console()

# a recorded trace (--plot) per control sample: its 16 channels (128 B), the trace metrics'
# masks and the plot's copies of the lines it draws (measured: 430 B at the peak, the
# growth of the peak RSS from 10 to 40 cycles)
PLOT_BYTES_PER_SAMPLE = 450
# without --plot the trace metrics read 6 channels of float64 from a scratch file
METRIC_BYTES_PER_SAMPLE = 8 * 6
PROGRESS_AFTER_S = 1.0  # a run shows its progress bar once it has taken this long


def fail(message: str, code: int = 2) -> typer.Exit:
    """One clear line on stderr and a non-zero exit (no traceback)."""
    err_console.print(f"[bold red]error:[/] {escape(message)}", highlight=False,
                      soft_wrap=True)
    return typer.Exit(code)


def warn(message: str) -> None:
    """One warning line on stderr."""
    err_console.print(f"[yellow]warning:[/] {escape(message)}", highlight=False,
                      soft_wrap=True)


def error_line(err: Exception) -> str:
    """An error as one line, each distinct problem once: a CSV whose angle column is wrong
    reports it for both runs, which share that column (the same issue twice)."""
    issues = getattr(err, "issues", None)
    parts = [str(i) for i in issues] if issues else str(err).split("; ")
    return "; ".join(dict.fromkeys(p for p in parts if p))


def _output_console() -> Console:
    """stdout's console: a terminal's width, or, when stdout is a pipe or a file, wide
    enough that no table is cut (rich would assume 80 columns and truncate the words)."""
    if out_console.is_terminal:
        return out_console
    return Console(width=10_000, soft_wrap=True)


def _progress() -> Progress:
    return Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/"
                    "{task.total}"), TimeElapsedColumn(), TimeRemainingColumn(),
                    console=err_console, transient=True)


class RunProgress:
    """The progress bar of one simulated run: simulated time done out of the sequence's,
    shown on a terminal once the run has taken :data:`PROGRESS_AFTER_S` (a short run stays
    quiet). Hand it to :func:`valverig.physics.simulate.simulate` as ``progress``."""

    def __init__(self, console: Console, after_s: float | None = None) -> None:
        self.console = console
        self.after_s = PROGRESS_AFTER_S if after_s is None else after_s
        self.t0: float | None = None  # the first piece of the run (after the warm-up)
        self.bar: Progress | None = None
        self.task = None

    def __call__(self, done_s: float, total_s: float) -> None:
        fields = {"completed": done_s, "sim": f"{done_s:,.0f}/{total_s:,.0f} s simulated",
                  "description": "simulating" if done_s < total_s else "trace metrics"}
        if self.bar is None:
            if self.t0 is None:
                self.t0 = time.monotonic()
            if time.monotonic() - self.t0 < self.after_s:
                return
            self.bar = Progress(
                TextColumn("{task.description}"), BarColumn(),
                TextColumn("{task.fields[sim]}"), TimeElapsedColumn(), TimeRemainingColumn(),
                console=self.console, transient=True)
            self.task = self.bar.add_task(total=total_s, **fields)
            self.bar.start()
            return
        assert self.task is not None
        self.bar.update(self.task, **fields)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()
            self.bar = None

    def __enter__(self) -> RunProgress:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def cli_run_spec(*, profile: str, strategy: str, cycles: int, seed: int,
                 pressure_limit_bar: float, sequence: list | None = None,
                 control_rate_hz: float | None = None, supply_bar: float | None = None):
    """The run the CLI asks for, and the warnings about it: the default simulated actuator
    sized to the whole profile (:func:`valverig.physics.default_actuator.actuator_scale`) on
    a rig with the given pressure limit, the controllers at ``control_rate_hz`` (default:
    ``VALVERIG_CONTROL_RATE_HZ``). Strategy A's supply is ``supply_bar``, by default the one
    that follows the profile's torque class within the limit
    (:func:`valverig.physics.strategy_a_range.supply_set_bar`: 210 bar up to the nominal
    class, 400 bar for table1-max on a 400-bar rig)."""
    from ..physics import ControllerSettings, RigParameters, RunSpec, SimOptions, load_profile
    from ..physics.default_actuator import default_positioner, rig_friction_floor_nm
    from ..physics.sequence import Cycles, Stroke
    from ..physics.strategy_a_range import strategy_a_limits, supply_set_bar

    prof = load_profile(profile)
    try:
        rig = RigParameters(pressure_limit_bar=pressure_limit_bar)
    except ValueError as err:
        raise PhysicsError([Issue(("--pressure-limit-bar",),
                                  "must be between 10 and 700 bar")]) from err
    if not prof.max_torque_nm > 0.0:
        raise PhysicsError([Issue(("--profile",), (
            f"{profile!r} has no torque (0 N·m over the whole run): there is nothing for the "
            "rig to emulate, and the torque errors are relative to the profile's maximum"))])
    if supply_bar is not None and not 10.0 < supply_bar <= pressure_limit_bar:
        raise PhysicsError([Issue(("--supply-bar",), (
            f"{supply_bar:g} bar: strategy A's supply must be above 10 bar and at most the "
            f"rig's pressure limit ({pressure_limit_bar:g} bar, --pressure-limit-bar)"))])
    rig = rig.model_copy(update={"supply_set_bar": supply_bar if supply_bar is not None
                                 else supply_set_bar(prof, rig)})
    warnings = []
    floor = rig_friction_floor_nm(rig, prof.run_deg)
    if prof.max_torque_nm < floor:
        warnings.append(
            f"profile {prof.name!r} peaks at {prof.max_torque_nm:.3g} N·m, below the rig's "
            f"own friction floor of {floor:.0f} N·m (its seals' {rig.seal_friction_kinetic_n:g}"
            " N kinetic friction on the shortest lever arm): the rig cannot emulate torques "
            "that small, expect errors larger than the torque itself")
    if strategy == "pressure_limitation":
        from ..physics.emulation_range import strategy_b_limits

        warnings += strategy_b_limits(prof, rig)
    positioner = default_positioner(prof, rig)
    if strategy == "flow_control":
        warnings += strategy_a_limits(prof, rig, positioner)
    if sequence is not None:
        from ..physics.sequence import parse_sequence

        seq = parse_sequence(sequence)
    else:
        seq = [Stroke()] if cycles == 1 else [Cycles(count=cycles)]
    if control_rate_hz is None:
        control_rate_hz = get_settings().control_rate_hz
    steps = 1.0 / (control_rate_hz * SimOptions().dt_s)
    if abs(steps - round(steps)) > 1e-9:
        raise PhysicsError([Issue(("VALVERIG_CONTROL_RATE_HZ",), (
            f"{control_rate_hz:g} Hz: the control period must be a whole number of the "
            f"plant's {SimOptions().dt_s * 1e3:g} ms steps (500 or 1000 Hz, for example)"))])
    spec = RunSpec(strategy=strategy, profile=prof, rig=rig, positioner=positioner,
                   controller=ControllerSettings(rate_hz=control_rate_hz), sequence=seq,
                   options=SimOptions(seed=seed))
    return spec, warnings


def _memory_available_bytes() -> int | None:
    """What the system can still give this process (MemAvailable), None if unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _gb(n: float) -> str:
    return f"{n / 1e9:.1f} GB" if n >= 1e8 else f"{n / 1e6:.0f} MB"


def _scratch_dir() -> str | None:
    d = get_settings().spool_dir
    return str(d) if d is not None and Path(d).is_dir() else None


def run_cli_simulation(*, profile: str, strategy: str, cycles: int, seed: int,
                       pressure_limit_bar: float, sequence: list | None = None,
                       record: bool = False, progress=None,
                       control_rate_hz: float | None = None, supply_bar: float | None = None):
    """One run as ``valverig simulate`` makes it: :func:`cli_run_spec`, then
    :func:`simulate_cli_spec`."""
    spec, _ = cli_run_spec(profile=profile, strategy=strategy, cycles=cycles, seed=seed,
                           pressure_limit_bar=pressure_limit_bar, sequence=sequence,
                           control_rate_hz=control_rate_hz, supply_bar=supply_bar)
    return simulate_cli_spec(spec, record=record, progress=progress)


def simulate_cli_spec(spec, *, record: bool = False, progress=None):
    """Simulate ``spec`` after warming the compiled loop up, so ``wall_s`` is the simulation
    only. ``record`` keeps the full trace (``--plot``); without it the trace metrics read
    their channels from an unlinked scratch file (as the worker does), so memory stays flat
    however many cycles. Refuses up front a run whose trace (or scratch file) would not fit,
    with the estimate."""
    from ..physics.simulate import METRIC_CHANNELS, prepare, simulate, warm_up
    from ..worker.metric_buffer import MetricBuffer

    samples = prepare(spec).n_ctrl
    if record:
        need = samples * PLOT_BYTES_PER_SAMPLE
        avail = _memory_available_bytes()
        if avail is not None and need > avail:
            raise PhysicsError([Issue(("--plot",), (
                f"keeps the whole trace in memory: {samples:,} samples need about "
                f"{_gb(need)}, and {_gb(avail)} is available; plot a shorter run, or leave "
                "out --plot (the metrics need no trace)"))])
    else:
        import shutil

        need = samples * METRIC_BYTES_PER_SAMPLE
        where = _scratch_dir() or tempfile.gettempdir()
        free = shutil.disk_usage(where).free
        avail = _memory_available_bytes()
        if need > free and (avail is None or need > avail):
            raise PhysicsError([Issue(("scratch space",), (
                f"the trace metrics of {samples:,} samples need about {_gb(need)}, and "
                f"{where} has {_gb(free)} free (VALVERIG_SPOOL_DIR chooses the directory)"))])
    with err_console.status("loading the compiled model…", spinner="dots"):
        warm_up()
    if record:
        return simulate(spec, record=True, progress=progress)
    with MetricBuffer(len(METRIC_CHANNELS), _scratch_dir()) as rows:
        return simulate(spec, record=False, progress=progress, metric_rows=rows)


def result_payload(result) -> dict:
    m = result.metrics.to_dict()
    keys = ("torque_rms_error_nm", "torque_rms_error_pct", "torque_peak_error_pct",
            "stroke_times_s", "final_position_error_deg", "overshoot_deg", "peak_pressure_bar",
            "stable", "time_on_stops_s")
    assert result.spec.profile is not None
    return {
        "strategy": result.spec.strategy,
        "profile": result.spec.profile.name,
        "simulated_s": result.simulated_s,
        "wall_s": result.wall_s,
        # with the test-type metrics (issue 7): steps, loops, strokes, endurance, scalars;
        # settle_s: simulated after the sequence's end until its last stroke arrived
        "metrics": {**{k: m[k] for k in keys}, "settle_s": result.settle_s,
                    **(result.test_metrics or {})},
    }


def _cell(v) -> str:
    if isinstance(v, list):
        return json.dumps([round(x, 4) if isinstance(x, float) else x for x in v])
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def simulate_cmd(
    profile: Annotated[str, typer.Option(help="built-in profile name or a CSV file")] = (
        "paper-nominal"),
    strategy: Annotated[str, typer.Option(help="pressure_limitation | flow_control")] = (
        "pressure_limitation"),
    cycles: Annotated[int, typer.Option(min=1, max=10000, help="open+close strokes")] = 1,
    seed: Annotated[int, typer.Option(help="noise seed")] = 1,
    pressure_limit_bar: Annotated[float, typer.Option(help="the rig's pressure limit")] = 250.0,
    supply_bar: Annotated[float | None, typer.Option(
        help="strategy A's supply pressure P_s [bar] (default: 210 bar, raised with the "
             "profile's torque class up to --pressure-limit-bar)")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the result as JSON")] = False,
    plot: Annotated[Path | None, typer.Option(help="write a PNG of the run")] = None,
    sequence: Annotated[Path | None, typer.Option(
        help="a JSON file with a job's sequence (a list of steps: stroke, cycles, step, "
             "step_series, ramp_loop, ...); replaces --cycles")] = None,
) -> None:
    """One offline simulated run of the full model and its metrics."""
    if strategy not in ("pressure_limitation", "flow_control"):
        raise fail(f"--strategy must be pressure_limitation or flow_control, got {strategy!r}")
    steps = None
    if sequence is not None:
        try:
            steps = json.loads(sequence.read_text(encoding="utf-8"))
        except (OSError, ValueError) as err:
            raise fail(f"--sequence {sequence}: {err}") from None
    try:
        spec, warnings = cli_run_spec(profile=profile, strategy=strategy, cycles=cycles,
                                      seed=seed, pressure_limit_bar=pressure_limit_bar,
                                      sequence=steps, supply_bar=supply_bar)
        for w in warnings:
            warn(w)
        bar = RunProgress(err_console) if err_console.is_terminal else None
        try:
            result = simulate_cli_spec(spec, record=plot is not None, progress=bar)
        finally:
            if bar is not None:
                bar.close()
        payload = result_payload(result)
        if plot is not None:
            from ..reports.run_plot import plot_trace

            offset = None
            if spec.strategy == "pressure_limitation":
                from ..physics.simulate import prepare

                rec = prepare(spec).rec
                offset = float(rec["Q_pump"] / rec["k_rv"]) / 1e5  # Q_pump/k [bar]
            try:
                plot_trace(result.trace or {}, plot,
                           title=f"{payload['profile']} · {payload['strategy']}",
                           relief_offset_bar=offset)
            except OSError as err:
                raise fail(f"cannot write {plot}: {err.strerror}") from None
    except (PhysicsError, ValueError) as err:
        raise fail(error_line(err)) from None
    except MemoryError:
        raise fail("out of memory: the run does not fit"
                   + (" with --plot (it keeps the whole trace; leave it out or plot a shorter "
                      "run)" if plot is not None else "")) from None
    if as_json:
        sys.stdout.write(json.dumps(payload) + "\n")
        return
    m = payload["metrics"]
    t = Table(title=f"{payload['profile']} · {payload['strategy']}", show_header=False)
    for k, v in m.items():
        if v is None or isinstance(v, dict) or (isinstance(v, list) and (
                not v or isinstance(v[0], dict))):
            continue  # the per-step/loop/stroke details: see --json
        t.add_row(k, escape(_cell(v)))
    t.add_row("simulated_s", f"{payload['simulated_s']:.3f}")
    t.add_row("wall_s", f"{payload['wall_s']:.3f}")
    t.add_row("control_rate_hz", f"{result.spec.controller.rate_hz:g}")
    _output_console().print(t)


def _friction_summary(study: dict) -> dict:
    """The numbers of a friction study without its curves (for the JSON report)."""
    return {
        "strategy": study["strategy"], "seed": study["seed"],
        "friction": [{"factor": e["factor"], "torque_rms_error_pct": e["torque_rms_error_pct"]}
                     for e in study["friction"]],
        "profiles": [{k: e[k] for k in ("profile", "max_torque_nm", "torque_rms_error_pct")}
                     for e in study["profiles"]],
        "compensation": [{k: c[k] for k in ("factor", "run", "mean_simulated_bar",
                                             "mean_quasi_static_bar", "mean_pressure_bar",
                                             "share_of_pressure_pct")}
                         for c in study["compensation"]],
    }


def analyze_cmd(
    as_json: Annotated[bool, typer.Option("--json", help="print the report as JSON")] = False,
    plot: Annotated[Path | None, typer.Option(
        help="write a PNG: Fig. 5, Fig. 10, |Krig_B| and |Krig_A| against K_pos")] = None,
    friction_plot: Annotated[Path | None, typer.Option(
        help="also simulate the paper's Fig. 12/13 (rig friction x0/x1/x2, the scaled "
             "profiles, the pressure that compensates friction) and write them as a PNG")] = (
        None),
    strategy: Annotated[str, typer.Option(
        help="strategy of the --friction-plot runs: pressure_limitation | flow_control")] = (
        "pressure_limitation"),
) -> None:
    """Rig sizing and linear analysis: l(α), τ(α), pressure for Mref, Gref root locus, Krig."""
    from ..physics import ControllerSettings
    from ..physics.analysis import analysis_report, plot_analysis

    if strategy not in ("pressure_limitation", "flow_control"):
        raise fail(f"--strategy must be pressure_limitation or flow_control, got {strategy!r}")
    report = analysis_report(settings=ControllerSettings(
        rate_hz=get_settings().control_rate_hz))
    if plot is not None:
        try:
            plot_analysis(report, plot)
        except OSError as err:
            raise fail(f"cannot write {plot}: {err.strerror}") from None
    if friction_plot is not None:
        from ..physics.friction_study import friction_study
        from ..physics.simulate import warm_up
        from ..reports.friction_plot import plot_friction

        with err_console.status("simulating the friction and profile runs…", spinner="dots"):
            warm_up()
            study = friction_study(strategy)
        try:
            plot_friction(study, friction_plot)
        except OSError as err:
            raise fail(f"cannot write {friction_plot}: {err.strerror}") from None
        report["friction_study"] = _friction_summary(study)
    if as_json:
        sys.stdout.write(json.dumps(report) + "\n")
        return
    rv = report["relief_valve"]
    t = Table(title="rig sizing and linear analysis", show_header=False)
    for row in report["pressure_for_torque"]:
        t.add_row(f"p for {row['torque_nm']:.0f} N·m at {row['angle_deg']:g} deg",
                  f"{row['pressure_bar']:.1f} bar")
    t.add_row("relief k", f"{rv['k_m3_s_pa']:.3g} m³/(s·Pa)")
    t.add_row("relief ωn, ζ", f"{rv['omega_n_rad_s']:.1f} rad/s, {rv['zeta']:.4f}")
    t.add_row("node compliance", f"{rv['compliance_m3_pa']:.4g} m³/Pa")
    t.add_row("closed-loop poles", ", ".join(f"{a:.1f}{b:+.1f}j"
                                            for a, b in rv["closed_loop_poles_rad_s"]))
    t.add_row("critical k", f"{rv['critical_k_m3_s_pa']:.3g} m³/(s·Pa)")
    for k, v in report["krig_rot_nm_rad"].items():
        t.add_row(f"Krig_rot {k}", f"{v:.4g} N·m/rad")
    sg = report["small_gain"]
    t.add_row("small gain, strategy B", f"max |Krig_rot|/K_pos {sg['max_ratio']:.3f} "
              f"({'met' if sg['satisfied'] else 'not met'})")
    a = report["strategy_a"]["along_stroke"]
    t.add_row("small gain, strategy A", "max |Krig_A,rot|/K_pos " + ", ".join(
        f"{n} {a[n]['max_ratio']:.2f}" for n in ("opening", "closing")))
    fs = report.get("friction_study")
    if fs is not None:
        for e in fs["friction"]:
            t.add_row(f"e_rms, rig friction x{e['factor']:g}",
                      f"{e['torque_rms_error_pct']:.2f} %")
        for c in fs["compensation"]:
            t.add_row(f"friction x{c['factor']:g} compensation, {c['run']}",
                      f"{c['mean_simulated_bar']:.2f} bar simulated, "
                      f"{c['mean_quasi_static_bar']:.2f} bar quasi-static "
                      f"({c['share_of_pressure_pct']:.1f} % of P)")
    _output_console().print(t)


def robustness_cmd(
    samples: Annotated[int, typer.Option(min=0, max=100000,
                                         help="Monte Carlo samples per row and strategy")] = 20,
    seed: Annotated[int, typer.Option(help="seed of the study")] = 1,
    as_json: Annotated[bool, typer.Option("--json", help="print the study as JSON")] = False,
) -> None:
    """The paper's Monte Carlo robustness study (Tables IV and V) for both strategies."""
    from ..physics import ControllerSettings
    from ..physics.robustness import Base, run_study, total_runs

    total = total_runs(samples)
    # every run of the study at the configured control rate (VALVERIG_CONTROL_RATE_HZ)
    base = Base(controller=ControllerSettings(rate_hz=get_settings().control_rate_hz))
    try:
        with _progress() as prog:
            task = prog.add_task("robustness runs", total=total)
            study = run_study(samples=samples, seed=seed, base=base,
                              progress=lambda done, _t: prog.update(task, completed=done))
    except (PhysicsError, ValueError) as err:  # e.g. a control rate off the plant's step
        raise fail(f"VALVERIG_CONTROL_RATE_HZ={base.controller.rate_hz:g}: {error_line(err)}"
                   if "control period" in str(err) else error_line(err)) from None
    if as_json:
        sys.stdout.write(json.dumps(study) + "\n")
        return
    names = {"flow_control": "A (flow)", "pressure_limitation": "B (pressure)"}
    out = _output_console()
    for table in ("IV", "V"):
        t = Table(title=f"Table {table}: " + ("tested positioner" if table == "IV" else "rig"))
        t.add_column("parameter")
        t.add_column("perturbation")
        for s in names.values():
            t.add_column(f"{s} degradation")
            t.add_column(f"{s} verdict")
            t.add_column("paper")
        for row in study["rows"]:
            if row["table"] != table:
                continue
            cells = [row["parameter"], row["perturbation"]]
            for s in names:
                r = row[s]
                cells += [f"{r['degradation_pct']:+.0f} % (unstable {r['unstable_count']}/"
                          f"{r['samples']})", r["verdict"], row["paper"][s]]
            t.add_row(*cells)
        out.print(t)
    a = study["agreement"]
    nom = study["nominal"]
    out.print(
        "nominal e_rms: " + ", ".join(f"{names[s]} {v['torque_rms_error_pct']:.2f} %"
                                      for s, v in nom.items())
        + f" · verdicts agreeing with the paper: {a['agree']} of {a['of']}"
    )


def register(app: typer.Typer) -> None:
    app.command("simulate")(simulate_cmd)
    app.command("analyze")(analyze_cmd)
    app.command("robustness")(robustness_cmd)
