"""Every command of the README's shell blocks runs, with the real CLI in a temporary folder, to the outcome
the README describes (issue 21, "Done when").

The README's fenced ``bash``/``sh``/``shell``/``console`` blocks are parsed (comments dropped, backslash
continuations joined, a ``$`` prompt stripped; in a ``console`` block only the prompted lines are commands)
and each command is looked up in exactly one of three tables:

- :data:`NORMAL`: run in ``make test``, in README order, in one temporary folder shared by the whole
  README, since a later command may read what an earlier one wrote (``identify out/hw-qarm-pac-60`` reads
  the log of ``hw run examples/qarm-pac-60.toml``). Select them together: ``-k`` on one alone may miss
  its input.
- :data:`SLOW`: the long ones (a full ``reproduce``, the 675-run sweep, ``fit-ch5``), in ``make test-slow``,
  in a folder of their own.
- :data:`SKIP`: what cannot run here, each with its reason.

A command in none of them, or a table entry the README no longer has, fails
:func:`test_every_readme_command_is_run_or_skipped_with_a_reason`, so a new README command cannot go
untested silently. Each command runs through ``bash -c`` with the venv's ``bin`` first on ``PATH`` (the
``adaptarm`` console script, as a user types it) and ``MPLBACKEND=Agg``; the folder is prepared as
:data:`PREPARED` says. A command passes when it exits with a code the README gives for it and leaves the
files and output it describes.
"""

from __future__ import annotations

import ast
import contextlib
import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
BIN = Path(sys.executable).parent  # the venv's bin: adaptarm, python, ruff
SHELL_FENCES = frozenset({"bash", "sh", "shell", "console"})
FENCE = re.compile(r"^(?P<indent>\s*)(?P<fence>`{3,}|~{3,})\s*(?P<info>[^`\s]*)")
EXAMPLE_PORT = "/dev/pts/3"  # the README's example of what `hw emulate` prints
EMULATOR_WAIT_S = 120.0  # for its first line: it builds the scenario's plant first


# --------------------------------------------------------------------------------------------------
# parsing the README
# --------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Command:
    """One command of a README shell block."""

    text: str  # as bash reads it: the comment dropped, continuations joined by one space
    line: int  # README line (1-based) where it starts
    block: int  # README line of its block's opening fence


def strip_comment(line: str) -> str:
    """``line`` without its shell comment: a ``#`` that starts a word outside quotes starts one, as in bash."""
    quote: str | None = None
    escaped = False
    for i, ch in enumerate(line):
        if escaped:
            escaped = False
        elif ch == "\\" and quote != "'":
            escaped = True
        elif quote is not None:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i].rstrip()
    return line.rstrip()


def shell_commands(markdown: str) -> list[Command]:
    """The commands of ``markdown``'s shell blocks, in order.

    Parameters
    ----------
    markdown
        The text of a Markdown file.

    Returns
    -------
    list of Command
        One per command line: blank and comment-only lines dropped, a line ending in ``\\`` joined with
        the next, a leading ``$ `` prompt stripped (in a ``console`` block only prompted lines are
        commands; the others are output, and a ``> `` prompt marks a continuation).
    """
    commands: list[Command] = []
    lines = markdown.splitlines()
    i = 0
    while i < len(lines):
        opened = FENCE.match(lines[i])
        if not opened:
            i += 1
            continue
        fence, lang, block = opened["fence"], opened["info"].lower(), i + 1
        i += 1
        body: list[tuple[int, str]] = []
        while i < len(lines):
            closed = FENCE.match(lines[i])
            if closed and closed["fence"][0] == fence[0] and len(closed["fence"]) >= len(fence) and not closed["info"]:
                break
            body.append((i + 1, lines[i]))
            i += 1
        i += 1
        if lang in SHELL_FENCES:
            commands.extend(_block_commands(body, console=lang == "console", block=block))
    return commands


def _block_commands(body: list[tuple[int, str]], *, console: bool, block: int) -> Iterator[Command]:
    pending: str | None = None
    start = 0
    for number, raw in body:
        text = raw.strip()
        if pending is not None:  # the continuation of the line before
            text = text[2:] if console and text.startswith("> ") else text
        elif text.startswith("$ "):
            text, start = text[2:].lstrip(), number
        elif console or not text or text.startswith("#"):
            continue  # output, a blank line or a comment
        else:
            start = number
        if text.endswith("\\") and not text.endswith("\\\\"):
            pending = (pending or "") + text[:-1].rstrip() + " "
            continue
        command = strip_comment((pending or "") + text)
        pending = None
        if command:
            yield Command(command, start, block)
    if pending is not None:
        raise ValueError(f"README block at line {block}: the last line ends in a continuation '\\'")


