"""Command line: ``adaptarm run | verify | certify | reproduce | campaign | sweep | sweep-report | hw | identify |
validate | scenarios``.

Exit codes: 0 success, 1 a verification check failed (or a hardware run tripped its supervisor), 2 bad
input, 3 the simulation diverged or its result is invalid (non-finite metrics, an estimate outside its
bounds), 4 a hardware run completed late (more of its deadlines missed than ``[supervisor]
max_missed_fraction``: status ``completed_late``), 130 stopped by Ctrl-C or SIGTERM (a hardware run: arm
stopped, log kept), 141 stdout closed by its reader (``| head``).  A hardware run whose log cannot be
written (a full disk: status ``log_failed``) exits 2 after the arm is stopped.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import signal
import sys
import threading
import warnings
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from . import __version__
from ._io import dumps_strict
from .errors import GainConditionWarning, ParameterError, ResultInvalid, SimulationDiverged

EXIT_OK, EXIT_CHECK_FAILED, EXIT_BAD_INPUT, EXIT_DIVERGED, EXIT_LATE, EXIT_INTERRUPTED = 0, 1, 2, 3, 4, 130
EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE, what a shell reports for a reader that left (`| head`)

# user text is shown as typed; a message is one line, never folded at the console's width (a path or a
# number cut in two cannot be copied from a log), and the terminal wraps it for the eye
err_console = Console(stderr=True, emoji=False, highlight=False, soft_wrap=True)


class _StderrLines(logging.Handler):
    """adaptarm's INFO messages (``compiling the loop ...``, verify's steps) as plain lines on stderr."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            err_console.print(self.format(record), markup=False, highlight=False)
        except Exception:  # noqa: BLE001 - a log line must never end a command
            self.handleError(record)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="adaptarm", description="Adaptive control of manipulators with actuator deficiency.")
    p.add_argument("--version", action="version", version=f"adaptarm {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("scenario", help="scenario name (see 'adaptarm scenarios')")
        sp.add_argument("--controller", default="pac", help="sac, bac, pac, pd or ct (default pac)")
        sp.add_argument("--set", dest="assignments", action="append", default=[], metavar="KEY=VALUE",
                        help="override a setting (repeatable); lists as 0.5,0.5 or [0.5,0.5]")
        sp.add_argument("--json", action="store_true", help="print one JSON object instead of tables")

    run = sub.add_parser("run", help="simulate one scenario with one controller")
    common(run)
    run.add_argument("--out", type=Path, help="write DIR/trace.parquet and DIR/summary.json")

    ver = sub.add_parser("verify", help="run the verification checks on a scenario")
    common(ver)
    ver.add_argument("--seed", type=int, default=0, help="seed of the random test points (default 0)")
    ver.add_argument("--horizon", type=float, default=None,
                     help="length of the run-based checks [s] (default 5, or t_final if shorter)")
    ver.add_argument("--certificate", type=Path, metavar="FILE",
                     help="also check the run against a certificate.json of 'adaptarm certify' (its region and premises)")

    cert = sub.add_parser("certify", help="prove the stability argument's premises over a region (certificate.json)")
    common(cert)
    cert.add_argument("--region", type=Path, metavar="FILE.toml",
                      help="the region's entries (a [region] table: qd, dqd, ddqd, e, r, delta_hat, delta); "
                           "--set region.KEY=VALUE overrides one")
    cert.add_argument("--out", type=Path, help="write DIR/certificate.json (default out/certify-SCENARIO-CONTROLLER)")
    cert.add_argument("--horizon", type=float, default=None, help="span of the default trajectory box [s] (default t_final)")
    cert.add_argument("--rel-tol", type=float, default=0.05, help="branch and bound's relative gap (default 0.05)")
    cert.add_argument("--max-boxes", type=int, default=20000, help="at most this many ball evaluations (default 20000)")
    cert.add_argument("--seed", type=int, default=0, help="seed of the sampled bounds (default 0)")
    cert.add_argument("--search", action="store_true",
                      help="search the gains for the best cost subject to the certified premises (search.json)")
    cert.add_argument("--grid", action="append", default=[], metavar="GAIN=V1,V2,...",
                      help="with --search: the values of one gain (rho, kn, kr, mu, gamma_phi, gamma_delta; rho=auto; "
                           "per joint: kr=[[0.5,0.6],[1,1.2]]); repeatable")
    cert.add_argument("--budget", type=int, default=None, help="with --search: at most this many runs (default: the grid)")
    cert.add_argument("--cost", default=None, help="with --search: the metric to minimise, summed over joints (default ise)")
    cert.add_argument("--workers", type=int, default=None, help="with --search: processes of its sweep (default 1)")

    rep = sub.add_parser("reproduce", help="reproduce thesis chapters 4 and 5 (in simulation) and write one report")
    rep.add_argument("--out", type=Path, default=Path("out"), help="output folder (default out/)")
    rep.add_argument("--no-resume", action="store_true", help="recompute runs already present in the output folder")
    rep.add_argument("--skip-sensitivity", action="store_true", help="only the default runs of each chapter")
    rep.add_argument("--set", dest="assignments", action="append", default=[], metavar="KEY=VALUE",
                     help="override a setting of every run that has it, e.g. t_final=5 (repeatable)")

    camp = sub.add_parser("campaign", help="run a campaign (thesis-ch5: 5 cases x SAC/BAC/PAC on the QArm)")
    camp.add_argument("campaign", help="campaign name: thesis-ch5")
    camp.add_argument("--fidelity", default="motor",
                      help="ideal, friction, motor (default), sensing, limits or hardware (each adds to the one before; "
                           "'adaptarm scenarios qarm-deficiency60' describes them)")
    camp.add_argument("--out", type=Path, default=Path("out"), help="output folder (default out/)")
    camp.add_argument("--set", dest="assignments", action="append", default=[], metavar="KEY=VALUE",
                      help="override a setting of every run (repeatable)")
    camp.add_argument("--json", action="store_true", help="print one JSON object with a 'cases' list")
    camp.add_argument("--no-resume", action="store_true", help="recompute runs already present")
    camp.add_argument("--skip-sensitivity", action="store_true", help="only the 15 case x controller runs")

    sw = sub.add_parser("sweep", help="run a sweep specification (TOML) on all cores or a Dask cluster")
    sw.add_argument("spec", type=Path, help="sweep specification (TOML; see examples/)")
    sw.add_argument("--out", type=Path, help="output folder (default out/sweep-<spec name>)")
    sw.add_argument("--workers", type=int, help="worker processes (default: all cores)")
    sw.add_argument("--dask", metavar="ADDRESS", help="run on Dask: 'local' (a LocalCluster) or tcp://host:port")
    sw.add_argument("--json", action="store_true", help="print one JSON object with the table's path and statistics")

    swr = sub.add_parser("sweep-report", help="write the robustness report of a sweep folder")
    swr.add_argument("folder", type=Path, help="the sweep's output folder")
    swr.add_argument("--metric", help="metric to map (default: the spec's, else ise)")
    swr.add_argument("--x", help="swept setting on the x axis (default: the first grid)")
    swr.add_argument("--y", help="swept setting on the y axis (default: the second grid)")
    swr.add_argument("--require", dest="requirement", action="append", default=[], metavar="METRIC=BOUND",
                     help="tracking requirement, e.g. max_error_deg=2 (repeatable; default: the spec's)")
    swr.add_argument("--json", action="store_true", help="print the report's summary as one JSON object")

    hw = sub.add_parser("hw", help="run a controller on an arm (backends: sim, dynamixel, qarm) or emulate a servo bus")
    hw_sub = hw.add_subparsers(dest="hw_command", required=True)
    hw_run = hw_sub.add_parser("run", help="run a hardware configuration (TOML)")
    hw_run.add_argument("config", type=Path, help="hardware configuration (TOML; e.g. examples/qarm-pac-60.toml)")
    hw_run.add_argument("--backend", default="sim", help="sim (default), qarm or dynamixel")
    hw_run.add_argument("--port", help="dynamixel: the serial port (e.g. the emulator's pseudo-terminal); "
                                        "qarm: the board identifier (e.g. the virtual QArm's URI)")
    hw_run.add_argument("--duration", type=float, help="seconds (default: the configuration's)")
    hw_run.add_argument("--out", type=Path, help="log folder (default out/hw-<config name>)")
    hw_run.add_argument("--json", action="store_true", help="print the outcome as one JSON object")
    hw_emu = hw_sub.add_parser("emulate", help="emulate the configuration's Dynamixel servos on a pseudo-terminal")
    hw_emu.add_argument("config", type=Path,
                        help="hardware configuration (TOML) whose [dynamixel] servos to emulate (e.g. examples/dynamixel-2dof.toml)")
    hw_emu.add_argument("--fault", action="append", default=[], metavar="KIND:ID:T",
                        help="inject a fault on servo ID at T seconds: no_reply, bad_crc, frozen, overload, "
                             "overheating, slow (repeatable)")
    hw_emu.add_argument("--duration", type=float, help="stop after this many seconds (default: until Ctrl-C)")
    hw_check = hw_sub.add_parser("check", help="pre-flight checks only: nothing moves")
    hw_check.add_argument("config", type=Path, help="hardware configuration (TOML) to check")
    hw_check.add_argument("--json", action="store_true", help="print the passed checks as one JSON object")

    ident = sub.add_parser("identify", help="fit a model's parameters, friction and effectiveness to a log")
    ident.add_argument("log", type=Path, help="a hw run log folder, a run --out folder, or a .csv / .mat file (with --map)")
    ident.add_argument("--map", type=Path, help="column map of an imported .csv / .mat file (TOML; see the README)")
    ident.add_argument("--model", help="qarm-shoulder-elbow, or a scenario name (its plant); default: the log's scenario's plant")
    ident.add_argument("--cutoff-hz", type=float, default=10.0, help="zero-phase low-pass [Hz] (default 10)")
    ident.add_argument("--torque", default="auto", help="applied (delivered), commanded, or auto (default)")
    ident.add_argument("--min-speed", type=float, default=0.1, help="leave out rows slower than this [rad/s] (default 0.1)")
    ident.add_argument("--confidence", type=float, default=0.95, help="of the intervals (default 0.95)")
    ident.add_argument("--hold", default="auto", help="when each logged torque acted: start, end, none or auto "
                                                      "(default: end for a hardware log's current, else start)")
    ident.add_argument("--out", type=Path, help="write DIR/identify.json, .md and .csv")
    ident.add_argument("--json", action="store_true", help="print one JSON object")

    val = sub.add_parser("validate", help="a log beside its closed- and open-loop replays in simulation (a report)")
    val.add_argument("log", type=Path, help="a hw run log folder, a run --out folder, or a .csv / .mat file (with --map)")
    val.add_argument("--map", type=Path, help="column map of an imported .csv / .mat file (TOML; see the README)")
    val.add_argument("--against", help="scenario to replay on (default: the log's)")
    val.add_argument("--set", dest="assignments", action="append", default=[], metavar="KEY=VALUE",
                     help="change a setting of the replays from the log's, e.g. fidelity=sensing (repeatable)")
    val.add_argument("--out", type=Path, help="output folder (default out/validate-<log name>)")
    val.add_argument("--json", action="store_true", help="print one JSON object")

    fit = sub.add_parser("fit-ch5", help="fit the unknown hardware effects to the thesis's Tables 5.1-5.5 (a global search)")
    fit.add_argument("--out", type=Path, default=Path("out") / "fit-ch5", help="output folder (default out/fit-ch5)")
    fit.add_argument("--seed", type=int, default=2023, help="of the search (default 2023)")
    fit.add_argument("--popsize", type=int, default=5, help="population per parameter (default 5)")
    fit.add_argument("--generations", type=int, default=8, help="generations after the first (default 8)")
    fit.add_argument("--workers", type=int, help="processes (default: all cores)")
    fit.add_argument("--held-out", default="deficiency40", help="the case left out of the fit and predicted")
    fit.add_argument("--t-final", type=float, help="run length [s] (default 100, the thesis's; shorter only to try)")
    fit.add_argument("--install", action="store_true",
                     help="make the result the 'hardware' fidelity level (writes the package's qarm_hardware_fit.json)")

    scen = sub.add_parser("scenarios", help="list the scenarios; with NAME, one scenario's settings (units, ranges)")
    scen.add_argument("name", nargs="?", metavar="NAME",
                      help="a scenario (or urdf:PATH): its settings with defaults, units, allowed values and meaning")
    scen.add_argument("--json", action="store_true", help="print one JSON object")
    return p


def _cell_width(cell: str, kind: str) -> int:
    """The width a cell needs: all of it in a column that never wraps, its longest word in one that does."""
    from rich.cells import cell_len
    from rich.text import Text

    plain = Text.from_markup(cell).plain
    if kind == "text":
        return max((cell_len(word) for word in plain.split()), default=0)
    return max((cell_len(line) for line in plain.splitlines()), default=0)


def _print_table(out: Console, title: str, columns: list[tuple[str, str]], rows: list[list[str]], *,
                 keep: int = 1) -> None:
    """Print ``rows`` as rich tables whose numbers and names are never cut, at any console width.

    Parameters
    ----------
    out : the console (80 columns when it is not a terminal and COLUMNS is not set).
    title : of the table (markup escaped here).
    columns : ``(header, kind)`` per column (headers escaped here); ``kind`` ``"number"`` or ``"name"``:
        never wrapped (a number stays whole); ``"text"``: wrapped between words, a longer word folded.
    rows : the cells (rich markup: callers escape user text).
    keep : the leading columns repeated in every part when the table is split.

    Notes
    -----
    Rich narrows a table wider than the console by ellipsizing its cells: here the columns after the
    first ``keep`` are instead split over as many tables as the width needs, each repeating those
    first columns; a table that cannot be split so is printed one ``header: value`` line per cell.
    """
    from rich.markup import render

    need = [max([_cell_width(escape(h), k), *(_cell_width(r[i], k) for r in rows)]) + 2  # + padding
            for i, (h, k) in enumerate(columns)]

    def fits(idx: list[int]) -> bool:
        return sum(need[i] for i in idx) + len(idx) + 1 <= out.width  # + the borders

    head, rest = list(range(keep)), list(range(keep, len(columns)))
    parts: list[list[int]] = []
    for i in rest:
        if parts and fits([*head, *parts[-1], i]):
            parts[-1].append(i)
        else:
            parts.append([i])
    parts = parts or [[]]
    if not all(fits([*head, *part]) for part in parts):  # too narrow for one column beside the first
        out.print(f"{title}:", markup=False)
        for row in rows:
            out.print("  " + " / ".join(render(row[i]).plain for i in head), markup=False)
            for i in rest:
                out.print(f"    {columns[i][0]}: {render(row[i]).plain}", markup=False)
        return
    for number, part in enumerate(parts, 1):
        idx = [*head, *part]
        suffix = f" (part {number} of {len(parts)})" if len(parts) > 1 else ""
        table = Table(title=escape(title + suffix))
        for i in idx:
            header, kind = columns[i]
            table.add_column(escape(header), justify="right" if kind == "number" else "left",
                             no_wrap=kind != "text", overflow="fold")
        for row in rows:
            table.add_row(*(row[i] for i in idx))
        out.print(table)


def _run(args: argparse.Namespace, out: Console) -> int:
    from .scenarios import get_scenario, parse_assignments

    scenario = get_scenario(args.scenario)
    _check_controller(scenario, args.controller)
    settings = scenario.settings(parse_assignments(args.assignments))
    if args.out:
        _check_writable("--out", args.out)  # before the work, not after it
    result = scenario.run(settings, args.controller)
    summary = result.summary()
    reason = result.meta.get("engine_reason")
    if reason and getattr(settings, "engine", None) == "auto":  # once, on stderr: a note, not the run's output
        err_console.print(f"engine: python, because {reason}", markup=False)
    if args.out:
        result.save(args.out)  # kept for diagnosis even when the result is invalid
    result.check()  # exit 3 with the reason: non-finite metrics, an estimate outside its bounds
    if args.json:
        print(dumps_strict(summary))
        return EXIT_OK
    m = result.metrics
    rows = [[escape(label), *[f"{v:.4g}" for v in values]] for label, values in (  # "[rad^2 s]" is text, not markup
        ("integral e^2 [rad^2 s]", m.ise), ("integral tau^2 [N^2 m^2 s]", m.ist),
        ("RMS error [deg]", m.rms_error_deg), ("max error [deg]", m.max_error_deg),
        ("final delta_hat", result.delta_hat[-1].tolist()), ("bound enforcements", result.bound_enforcements),
    )]
    _print_table(out, f"{scenario.name} / {args.controller.upper()} ({result.mode}, {result.t[-1]:g} s)",
                 [("metric", "text"), *((f"joint {j + 1}", "number") for j in range(result.n_joints))], rows)
    out.print(f"average error {m.average_error_deg:.4g} deg; wall time {result.meta['wall_time_s']:.2f} s")
    window = summary.get("metrics_window")
    if window and window.get("metrics"):  # metrics_from: the figures over t >= its start
        w = window["metrics"]
        out.print(f"from t = {window['first_sample']:g} s (metrics_from = {window['from']}): max error "
                  f"{', '.join(f'{v:.4g}' for v in w['max_error_deg'])} deg, RMS error "
                  f"{', '.join(f'{v:.4g}' for v in w['rms_error_deg'])} deg", markup=False)
    if args.out:
        out.print(f"wrote {args.out / 'trace.parquet'} and {args.out / 'summary.json'}")
    return EXIT_OK


def _certify(args: argparse.Namespace, out: Console) -> int:
    """``adaptarm certify``: the work is in :mod:`adaptarm.certify.cli`."""
    from .certify.cli import run_certify

    return run_certify(args, out, _print_table, _check_writable)


def _check_controller(scenario: Any, controller: str) -> None:
    try:
        scenario.check_controller(controller)
    except ParameterError as exc:
        raise ParameterError("--controller", exc.message) from None


def _check_writable(name: str, folder: Path) -> None:
    """``folder`` exists (or is created) and takes a file; else a ParameterError naming the option."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / ".adaptarm-write-probe"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise ParameterError(name, f"cannot write to {folder}: {exc.strerror or exc}") from None


def _verify(args: argparse.Namespace, out: Console) -> int:
    from .scenarios import get_scenario, parse_assignments
    from .verification import run_verification

    scenario = get_scenario(args.scenario)
    _check_controller(scenario, args.controller)
    settings = scenario.settings(parse_assignments(args.assignments))
    if args.horizon is None:
        args.horizon = min(5.0, float(settings.t_final))  # type: ignore[attr-defined]
    if not (math.isfinite(args.horizon) and args.horizon > 0):
        raise ParameterError("--horizon", f"must be a finite number > 0, got {args.horizon}")
    if args.horizon > settings.t_final:  # type: ignore[attr-defined]
        raise ParameterError("--horizon", f"must be <= t_final = {settings.t_final:g} s, got {args.horizon:g}"  # type: ignore[attr-defined]
                                          " (set t_final too for a longer check)")
    if args.seed < 0:
        raise ParameterError("--seed", f"must be >= 0, got {args.seed}")
    certificate = None
    if args.certificate is not None:  # issue 20: refused before any work if made for another closed loop
        from .certify.cli import certificate_checks, matching_certificate

        certificate = matching_certificate(scenario, settings, args.controller, args.certificate)
    checks = run_verification(scenario, settings, args.controller, seed=args.seed, horizon=args.horizon)
    if certificate is not None:  # the run against the certificate's region and premises
        checks = [*checks, *certificate_checks(scenario, settings, args.controller, certificate, args.horizon)]
    passed = all(c.passed for c in checks)
    if args.json:
        print(dumps_strict({"scenario": scenario.name, "controller": args.controller, "passed": passed,
                          "checks": [c.to_dict() for c in checks]}))
    else:
        rows = [[escape(c.name), "[green]yes[/]" if c.passed else "[red]NO[/]", f"{c.value:.3g}", f"{c.tolerance:.3g}",
                 escape(c.detail)] for c in checks]
        _print_table(out, f"verification: {scenario.name} / {args.controller.upper()}",
                     [("check", "name"), ("passed", "name"), ("value", "number"), ("tolerance", "number"),
                      ("what", "text")], rows, keep=2)
    return EXIT_OK if passed else EXIT_CHECK_FAILED


def _reproduce(args: argparse.Namespace, out: Console) -> int:
    from .reports.reproduce import reproduce_thesis
    from .scenarios import parse_assignments

    _check_writable("--out", args.out)
    paths = reproduce_thesis(args.out, resume=not args.no_resume, sensitivity=not args.skip_sensitivity, console=out,
                             overrides=parse_assignments(args.assignments))
    out.print(f"report: {paths['markdown']} and {paths['html']}")
    return EXIT_OK


def _campaign(args: argparse.Namespace, out: Console) -> int:
    from .reports.ch5 import campaign_report, campaign_summary
    from .scenarios import FIDELITY_LEVELS, parse_assignments

    if args.campaign != "thesis-ch5":
        raise ParameterError("campaign", f"unknown campaign {args.campaign[:60]!r}; available: thesis-ch5")
    if args.fidelity not in FIDELITY_LEVELS:
        raise ParameterError("--fidelity", f"must be one of {', '.join(FIDELITY_LEVELS)}, got {args.fidelity[:60]!r}")
    overrides = parse_assignments(args.assignments)
    if "fidelity" in overrides:
        raise ParameterError("fidelity", "is set by --fidelity for a campaign, not by --set")
    _check_writable("--out", args.out)
    outcomes, paths, _ = campaign_report(
        args.out, fidelity=args.fidelity, overrides=overrides, resume=not args.no_resume,
        sensitivity=not args.skip_sensitivity, console=out,
    )
    summary = campaign_summary(outcomes, args.fidelity)
    if args.json:
        print(dumps_strict(summary))
    else:
        rows = []
        for entry in summary["cases"]:
            if entry.get("diverged"):
                rows.append([escape(entry["case"]), escape(entry["controller"]), "diverged", "", "", ""])
                continue
            m = entry["metrics"]
            rows.append([escape(entry["case"]), escape(entry["controller"]), f"{m['ise'][0]:.4g}", f"{m['ise'][1]:.4g}",
                         f"{m['average_error_deg']:.3g}",
                         ", ".join(f"{100 * v:.1f}" for v in entry["saturation_fraction"])])
        _print_table(out, f"thesis-ch5, fidelity {args.fidelity}",
                     [("case", "name"), ("controller", "name"), ("int e1^2", "number"), ("int e2^2", "number"),
                      ("avg error [deg]", "number"), ("saturated [%]", "text")], rows, keep=2)
        abstract = summary["abstract_error_rad2s"]
        for c in ("sac", "bac", "pac"):
            thesis = abstract["thesis_abstract"].get(c)
            out.print(
                f"{c.upper()}: mean over the cases of int e1^2 + int e2^2 = {abstract['ours'][c]:.4g} rad^2 s "
                f"(thesis tables {abstract['thesis_tables'][c]:.4g}" + (f", abstract {thesis:g}" if thesis else "") + "); "
                f"time-averaged error norm (ours) {summary['average_error_deg'][c]:.3g} deg",
                markup=False,
            )
        out.print(f"report: {paths['markdown']} and {paths['html']}")
    return EXIT_OK


def _sweep(args: argparse.Namespace, out: Console) -> int:
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    from .sweeps import load_spec, run_sweep

    spec = load_spec(args.spec)
    if args.workers is not None and args.workers < 1:
        raise ParameterError("--workers", f"must be >= 1, got {args.workers}")
    folder = args.out or Path("out") / f"sweep-{args.spec.stem}"
    columns = (TextColumn("sweep"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[rate]} runs/s"),
               TimeRemainingColumn())
    # the bar starts with the work: a refusal before it (a damaged folder, a bad peer) is one line alone
    bar = Progress(*columns, console=err_console, transient=bool(args.json))
    task = None
    started: dict[str, float] = {}

    def progress(done: int, total: int) -> None:
        import time

        nonlocal task
        if task is None:
            bar.start()
            task = bar.add_task("sweep", total=None, rate="-")
        now = time.perf_counter()
        first = started.setdefault("t", now)
        base = started.setdefault("done", done)
        rate = (done - base) / (now - first) if now > first else 0.0
        bar.update(task, completed=done, total=total, rate=f"{rate:.1f}")

    try:
        path, stats = run_sweep(spec, folder, workers=args.workers, dask=args.dask, progress=progress,
                                note=lambda message: err_console.print(f"note: {message}", markup=False))
    finally:
        if task is not None:
            bar.stop()
    if args.json:
        print(dumps_strict({"table": str(path), **stats}))
    else:
        out.print(f"{stats['runs']} runs ({stats['computed']} computed now, {stats['executor']}, {stats['workers']} "
                  f"workers) in {stats['wall_s']:.1f} s: {path}", markup=False)
    return EXIT_OK


def _sweep_report(args: argparse.Namespace, out: Console) -> int:
    from .scenarios import parse_assignments
    from .sweeps.report import sweep_report

    requirement = None
    if args.requirement:
        requirement = {}
        try:
            pairs = parse_assignments(args.requirement)
        except ParameterError as exc:
            raise ParameterError("--require", exc.message.replace("key=value", "METRIC=BOUND")) from None
        for key, value in pairs.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ParameterError("--require", f"{key} needs a finite number bound >= 0 (metrics are never "
                                                  f"negative), got {value!r}")
            requirement[key] = float(value)
    summary = sweep_report(args.folder, metric=args.metric, x=args.x, y=args.y, requirement=requirement)
    if args.json:  # stdout: the summary alone
        print(dumps_strict(summary))
    else:
        out.print(f"report: {summary['report']} and {summary['html']}", markup=False)
    return EXIT_OK


def _hw(args: argparse.Namespace, out: Console) -> int:
    from .hardware import build_setup, load_config, preflight, run
    from .hardware.runner import make_backend

    cfg = load_config(args.config)
    if args.hw_command == "emulate":
        return _hw_emulate(args, cfg, out)
    setup = build_setup(cfg)
    if args.hw_command == "check":
        passed = preflight(cfg, setup)
        if args.json:
            print(dumps_strict({"passed": True, "checks": passed}))
        else:
            for line in passed:
                out.print(f"ok: {line}", markup=False)
        return EXIT_OK
    if args.duration is not None and not (0 < args.duration <= 24 * 3600):
        raise ParameterError("--duration", f"must be in (0, 86400] s, got {args.duration}")
    backend = make_backend(args.backend, cfg, setup, args.port)
    folder = args.out or Path("out") / f"hw-{args.config.stem}"
    paced = cfg.sim.paced if args.backend == "sim" else True
    outcome = run(cfg, backend, folder, setup=setup, paced=paced, duration=args.duration)
    limit = cfg.supervisor.max_missed_fraction
    summary = {"status": outcome.status, "trip": outcome.trip.to_dict() if outcome.trip else None,
               "samples": outcome.samples, "timing": outcome.timing, "max_missed_fraction": limit,
               "log": str(folder), "stop_errors": outcome.stop_errors}
    if outcome.stop_errors:  # the arm may still be driven: say so loudly, whatever else is printed
        err_console.print("[red]STOP FAILED:[/] " + escape("; ".join(outcome.stop_errors)) +
                          " -- the arm may not be at zero PWM: cut its power")
    if outcome.status == "log_failed":  # e.g. a full disk: the run was stopped, the arm first
        kept = (f"{folder / 'run.json'} could not be written either: the log folder is incomplete (its run.json "
                "says running)" if outcome.log_incomplete else
                f"run.json records it (status log_failed); log.arrow holds the {outcome.samples} samples written before")
        raise ParameterError("--out", f"{outcome.log_error}; the arm was stopped first (zero PWM, torque off); {kept}")
    if outcome.status == "completed_late":  # on stderr, so that --json keeps stdout one object
        t = outcome.timing
        err_console.print(f"[yellow]warning:[/] the run completed late: {100 * t['missed_fraction']:.3g} % of its "
                          f"deadlines were missed ({t['missed']}, {t['skipped']} of them skipped cycles, the log's "
                          f"gaps), above supervisor.max_missed_fraction = {100 * limit:g} %; exit {EXIT_LATE}",
                          markup=True, highlight=False)
    late_trip = outcome.trip is not None and outcome.trip.rule == "missed_deadlines"
    if (outcome.status == "completed_late" or late_trip) and outcome.timing.get("lateness"):
        err_console.print(f"late: {outcome.timing['lateness']}", markup=False)
    if args.json:
        print(dumps_strict(summary))
    else:
        out.print(f"{outcome.status}: {outcome.samples} samples logged in {folder}" +
                  (f"; tripped: {outcome.trip}" if outcome.trip else ""), markup=False)
        t = outcome.timing
        out.print(f"compute median {t['compute_median_us']:.0f} us, p99 {t['compute_p99_us']:.0f} us; "
                  f"{t['missed']} missed deadlines", markup=False)
    return {"completed": EXIT_OK, "completed_late": EXIT_LATE, "interrupted": EXIT_INTERRUPTED}.get(outcome.status,
                                                                                                 EXIT_CHECK_FAILED)


def _hw_emulate(args: argparse.Namespace, cfg: Any, out: Console) -> int:
    import time

    from .hardware.emulator import FAULTS, SWITCH_INTERVAL, BusEmulator

    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ParameterError("--duration", f"must be a finite number of seconds > 0, got {args.duration}")
    faults = []
    for item in args.fault:
        parts = item.split(":")
        try:
            kind, dxl_id, at = parts[0], int(parts[1]), float(parts[2])
        except (IndexError, ValueError):
            raise ParameterError("--fault", f"expected KIND:ID:T, got {item[:80]!r}") from None
        if not (math.isfinite(at) and at >= 0):
            raise ParameterError("--fault", f"time T must be a finite number >= 0, got {parts[2]!r}")
        if kind not in FAULTS:
            raise ParameterError("--fault", f"kind must be one of {', '.join(FAULTS)}, got {kind!r}")
        faults.append((at, kind, dxl_id))
    # this process is the emulator's: its bus thread waits at most this long for the GIL with a request to answer
    sys.setswitchinterval(SWITCH_INTERVAL)
    with BusEmulator(cfg) as emu:
        ids = [i for ids in cfg.dynamixel.ids for i in ids]
        unknown = [i for _, _, i in faults if i not in ids]
        if unknown:
            raise ParameterError("--fault", f"servo {unknown[0]} is not on the bus (ids {ids})")
        print(emu.port, flush=True)
        out.print(f"emulating servos {ids} on {emu.port}; Ctrl-C stops", markup=False)
        start = time.perf_counter()
        # Ctrl-C and SIGTERM (raised as KeyboardInterrupt by main) leave through the context: the bus
        # and plant threads stop and the pseudo-terminal closes; main exits 130
        while args.duration is None or time.perf_counter() - start < args.duration:
            now = time.perf_counter() - start
            for fault in [f for f in faults if f[0] <= now]:
                emu.inject(fault[1], fault[2])
                faults.remove(fault)
                out.print(f"t = {now:.2f} s: {fault[1]} on servo {fault[2]}", markup=False)
            time.sleep(0.01)
    return EXIT_OK


def _identification_model(name: str | None, log: Any) -> tuple[Any, Any]:
    """The model ``adaptarm identify`` fits (``--model``: a model or scenario name; default the log's
    scenario's plant) and the actuation of the log's scenario (for its back-EMF), or None."""
    from .logs.replay import logged_run
    from .models.qarm import qarm_shoulder_elbow
    from .scenarios import get_scenario

    logged, logged_controller, logged_settings = logged_run(log)

    def build(scenario: Any, settings: dict[str, Any]) -> Any:
        controller = logged_controller if logged_controller in scenario.controllers else scenario.controllers[0]
        kept = {k: v for k, v in settings.items()
                if k in scenario.settings_model.model_fields and k not in scenario.fixed_settings()}
        return scenario.build(scenario.settings(kept), controller)

    setup, failure = None, None
    if logged:  # one build of the run the log records: its plant and its actuator chain
        try:
            setup = build(get_scenario(logged), logged_settings)
        except ParameterError as exc:
            failure = exc
    actuation = setup.effectiveness if setup is not None else None
    if name == "qarm-shoulder-elbow":
        return qarm_shoulder_elbow(rotor_inertia=True, friction_width=0.01), actuation
    if name is None:
        if failure is not None:
            raise failure
        if setup is None:
            raise ParameterError("--model", "the log does not say which arm it is: give --model (qarm-shoulder-elbow or "
                                            "a scenario name)")
        return setup.model, actuation
    try:
        scenario = get_scenario(name)
    except ParameterError as exc:
        raise ParameterError("--model", f"{exc.message} (or qarm-shoulder-elbow)") from None
    return build(scenario, {}).model, actuation


def _identify(args: argparse.Namespace, out: Console) -> int:
    from .identification import electrical_damping, identify
    from .logs import read_log

    log = read_log(args.log, args.map)
    model, actuation = _identification_model(args.model, log)
    if args.out:
        _check_writable("--out", args.out)
    try:
        fit = identify(log, model, cutoff_hz=args.cutoff_hz, torque=args.torque, confidence=args.confidence,
                       min_speed=args.min_speed, hold=args.hold, back_emf=electrical_damping(actuation))
    except ParameterError as exc:  # name the command-line option, not the keyword
        option = {"cutoff_hz": "--cutoff-hz", "min_speed": "--min-speed", "torque": "--torque", "hold": "--hold",
                  "confidence": "--confidence", "model": "--model"}.get(exc.parameter, exc.parameter)
        raise ParameterError(option, exc.message) from None
    if args.out:
        fit.save(args.out)
    if args.json:
        print(dumps_strict(fit.to_dict()))
        return EXIT_OK
    pct = f"{100 * fit.confidence:g} %"
    rows = [[escape(name), f"{e:.5g}", escape(f"[{lo:.5g}, {hi:.5g}]"), f"{nom:.5g}", escape(unit)]
            for name, e, lo, hi, nom, unit in zip(fit.names, fit.estimate, fit.ci_low, fit.ci_high, fit.nominal,
                                                  fit.units, strict=True)]
    _print_table(out, f"identification: {fit.model} from {args.log.name} ({fit.rows} equations)",
                 [("parameter", "text"), ("estimate", "number"), (f"{pct} interval", "number"), ("nominal", "number"),
                  ("unit", "text")], rows)
    out.print(f"condition number {fit.condition_number:.3g}; RMS torque residual "
              + ", ".join(f"{v:.3g}" for v in fit.residual_rms) + f" N m; relative residual {fit.relative_residual:.3g}",
              markup=False)
    if fit.effectiveness is not None and fit.effectiveness_ci is not None:
        out.print("effectiveness: " + "; ".join(f"joint {j + 1} {v:.4g} [{c[0]:.4g}, {c[1]:.4g}]" for j, (v, c) in
                                                enumerate(zip(fit.effectiveness, fit.effectiveness_ci, strict=True))),
                  markup=False)
    for note in fit.notes:
        out.print(f"note: {note}", markup=False)
    if args.out:
        out.print(f"wrote {args.out / 'identify.md'}, identify.json and identify.csv", markup=False)
    return EXIT_OK


def _validate(args: argparse.Namespace, out: Console) -> int:
    from .logs import read_log
    from .reports.validation import validate_log, write_validation
    from .scenarios import parse_assignments

    log = read_log(args.log, args.map)
    folder = args.out or Path("out") / f"validate-{args.log.stem}"
    _check_writable("--out", folder)
    try:
        v = validate_log(log, against=args.against, overrides=parse_assignments(args.assignments))
    except ParameterError as exc:
        if args.against and exc.parameter == "scenario":
            raise ParameterError("--against", exc.message) from None
        raise
    paths = write_validation(v, folder, args.log.name)
    if args.json:
        print(dumps_strict({**v.to_dict(), "report": str(paths["markdown"])}))
        return EXIT_OK
    metrics = v.metrics()
    runs = metrics["run"].str.replace(" replay", "").str.replace("-loop", "").tolist()  # log, closed, open
    rows = [[escape(str(col)), *(f"{value:.4g}" for value in metrics[col])] for col in metrics.columns if col != "run"]
    _print_table(out, f"validation: {args.log.name} against {v.basis.scenario.name} / {v.basis.controller.upper()}",
                 [("metric", "text"), *((run, "number") for run in runs)], rows)
    for mode, rows in v.differences().items():
        fits = ", ".join(f"{r['signal']} {r['fit_percent']:.1f} %" for r in rows if r["signal"].startswith("angle"))
        out.print(f"{mode}-loop fit: {fits}", markup=False)
    handling = v.basis.gap_handling()
    if handling:
        out.print(f"note: {handling}", markup=False)
    for mode, reason in v.failures.items():
        out.print(f"{mode}-loop replay did not run: {reason}", markup=False)
    out.print(f"report: {paths['markdown']} and {paths['html']}", markup=False)
    return EXIT_OK


def _fit_ch5(args: argparse.Namespace, out: Console) -> int:
    import shutil

    from .reports.ch5_fit import fit_hardware
    from .scenarios.qarm_ch5 import HARDWARE_FIT_PATH

    if args.workers is not None and args.workers < 1:
        raise ParameterError("--workers", f"must be >= 1, got {args.workers}")
    if args.t_final is not None and not (math.isfinite(args.t_final) and args.t_final > 0):
        raise ParameterError("--t-final", f"must be a finite number of seconds > 0, got {args.t_final}")
    if args.install and args.t_final is not None:
        raise ParameterError("--install", "installs only a fit on the thesis's 100 s runs (leave out --t-final)")
    if not 0 <= args.seed < 2**32:
        raise ParameterError("--seed", f"must be in [0, 2^32), got {args.seed}")
    for name, value in (("--popsize", args.popsize), ("--generations", args.generations)):
        if value < (2 if name == "--popsize" else 1):
            raise ParameterError(name, f"must be >= {2 if name == '--popsize' else 1}, got {value}")
    from .scenarios import CASES

    if args.held_out not in CASES:
        raise ParameterError("--held-out", f"must be one of {', '.join(CASES)}, got {args.held_out[:60]!r}")
    _check_writable("--out", args.out)
    try:
        report = fit_hardware(args.out, seed=args.seed, popsize=args.popsize, generations=args.generations,
                              workers=args.workers, held_out=args.held_out, t_final=args.t_final, console=out)
    except ParameterError as exc:
        raise ParameterError({"held_out": "--held-out"}.get(exc.parameter, f"--{exc.parameter}"), exc.message) from None
    best = ", ".join(f"{k} = {v:.4g}" for k, v in report["best"].items())
    scores = report["scores"]
    out.print(f"best: {best}", markup=False)
    out.print(f"RMS log10 error: fitted {scores['fitted']['fit_cases']:.3f} on the fit cases, "
              f"{scores['fitted']['held_out']:.3f} on {report['held_out']} (held out); motor fidelity "
              f"{scores['motor (before)']['all']:.3f}", markup=False)
    if args.install:
        shutil.copyfile(args.out / "fit.json", HARDWARE_FIT_PATH)
        out.print(f"installed as the 'hardware' fidelity: {HARDWARE_FIT_PATH}", markup=False)
    out.print(f"wrote {args.out / 'fit.json'}", markup=False)
    return EXIT_OK


def _scenarios(args: argparse.Namespace, out: Console) -> int:
    """``scenarios``: one line per scenario; ``scenarios NAME``: that scenario's settings."""
    import textwrap

    from .scenarios import all_scenarios, controller_names, get_scenario
    from .scenarios.registry import describe_scenario, describe_settings

    if args.name is None:
        listed = [describe_scenario(sc) for sc in all_scenarios().values()]
        if args.json:
            print(dumps_strict({"scenarios": listed, "controllers": list(controller_names())}))
            return EXIT_OK
        rows = [[escape(s["name"]), "-" if s["joints"] is None else str(s["joints"]),
                 escape(s["description"] + ("" if s["available"] else f" (not available: {s['reason']})"))]
                for s in listed]
        _print_table(out, "scenarios", [("scenario", "name"), ("joints", "number"), ("description", "text")], rows)
        out.print(f"controllers (every scenario): {', '.join(controller_names())}", markup=False)
        out.print("'adaptarm scenarios NAME' prints one scenario's settings, with units and allowed values; a URDF "
                  "file is the scenario urdf:PATH", markup=False, soft_wrap=False)
        return EXIT_OK
    scenario = get_scenario(args.name)  # an unknown name: exit 2, with the names that come close
    info = describe_scenario(scenario)
    settings = describe_settings(scenario)  # a scenario that cannot be built here: exit 2 with the reason
    if args.json:
        print(dumps_strict({**info, "settings": settings}))
        return EXIT_OK
    width = max(40, out.width)

    def say(text: str, indent: str = "") -> None:  # wrapped between words, a number or an interval never cut
        import re

        kept = re.sub(r"([(\[][^\s)\]]*), ([^\s)\]]*[)\]])", "\\1,\xa0\\2", text)  # "(0, 1]" stays whole
        for line in textwrap.wrap(kept, width, initial_indent=indent, subsequent_indent=indent,
                                  break_long_words=False, break_on_hyphens=False):
            out.print(line.replace("\xa0", " "), markup=False, highlight=False, soft_wrap=True)

    say(f"{info['name']}: {info['description']}")
    say(f"{info['joints']} joints, {info['parameters']} model parameters; controllers: {', '.join(info['controllers'])}")
    say("Set with --set NAME=VALUE (run, verify) or in a sweep's [settings]. A per-joint setting takes one number "
        "for every joint or a list, joint 1 first; a sweep key such as delta[0] is the list's first entry, joint 1.")
    group = None
    for s in settings:
        if s["group"] != group:
            group = s["group"]
            out.print("", markup=False)
            out.print(group, markup=False, highlight=False)
        unit = f" [{s['unit']}]" if s["unit"] else ""
        say(f"{s['name']} = {json.dumps(s['default'])}{unit}", "  ")
        allowed = "allowed: " + s["kind"] + (f"; {s['rule']}" if s["rule"] else "")
        say(f"{s['description']}; {allowed}" if s["description"] else allowed, "      ")
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code (see module docstring)."""
    args = _parser().parse_args(argv)
    out = Console(stderr=bool(getattr(args, "json", False)), emoji=False, highlight=False)  # stdout pure JSON with --json
    handlers: dict[str, Any] = {
        "run": _run, "verify": _verify, "reproduce": _reproduce, "campaign": _campaign, "scenarios": _scenarios,
        "sweep": _sweep, "sweep-report": _sweep_report, "hw": _hw, "identify": _identify,
        "validate": _validate, "fit-ch5": _fit_ch5, "certify": _certify,
    }
    previous = signal.getsignal(signal.SIGTERM)
    # a hardware run handles its signals itself (it stops the arm first); only the main thread may set one
    handle_term = ((args.command != "hw" or args.hw_command == "emulate")
                   and threading.current_thread() is threading.main_thread())
    if handle_term:
        signal.signal(signal.SIGTERM, _terminate)
    lines = _StderrLines(logging.INFO)
    announcer = logging.getLogger("adaptarm")  # its INFO lines: compiling (adaptarm.compile), verify's steps
    announcer.addHandler(lines)
    level, announcer.level = announcer.level, logging.INFO
    with warnings.catch_warnings():
        warnings.simplefilter("always", GainConditionWarning)
        warnings.showwarning = lambda msg, *a, **k: err_console.print(f"[yellow]warning:[/] {escape(str(msg))}")  # type: ignore[assignment]
        try:
            return int(handlers[args.command](args, out))
        except ParameterError as exc:
            err_console.print(f"[red]error:[/] {escape(str(exc))}")  # user text: no markup (e.g. "kr[0]")
            return EXIT_BAD_INPUT
        except SimulationDiverged as exc:
            err_console.print(f"[red]diverged:[/] {escape(str(exc))}")
            if getattr(args, "json", False):
                print(dumps_strict({"diverged": True, "time": exc.time, "signal": exc.signal, "message": str(exc)}))
            return EXIT_DIVERGED
        except ResultInvalid as exc:
            err_console.print(f"[red]invalid result:[/] {escape(str(exc))}")
            if getattr(args, "json", False):
                print(dumps_strict({"invalid": True, "message": str(exc)}))
            return EXIT_DIVERGED
        except BrokenPipeError:  # the reader of stdout left (`adaptarm run ... --json | head`): nothing to say to it
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())  # so the interpreter's own flush at exit does not fail again
            os.close(devnull)
            return EXIT_BROKEN_PIPE
        except KeyboardInterrupt:
            if args.command == "hw" and args.hw_command == "emulate":
                err_console.print("interrupted: the bus emulator stopped and closed its port", markup=False)
            else:
                err_console.print(f"interrupted: {args.command} stopped; finished runs are kept, nothing is "
                                  "half-written", markup=False)
            return EXIT_INTERRUPTED  # the console script then leaves at once (entry)
        finally:
            announcer.removeHandler(lines)
            announcer.setLevel(level)
            if handle_term:
                signal.signal(signal.SIGTERM, previous)


def _terminate(signum: int, frame: Any) -> None:
    """SIGTERM stops a run as Ctrl-C does (between the loop's chunks, files written atomically)."""
    raise KeyboardInterrupt


def entry() -> None:  # pragma: no cover - console script
    code = main()
    if code == EXIT_INTERRUPTED:
        # Everything is stopped and on disk: temporary files were removed as the interrupt unwound,
        # sweep workers stopped, an arm brought to zero PWM and its log closed.  Leave without the
        # interpreter's shutdown: at a load of 6-8 it takes 1.3-1.8 s (modules, finalizers), and a
        # process pool's exit hooks can wait for a feeder thread that writes to dead workers.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":  # pragma: no cover
    entry()
