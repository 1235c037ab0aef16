"""Offline simulation commands: ``simulate``, ``analyze``, ``robustness``."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from ..physics.errors import PhysicsError

err_console = Console(stderr=True)
out_console = Console()


def fail(message: str, code: int = 2) -> typer.Exit:
    """One clear line on stderr and a non-zero exit (no traceback)."""
    err_console.print(f"[bold red]error:[/] {message}", highlight=False, soft_wrap=True)
    return typer.Exit(code)


def _progress() -> Progress:
    return Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/"
                    "{task.total}"), TimeElapsedColumn(), TimeRemainingColumn(),
                    console=err_console, transient=True)


def run_cli_simulation(*, profile: str, strategy: str, cycles: int, seed: int,
                       pressure_limit_bar: float, sequence: list | None = None):
    """Build the run the CLI asks for: the default simulated actuator sized to the profile's
    torque class (s_M = max torque / 5000 N·m, physics.md sec. 8.6), on a rig with the given
    pressure limit; warm the compiled loop up first so ``wall_s`` is the simulation only."""
    from ..physics import (
        PositionerParameters,
        RigParameters,
        RunSpec,
        SimOptions,
        load_profile,
        simulate,
    )
    from ..physics.sequence import Cycles, Stroke
    from ..physics.simulate import warm_up

    prof = load_profile(profile)
    try:
        rig = RigParameters(pressure_limit_bar=pressure_limit_bar)
    except ValueError as err:
        raise PhysicsError("--pressure-limit-bar must be between 10 and 700 bar") from err
    s_m = prof.max_torque_nm / rig.nominal_torque_nm
    if sequence is not None:
        from ..physics.sequence import parse_sequence

        seq = parse_sequence(sequence)
    else:
        seq = [Stroke()] if cycles == 1 else [Cycles(count=cycles)]
    spec = RunSpec(strategy=strategy, profile=prof, rig=rig,
                   positioner=PositionerParameters().scaled(s_m), sequence=seq,
                   options=SimOptions(seed=seed))
    warm_up()
    return simulate(spec, record=True)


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
        # with the test-type metrics (issue 7): steps, loops, strokes, endurance, scalars
        "metrics": {**{k: m[k] for k in keys}, **(result.test_metrics or {})},
    }


def simulate_cmd(
    profile: Annotated[str, typer.Option(help="built-in profile name or a CSV file")] = (
        "paper-nominal"),
    strategy: Annotated[str, typer.Option(help="pressure_limitation | flow_control")] = (
        "pressure_limitation"),
    cycles: Annotated[int, typer.Option(min=1, max=10000, help="open+close strokes")] = 1,
    seed: Annotated[int, typer.Option(help="noise seed")] = 1,
    pressure_limit_bar: Annotated[float, typer.Option(help="the rig's pressure limit")] = 250.0,
    as_json: Annotated[bool, typer.Option("--json", help="print the result as JSON")] = False,
    plot: Annotated[Path | None, typer.Option(help="write a PNG of the run")] = None,
    sequence: Annotated[Path | None, typer.Option(
        help="a JSON file with a job's sequence (a list of steps: stroke, cycles, step, "
             "step_series, ramp_loop, ...); replaces --cycles")] = None,
) -> None:
    """One offline simulated run of the full model and its metrics."""
    from ..reports.run_plot import plot_trace

    if strategy not in ("pressure_limitation", "flow_control"):
        raise fail(f"--strategy must be pressure_limitation or flow_control, got {strategy!r}")
    steps = None
    if sequence is not None:
        try:
            steps = json.loads(sequence.read_text(encoding="utf-8"))
        except (OSError, ValueError) as err:
            raise fail(f"--sequence {sequence}: {err}") from None
    try:
        with err_console.status("simulating…", spinner="dots"):
            result = run_cli_simulation(profile=profile, strategy=strategy, cycles=cycles,
                                        seed=seed, pressure_limit_bar=pressure_limit_bar,
                                        sequence=steps)
    except (PhysicsError, ValueError) as err:
        raise fail(str(err)) from None
    payload = result_payload(result)
    if plot is not None:
        try:
            plot_trace(result.trace or {}, plot,
                       title=f"{payload['profile']} · {payload['strategy']}")
        except OSError as err:
            raise fail(f"cannot write {plot}: {err.strerror}") from None
    if as_json:
        sys.stdout.write(json.dumps(payload) + "\n")
        return
    m = payload["metrics"]
    t = Table(title=f"{payload['profile']} · {payload['strategy']}", show_header=False)
    for k, v in m.items():
        if v is None or isinstance(v, dict) or (isinstance(v, list) and (
                not v or isinstance(v[0], dict))):
            continue  # the per-step/loop/stroke details: see --json
        t.add_row(k, json.dumps(v) if isinstance(v, list) else f"{v:.4g}"
                  if isinstance(v, float) else str(v))
    t.add_row("simulated_s", f"{payload['simulated_s']:.3f}")
    t.add_row("wall_s", f"{payload['wall_s']:.3f}")
    out_console.print(t)


def analyze_cmd(
    as_json: Annotated[bool, typer.Option("--json", help="print the report as JSON")] = False,
    plot: Annotated[Path | None, typer.Option(help="write a PNG: Fig. 5, Fig. 10, |Krig|")] = (
        None),
) -> None:
    """Rig sizing and linear analysis: l(α), τ(α), pressure for Mref, Gref root locus, Krig."""
    from ..physics.analysis import analysis_report, plot_analysis

    report = analysis_report()
    if plot is not None:
        try:
            plot_analysis(report, plot)
        except OSError as err:
            raise fail(f"cannot write {plot}: {err.strerror}") from None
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
    out_console.print(t)


def robustness_cmd(
    samples: Annotated[int, typer.Option(min=0, max=100000,
                                         help="Monte Carlo samples per row and strategy")] = 20,
    seed: Annotated[int, typer.Option(help="seed of the study")] = 1,
    as_json: Annotated[bool, typer.Option("--json", help="print the study as JSON")] = False,
) -> None:
    """The paper's Monte Carlo robustness study (Tables IV and V) for both strategies."""
    from ..physics.robustness import run_study, total_runs

    total = total_runs(samples)
    with _progress() as prog:
        task = prog.add_task("robustness runs", total=total)
        study = run_study(samples=samples, seed=seed,
                          progress=lambda done, _t: prog.update(task, completed=done))
    if as_json:
        sys.stdout.write(json.dumps(study) + "\n")
        return
    names = {"flow_control": "A (flow)", "pressure_limitation": "B (pressure)"}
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
        out_console.print(t)
    a = study["agreement"]
    nom = study["nominal"]
    out_console.print(
        "nominal e_rms: " + ", ".join(f"{names[s]} {v['torque_rms_error_pct']:.2f} %"
                                      for s, v in nom.items())
        + f" · verdicts agreeing with the paper: {a['agree']} of {a['of']}"
    )


def register(app: typer.Typer) -> None:
    app.command("simulate")(simulate_cmd)
    app.command("analyze")(analyze_cmd)
    app.command("robustness")(robustness_cmd)