# --------------------------------------------------------------------------------------------------
# what each command must do
# --------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Ran:
    """What a command did."""

    command: str
    code: int | None  # None: it ran past its timeout and was killed
    stdout: str
    stderr: str
    seconds: float

    @property
    def words(self) -> str:
        """stdout with every run of whitespace as one space, so that a line the console wrapped reads whole."""
        return " ".join(self.stdout.split())


Check = Callable[[Path, Ran], None]


@dataclass(frozen=True)
class Outcome:
    """What the README says a command does, and how the test checks it."""

    says: str  # the README's words for its outcome
    exit: frozenset[int] = frozenset({0})
    files: tuple[str, ...] = ()  # paths (glob patterns) it leaves, relative to the folder
    output: tuple[str, ...] = ()  # regular expressions its stdout (whitespace collapsed) matches
    check: Check | None = None  # a further check of what it printed or wrote
    env: Callable[[Path], dict[str, str]] | None = None  # extra environment, given the folder
    before: Callable[[Path], None] | None = None  # prepares an input (see PREPARED)
    background: bool = False  # started in the background for the next command (the emulator)
    emulator_port: bool = False  # the README's example port is replaced by the emulator's
    wallclock: bool = False  # paced to the real clock
    timeout: float = 600.0  # [s]; generous: a first compile on a busy machine takes a minute


def _json(ran: Ran) -> Any:
    try:
        return json.loads(ran.stdout)
    except json.JSONDecodeError as exc:
        raise AssertionError(f"stdout is not one JSON object ({exc}): {ran.stdout[:300]!r}") from None


def _parquet_rows(path: Path) -> Any:
    import pandas as pd

    return pd.read_parquet(path)


def _check_hw_check(ws: Path, ran: Ran) -> None:
    assert re.search(r"^ok: gain condition \(3\.37\) holds", ran.stdout, re.M), ran.stdout
    assert not (ws / "out" / "hw-qarm-pac-60").exists(), "hw check is pre-flight only, yet it wrote a run log"


def _check_hw_run(folder: str) -> Check:
    def check(ws: Path, ran: Ran) -> None:
        info = json.loads((ws / folder / "run.json").read_text())
        status = {0: "completed", 4: "completed_late"}[ran.code]  # exit 4 is completed late, the log complete
        assert info["status"] == status, (info["status"], info["trip"])
        assert re.search(rf"\b{status}: \d+ samples logged in {folder}\b", ran.words), ran.stdout
        from adaptarm.hardware import load_log

        result = load_log(ws / folder)  # the README: load_log(...) gives a SimulationResult of the run
        assert result.t.size > 100 and result.q.shape == (result.t.size, 2)
    return check


def _check_urdf_sweep(ws: Path, ran: Ran) -> None:
    rows = _parquet_rows(ws / "out" / "sweep-urdf-deficiency" / "runs.parquet")
    assert len(rows) == 108, len(rows)  # the README: its 108 runs of 10 s
    # the README: PAC diverges in the 6 runs where the shoulder delivers 20 % (delta[0] = -0.8), BAC tracks
    # everywhere, and SAC meets the 2 deg requirement in 17 % of the runs
    diverged = rows[rows["diverged"]]
    assert (diverged["controller"] == "pac").all() and len(diverged) == 6, diverged[["controller", "delta[0]"]]
    assert (diverged["delta[0]"] == -0.8).all(), diverged["delta[0]"].tolist()
    sac = rows[rows["controller"] == "sac"]
    worst = sac[[c for c in rows.columns if re.fullmatch(r"rms_error_deg\d+", c)]].max(axis=1)
    share = float(((worst <= 2.0) & ~sac["diverged"]).mean())
    assert round(100 * share) == 17, share


def _check_ch4_sweep(ws: Path, ran: Ran) -> None:
    rows = _parquet_rows(ws / "out" / "sweep-ch4-deficiency-map" / "runs.parquet")
    assert len(rows) == 675 and set(rows["controller"]) == {"sac", "bac", "pac"}, (len(rows), set(rows["controller"]))


def _check_run_out(ws: Path, ran: Ran) -> None:
    summary = json.loads((ws / "runs" / "bac" / "summary.json").read_text())
    assert summary["controller"] == "bac" and summary["settings"]["t_final"] == 20, summary["settings"]
    assert summary["settings"]["delta_hat0"] in (-0.6, [-0.6, -0.6]), summary["settings"]["delta_hat0"]


def _check_run_json(ws: Path, ran: Ran) -> None:
    summary = _json(ran)
    keys = {"scenario", "controller", "settings", "metrics", "final", "bound_enforcements", "engine", "wall_time_s"}
    assert keys <= summary.keys(), keys - summary.keys()
    assert {"ise", "ist", "ist_applied", "rms_error_deg", "max_error_deg", "average_error_deg"} <= summary["metrics"].keys()
    assert {"delta_hat", "phi_hat"} <= summary["final"].keys()


def _check_verify_ch4(ws: Path, ran: Ran) -> None:
    checks = {c["name"]: c for c in _json(ran)["checks"]}
    assert all({"name", "passed", "value", "tolerance"} <= c.keys() for c in checks.values())
    # the README: every implementation check and lyapunov_proof_* pass, but bounding_function_3_29 fails,
    # ||X|| / ||z|| reaching 1.58 (PAC) against rho = 0.35
    assert [n for n, c in checks.items() if not c["passed"]] == ["bounding_function_3_29"], checks
    assert "||X|| / ||z|| = 1.58 against rho = 0.35" in checks["bounding_function_3_29"]["detail"]


def _verdicts(table: str) -> dict[str, bool]:
    """check name -> passed, from the rows of `verify`'s table (``│ name │ yes │ ...``)."""
    return {m[1]: m[2] == "yes" for m in re.finditer(r"^│ (\w+)\s+│ (yes|NO)\s+│", table, re.M)}


def _check_verify_urdf(ws: Path, ran: Ran) -> None:
    verdicts = _verdicts(ran.stdout)
    # the README: urdf:PATH keeps the generic gains, so (3.29) fails and lyapunov_proof_pac is vacuous, and
    # verify exits 1 and says so; every other check passes (update_paths from next to a bound: the raised
    # gain diverges), and the model's identities hold on every shipped file
    assert verdicts.get("bounding_function_3_29") is False and verdicts.get("lyapunov_proof_pac") is False, verdicts
    assert {name for name, ok in verdicts.items() if not ok} == {"bounding_function_3_29", "lyapunov_proof_pac"}, verdicts
    model = ("inertia_symmetric", "inertia_positive_definite", "skew_symmetry", "regressor_identity",
             "forward_inverse_dynamics")
    assert all(verdicts.get(name) for name in model), verdicts


def _check_identify(ws: Path, ran: Ran) -> None:
    fit = json.loads((ws / "fit" / "identify.json").read_text())
    # qarm-deficiency60: each joint delivers 40 % of its torque; the README: the effectiveness from a log
    assert fit["effectiveness"] == pytest.approx([0.4, 0.4], abs=0.02), fit["effectiveness"]


def _check_campaign(ws: Path, ran: Ran) -> None:
    report = _json(ran)
    assert {"campaign", "fidelity", "cases", "abstract_error_rad2s", "average_error_deg"} <= report.keys()
    assert report["fidelity"] == "motor" and len(report["cases"]) == 15, (report["fidelity"], len(report["cases"]))


def _check_reproduce(ws: Path, ran: Ran) -> None:
    for chapter in ("ch4", "ch5"):
        assert list((ws / "out" / chapter / "figures").glob("*.png")), f"no figures under out/{chapter}/figures"
        runs = [p for p in (ws / "out" / chapter / "runs").iterdir() if p.is_dir()]
        assert runs, f"no runs under out/{chapter}/runs"
        for run in runs:  # trace.parquet + summary.json; a run that diverged keeps its summary only (its message)
            summary = json.loads((run / "summary.json").read_text())
            assert summary.get("diverged") is True or (run / "trace.parquet").is_file(), f"{run.name} lacks its trace"
    # the README: run again with nothing new, it reads the runs, renders nothing and says so on stderr
    again = run_command(ran.command, ws, _environment(ws), timeout=1800)
    assert again.code == 0, again.stderr[-2000:]
    said = " ".join(again.stderr.split())
    assert re.search(r"runs: \d+ loaded from the store, 0 computed; figures: \d+ reused, 0 made", said), said[-2000:]


def _check_scenarios(ws: Path, ran: Ran) -> None:
    from adaptarm.scenarios.registry import all_scenarios

    missing = [name for name in all_scenarios() if name not in ran.stdout]
    assert not missing, f"scenarios does not list {missing}"
    assert re.search(r"controllers \(every scenario\): sac, bac, pac, pd, ct", ran.words), ran.stdout


def _check_scenario_settings(ws: Path, ran: Ran) -> None:
    for name in ("t_final", "rate_hz", "delta", "kr", "gamma_delta", "metrics_from"):
        assert re.search(rf"^\s*{name} = ", ran.stdout, re.M), f"scenarios thesis-ch4 lacks {name}"


def _check_fit_install(ws: Path, ran: Ran) -> None:
    installed = ws / "_package" / "adaptarm" / "scenarios" / "qarm_hardware_fit.json"
    said = "".join(ran.stdout.split())  # the console may fold a long path anywhere
    assert "".join(f"installed as the 'hardware' fidelity: {installed}".split()) in said, ran.stdout[-1000:]
    assert installed.read_bytes() == (ws / "out" / "fit-ch5" / "fit.json").read_bytes()
    assert _sha256(CHECKOUT_FIT) == FIT_BEFORE, "fit-ch5 --install wrote into the checkout, not its copy"


# ---- inputs the README leaves to the reader -------------------------------------------------------

def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


CHECKOUT_FIT = ROOT / "src" / "adaptarm" / "scenarios" / "qarm_hardware_fit.json"
FIT_BEFORE = _sha256(CHECKOUT_FIT)


def _readme_controller_plugin(ws: Path) -> None:
    """``my_laws``, the README's custom-controller block as the installed plugin its CLI line assumes: the
    block's imports, classes and functions (not its demonstration runs nor its in-session registration),
    ``sac_integral.settings = SACIntegralSettings`` and the entry point ``sac-integral = "my_laws:sac_integral"``,
    as the README says."""
    text = README.read_text()
    found = re.search(r"<!-- example: custom-controller -->\n```python\n(.*?)```", text, re.S)
    assert found, "the README lost its custom-controller example"
    source = found.group(1)
    lines = source.splitlines()
    kept = []
    for node in ast.parse(source).body:
        if isinstance(node, ast.Import | ast.ImportFrom | ast.ClassDef | ast.FunctionDef):
            first = min([node.lineno] + [d.lineno for d in getattr(node, "decorator_list", [])])
            kept.append("\n".join(lines[first - 1:node.end_lineno]))
    root = ws / "_plugin"
    root.mkdir()
    (root / "my_laws.py").write_text("\n\n\n".join(kept) + "\n\n\nsac_integral.settings = SACIntegralSettings\n")
    info = root / "my_laws-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: my-laws\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text('[adaptarm.controllers]\nsac-integral = my_laws:sac_integral\n')


def _lab_recording(ws: Path) -> None:
    """``lab.mat`` and ``lab-map.toml``: a recording from elsewhere and its column map. The recording is an
    unpaced 5 s ``hw run --backend sim`` of examples/qarm-pac-60.toml (no skipped cycles: a record from
    elsewhere with gaps is refused) saved as examples/import-map.toml reads it (Simulink "To Workspace",
    Structure With Time, angles in degrees); the map is that file."""
    import numpy as np
    import scipy.io

    config = (ws / "examples" / "qarm-pac-60.toml").read_text()
    config = re.sub(r"(?m)^paced = true", "paced = false", re.sub(r"(?m)^duration = .*$", "duration = 5.0", config))
    assert "paced = false" in config and "duration = 5.0" in config, "examples/qarm-pac-60.toml changed its layout"
    (ws / "lab-arm.toml").write_text(config)
    made = run_command("adaptarm hw run lab-arm.toml --backend sim --out lab-run", ws, _environment(ws), timeout=600)
    assert made.code == 0, made.stderr[-2000:]
    from adaptarm.hardware.log import read_log_table

    df = read_log_table(ws / "lab-run")[1].to_pandas()
    values = np.column_stack([np.degrees(df["q1"]), np.degrees(df["q2"]), df["tau1"], df["tau2"], df["current1"],
                              df["current2"]])
    scipy.io.savemat(ws / "lab.mat", {"logsout": {"time": df["t"].to_numpy()[:, None],
                                                  "signals": {"values": values, "dimensions": values.shape[1]}}})
    shutil.copyfile(ws / "examples" / "import-map.toml", ws / "lab-map.toml")


def _package_copy(ws: Path) -> None:
    """A copy of the package, first on ``PYTHONPATH``, so that ``fit-ch5 --install`` writes its
    ``qarm_hardware_fit.json`` and not the checkout's (which every other test reads)."""
    shutil.copytree(ROOT / "src" / "adaptarm", ws / "_package" / "adaptarm", ignore=shutil.ignore_patterns("__pycache__"))


def _plugin_env(ws: Path) -> dict[str, str]:
    return {"PYTHONPATH": str(ws / "_plugin")}


def _package_env(ws: Path) -> dict[str, str]:
    return {"PYTHONPATH": str(ws / "_package")}


#: What the folder holds besides what the commands write, and why.
PREPARED = {
    "examples/": "the commands name examples/*.toml; copied from the checkout",
    "src/adaptarm/models/urdf/": "examples/urdf-deficiency.toml names ../src/adaptarm/models/urdf/planar3.urdf (from its folder)",
    "my_arm.urdf": "the README's placeholder for the reader's URDF file: the shipped planar3.urdf",
    "_plugin/": "the installed plugin that `run ... --controller sac-integral` needs (_readme_controller_plugin)",
    "lab.mat, lab-map.toml": "the README's placeholders for a recording from elsewhere (_lab_recording)",
    "_package/": "fit-ch5 --install's target, a copy of the package (_package_copy)",
}

DYNAMIXEL_RUN = "adaptarm hw run examples/dynamixel-2dof.toml --backend dynamixel --port /dev/pts/3"

#: Run in ``make test``: command -> what the README says it does.
NORMAL: dict[str, Outcome] = {
    "adaptarm run thesis-ch4 --controller sac-integral --set ki=2": Outcome(
        "the README's custom controller, installed as a plugin, runs from the command line with its own ki",
        env=_plugin_env, before=_readme_controller_plugin),
    "adaptarm run planar3 --controller pac": Outcome("a run of the three-joint URDF arm", output=(r"average error",)),
    "adaptarm run arm7 --controller bac --set t_final=2 --set delta_after=[-0.85,-0.6,-0.6,-0.6,-0.6,-0.6,-0.6] "
    "--set t_fault=0.5": Outcome("a step fault on joint 1 of the seven-joint arm", output=(r"average error",)),
    "adaptarm run urdf:my_arm.urdf --controller pac --set t_final=5": Outcome("one run of the arm of a URDF file"),
    "adaptarm verify urdf:my_arm.urdf --controller pac": Outcome(
        "the model and law checks; with the generic gains (3.29) fails, so verify exits 1 and says so",
        exit=frozenset({1}), check=_check_verify_urdf),
    "adaptarm sweep examples/urdf-deficiency.toml": Outcome(
        "SAC, BAC, PAC over delta[0] x delta[1]: 108 runs; PAC diverges in 6, at delta[0] = -0.8; SAC meets 2 deg in 17 %",
        files=("out/sweep-urdf-deficiency/runs.parquet",), output=(r"\b108 runs\b",), check=_check_urdf_sweep),
    'adaptarm sweep-report out/sweep-urdf-deficiency --x "delta[0]" --y "delta[1]"': Outcome(
        "the robustness report", files=("out/sweep-urdf-deficiency/report.md", "out/sweep-urdf-deficiency/report.html")),
    "adaptarm hw check examples/qarm-pac-60.toml": Outcome("pre-flight only: nothing moves", check=_check_hw_check),
    "adaptarm run thesis-ch4 --controller bac --set t_final=20 --set delta_hat0=-0.6 --out runs/bac": Outcome(
        "--out DIR writes DIR/trace.parquet and DIR/summary.json", files=("runs/bac/trace.parquet", "runs/bac/summary.json"),
        output=(r"wrote runs/bac/trace\.parquet and runs/bac/summary\.json",), check=_check_run_out),
    "adaptarm run thesis-ch4 --controller pac --json": Outcome("one JSON object on stdout", check=_check_run_json),
    "adaptarm verify thesis-ch4 --controller pac --json": Outcome(
        '{"checks": [...]}; on the thesis\'s settings bounding_function_3_29 fails (1.58 against rho = 0.35): exit 1',
        exit=frozenset({1}), check=_check_verify_ch4),
    "adaptarm certify thesis-ch4 --controller pac": Outcome(  # issue 20
        "the thesis's gains: ratio_3_29 fails (3.588 against rho = 0.35): exit 1", exit=frozenset({1}),
        files=("out/certify-thesis-ch4-pac/certificate.json",), output=(r"ratio_3_29: fails",)),
    "adaptarm certify thesis-ch4 --controller pac --set rho=4.1 --set q0=0,0 --out out/cert-pac": Outcome(
        "every premise certified: exit 0", files=("out/cert-pac/certificate.json",), output=(r"verdict: certified",)),
    "adaptarm verify thesis-ch4 --controller pac --set rho=4.1 --set q0=0,0 --certificate out/cert-pac/certificate.json":
        Outcome("the run stays inside the region and every certificate check passes", output=(r"certificate_region",)),
    "adaptarm certify thesis-ch4 --controller pac --search": Outcome(  # issue 20, item 4
        "the best certified gains beside the best of all, with both costs: exit 0", output=(
            r"best certified", r"best of all", r"what certainty costs"),
        files=("out/certify-search-thesis-ch4-pac/search.json", "out/certify-search-thesis-ch4-pac/certificate.json")),
    "adaptarm certify thesis-ch4 --controller bac --search --grid kn=1,2,4 --budget 6 --set t_final=10 "
    "--out out/search-bac": Outcome("6 of the grid's 37 candidates run, the thesis's gains among them", output=(
        r"6 of 37 grid points run \(budget 6, seed 0\)",), files=("out/search-bac/search.json",)),
    "adaptarm run qarm-deficiency80 --controller bac --set fidelity=limits": Outcome("a QArm run with joint limits"),
    "adaptarm validate lab.mat --map lab-map.toml": Outcome(
        "a log beside its closed- and open-loop replays", before=_lab_recording,
        files=("out/validate-lab/validate.md", "out/validate-lab/validate.html"),
        output=(r"closed-loop fit: angle 1", r"open-loop fit: angle 1")),
    "adaptarm scenarios": Outcome("the scenarios, one line each, and the controllers", check=_check_scenarios),
    "adaptarm scenarios thesis-ch4": Outcome("one scenario's settings: defaults, units, allowed values",
                                             check=_check_scenario_settings),
}

#: Run in ``make test-slow``: command -> what the README says it does.
SLOW: dict[str, Outcome] = {
    # The paced runs are here, not in make test: paced to the wall clock, a run on a shared 2-core machine can
    # miss 10 deadlines in a row and trip (seen at load 1, compute p99 0.45 ms of a 2 ms period), which is the
    # runner doing its job, not a README error; identify reads the log of the first
    "adaptarm hw run examples/qarm-pac-60.toml --backend sim": Outcome(
        "the simulated QArm paced to the wall clock: completed, or completed_late with exit 4 (a busy machine)",
        exit=frozenset({0, 4}), files=("out/hw-qarm-pac-60/log.arrow",), check=_check_hw_run("out/hw-qarm-pac-60"),
        wallclock=True),
    "adaptarm identify out/hw-qarm-pac-60 --out fit": Outcome(
        "parameters, friction, effectiveness from the hw run's log (its gaps split into stretches)",
        files=("fit/identify.md", "fit/identify.json", "fit/identify.csv"), check=_check_identify),
    # The Dynamixel flow is here, not in make test: paced to the wall clock, two processes beside the machine's
    # other work. Against the emulator missed deadlines warn instead of tripping (issue 21 item 1), but on a
    # machine loaded beyond its cores the controller can still be kept off the processor for longer than the
    # servos' 20 ms Bus Watchdog, which trips (as it must), naming this machine's lateness
    # (tests/test_emulator_lateness.py holds the flow to that)
    "adaptarm hw emulate examples/dynamixel-2dof.toml": Outcome(
        "prints the pseudo-terminal (e.g. /dev/pts/3) and emulates the bus until Ctrl-C or SIGTERM, then exit 130",
        exit=frozenset({130}), background=True, wallclock=True),
    DYNAMIXEL_RUN: Outcome(
        "the Dynamixel backend against the emulator (the port it printed): completed, or completed_late (exit 4); "
        "then load_log('out/hw-dynamixel-2dof') gives the run",
        exit=frozenset({0, 4}), files=("out/hw-dynamixel-2dof/log.arrow",), check=_check_hw_run("out/hw-dynamixel-2dof"),
        emulator_port=True, wallclock=True),
    "adaptarm sweep examples/ch4-deficiency-map.toml": Outcome(
        "SAC, BAC, PAC over delta_1 x delta_2 (675 runs of 20 s)", files=("out/sweep-ch4-deficiency-map/runs.parquet",),
        output=(r"\b675 runs\b",), check=_check_ch4_sweep, timeout=3600),
    "adaptarm sweep-report out/sweep-ch4-deficiency-map": Outcome(
        "report.md / report.html with figures",
        files=("out/sweep-ch4-deficiency-map/report.md", "out/sweep-ch4-deficiency-map/report.html",
               "out/sweep-ch4-deficiency-map/fig/*.png")),
    "adaptarm reproduce --out out": Outcome(
        "what make demo runs: out/report.md and .html, figures, every run stored; run again, nothing is recomputed",
        files=("out/report.md", "out/report.html"), check=_check_reproduce, timeout=3600),
    "adaptarm campaign thesis-ch5 --fidelity motor --out out --json": Outcome(
        "the 15 chapter 5 runs, JSON on stdout, DIR/campaign-ch5.md and .html",
        files=("out/campaign-ch5.md", "out/campaign-ch5.html"), check=_check_campaign, timeout=3600),
    "adaptarm fit-ch5 --install": Outcome(
        "fits the hardware effects to Tables 5.1-5.5 (about 20 min) and installs the result as fidelity=hardware; "
        "here into a copy of the package", before=_package_copy, env=_package_env, files=("out/fit-ch5/fit.json",),
        check=_check_fit_install, timeout=3 * 3600),
}

#: Not run: command -> why.
SKIP: dict[str, str] = {
    "make demo": "creates .venv (pip, the network) and then runs `adaptarm reproduce --out out`, which the slow set runs",
    "make test": "the test-suite itself: running it from inside the suite would recurse",
}


# --------------------------------------------------------------------------------------------------
# running them
# --------------------------------------------------------------------------------------------------

def _environment(ws: Path, outcome: Outcome | None = None) -> dict[str, str]:
    env = {**os.environ, "MPLBACKEND": "Agg", "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}"}
    env.pop("PYTHONPATH", None)
    if outcome is not None and outcome.env is not None:
        env.update(outcome.env(ws))
    return env


def run_command(command: str, ws: Path, env: dict[str, str], *, timeout: float) -> Ran:
    """``command`` through ``bash -c`` in ``ws``; past ``timeout`` seconds its whole process group is killed."""
    start = time.monotonic()
    proc = subprocess.Popen(["bash", "-c", command], cwd=ws, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)  # its own group: a timeout ends its workers too
    try:
        out, err = proc.communicate(timeout=timeout)
        code: int | None = proc.returncode
    except subprocess.TimeoutExpired:
        _kill_group(proc)
        out, err = proc.communicate()
        code = None
    except BaseException:  # Ctrl-C or an error in the test: leave nothing running behind it
        _kill_group(proc)
        proc.wait()
        raise
    return Ran(command, code, out, err, time.monotonic() - start)


def _kill_group(proc: subprocess.Popen[str]) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)


def _judge(outcome: Outcome, ws: Path, ran: Ran) -> None:
    """Raise AssertionError naming what differs from the README's outcome."""
    tail = f"\n--- stdout (end) ---\n{ran.stdout[-3000:]}\n--- stderr (end) ---\n{ran.stderr[-3000:]}"
    if ran.code is None:
        raise AssertionError(f"`{ran.command}` still ran after {outcome.timeout:.0f} s (killed){tail}")
    if ran.code not in outcome.exit:
        raise AssertionError(f"`{ran.command}` exited {ran.code}, the README gives {sorted(outcome.exit)} "
                             f"({outcome.says}){tail}")
    for pattern in outcome.files:
        assert list(ws.glob(pattern)), f"`{ran.command}` left no {pattern} ({outcome.says}){tail}"
    for pattern in outcome.output:
        assert re.search(pattern, ran.words), f"`{ran.command}` printed nothing matching {pattern!r}{tail}"
    if outcome.check is not None:
        try:
            outcome.check(ws, ran)
        except AssertionError as exc:
            raise AssertionError(f"`{ran.command}`: {exc}{tail}") from None


@dataclass
class Workspace:
    """The folder the README's commands run in, and the emulator one of them left running."""

    root: Path
    emulator: subprocess.Popen[str] | None = None
    emulator_port: str | None = None
    emulator_log: Path | None = None
    seconds: dict[str, float] = field(default_factory=dict)

    def stop_emulator(self) -> int | None:
        """SIGTERM to the emulator (as Ctrl-C would): its exit code, or None if it had to be killed."""
        emu, self.emulator = self.emulator, None
        if emu is None:
            return None
        if emu.poll() is None:
            emu.send_signal(signal.SIGTERM)
        try:
            return emu.wait(timeout=30)
        except subprocess.TimeoutExpired:
            emu.kill()
            emu.wait()
            return None


def _workspace(tmp_path_factory: pytest.TempPathFactory, name: str) -> Iterator[Workspace]:
    root = tmp_path_factory.mktemp(name)
    shutil.copytree(ROOT / "examples", root / "examples")
    shutil.copytree(ROOT / "src" / "adaptarm" / "models" / "urdf", root / "src" / "adaptarm" / "models" / "urdf")
    shutil.copyfile(ROOT / "src" / "adaptarm" / "models" / "urdf" / "planar3.urdf", root / "my_arm.urdf")
    ws = Workspace(root)
    yield ws
    ws.stop_emulator()
    took = ", ".join(f"{c.split(' --')[0]} {s:.1f} s" for c, s in ws.seconds.items())
    print(f"\nREADME commands ({name}): {sum(ws.seconds.values()):.1f} s in all; {took}")


@pytest.fixture(scope="module")
def normal_ws(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Workspace]:
    yield from _workspace(tmp_path_factory, "readme")


@pytest.fixture(scope="module")
def slow_ws(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Workspace]:
    yield from _workspace(tmp_path_factory, "readme-slow")


def _start_emulator(command: str, outcome: Outcome, ws: Workspace) -> None:
    ws.emulator_log = ws.root / "emulator.stdout"
    with ws.emulator_log.open("w") as log:
        ws.emulator = subprocess.Popen(["bash", "-c", f"exec {command}"], cwd=ws.root, env=_environment(ws.root, outcome),
                                       stdout=log, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + EMULATOR_WAIT_S
    while time.monotonic() < deadline:
        first = ws.emulator_log.read_text().partition("\n")
        if first[1]:
            break
        if ws.emulator.poll() is not None:
            break
        time.sleep(0.1)
    printed = ws.emulator_log.read_text()
    port = printed.partition("\n")[0].strip()
    if not re.fullmatch(r"/dev/(pts/\d+|ttys\d+)", port):
        code = ws.stop_emulator()
        raise AssertionError(f"`{command}` did not print a pseudo-terminal first (exit {code}): {printed[-2000:]!r}")
    ws.emulator_port = port


def _run_readme_command(command: Command, outcome: Outcome, ws: Workspace) -> None:
    if outcome.before is not None:
        outcome.before(ws.root)
    if outcome.background:
        _start_emulator(command.text, outcome, ws)
        return
    text = command.text
    if outcome.emulator_port:
        assert ws.emulator is not None and ws.emulator_port, "run it after the `hw emulate` command before it"
        assert EXAMPLE_PORT in text, f"the README's command no longer names the example port {EXAMPLE_PORT}"
        text = text.replace(EXAMPLE_PORT, ws.emulator_port)
    try:
        ran = run_command(text, ws.root, _environment(ws.root, outcome), timeout=outcome.timeout)
        ws.seconds[command.text] = ran.seconds
        _judge(outcome, ws.root, ran)
    finally:
        if outcome.emulator_port:
            code = ws.stop_emulator()
            printed = ws.emulator_log.read_text() if ws.emulator_log else ""
            assert code == 130, f"hw emulate exited {code} on SIGTERM, the README gives 130: {printed[-2000:]!r}"


COMMANDS = shell_commands(README.read_text())


def _params(table: dict[str, Outcome], *, skips: bool) -> list[Any]:
    params = []
    for command in COMMANDS:
        ident = f"L{command.line}-" + "-".join(re.findall(r"[\w.:-]+", command.text)[:3])
        if command.text in table:
            marks = [pytest.mark.wallclock] if table[command.text].wallclock else []
            params.append(pytest.param(command, table[command.text], marks=marks, id=ident))
        elif skips and command.text in SKIP:
            params.append(pytest.param(command, None, marks=pytest.mark.skip(reason=SKIP[command.text]), id=ident))
    return params


# --------------------------------------------------------------------------------------------------
# the tests
# --------------------------------------------------------------------------------------------------

def test_every_readme_command_is_run_or_skipped_with_a_reason() -> None:
    texts = [c.text for c in COMMANDS]
    assert len(texts) >= 20, f"the parser found only {len(texts)} commands in README.md"
    tables = {"NORMAL": NORMAL, "SLOW": SLOW, "SKIP": SKIP}
    unlisted = [f"line {c.line}: {c.text}" for c in COMMANDS if not any(c.text in t for t in tables.values())]
    assert not unlisted, "README commands in none of NORMAL, SLOW, SKIP (add each, with its outcome or reason):\n" + \
        "\n".join(unlisted)
    twice = [t for t in texts if sum(t in table for table in tables.values()) > 1]
    assert not twice, f"in more than one table: {twice}"
    stale = [f"{name}: {key}" for name, table in tables.items() for key in table if key not in texts]
    assert not stale, "table entries the README no longer has:\n" + "\n".join(stale)
    assert all(reason.strip() for reason in SKIP.values())


@pytest.mark.parametrize(("command", "outcome"), _params(NORMAL, skips=True))
def test_readme_command(command: Command, outcome: Outcome, normal_ws: Workspace) -> None:
    _run_readme_command(command, outcome, normal_ws)


@pytest.mark.slow
@pytest.mark.parametrize(("command", "outcome"), _params(SLOW, skips=False))
def test_readme_slow_command(command: Command, outcome: Outcome, slow_ws: Workspace) -> None:
    _run_readme_command(command, outcome, slow_ws)


def test_the_parser_reads_prompts_continuations_comments_and_only_shell_fences() -> None:
    markdown = "\n".join([
        "text `adaptarm not-a-block`",
        "```bash",
        "adaptarm run a --set x=1   # a comment",
        "# a comment line",
        "",
        "adaptarm sweep spec.toml \\",
        "    --workers 2",
        "$ adaptarm run 'quoted # not a comment' x#y",
        "```",
        "```python",
        "adaptarm.run()  # python, not shell",
        "```",
        "~~~console",
        "$ adaptarm scenarios",
        "scenarios (output, not a command)",
        "$ adaptarm verify b \\",
        "> --json",
        "~~~",
        "```sh",
        "````",
    ])
    found = [(c.text, c.line, c.block) for c in shell_commands(markdown)]
    assert found == [
        ("adaptarm run a --set x=1", 3, 2),
        ("adaptarm sweep spec.toml --workers 2", 6, 2),
        ("adaptarm run 'quoted # not a comment' x#y", 8, 2),
        ("adaptarm scenarios", 14, 13),
        ("adaptarm verify b --json", 16, 13),
    ], found
    with pytest.raises(ValueError, match="continuation"):
        shell_commands("```sh\nadaptarm run \\\n```\n")
