"""Table-driven bad-input tests for adaptarm (command line and Python API).

Contract checked for every bad input:

* CLI: ``main(argv)`` returns 2 (argparse's SystemExit(2) counts), prints no Python traceback, and stderr
  names the offending setting as the user typed it.  How long a rejection takes is not asserted (it
  follows the machine's load: 13 s was seen at a load of 5-13); a case still running after
  ``HARD_S`` is reported as hanging.
* API: the constructor raises ``adaptarm.errors.ParameterError`` whose ``.parameter`` is the
  argument's name.

Run (from /work/main)::

    MPLBACKEND=Agg .venv/bin/python -m pytest /tmp/badinput/test_bad_input.py -q --no-header -p no:cacheprovider

"""

from __future__ import annotations

import io
import os
import signal
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rich.console import Console

import adaptarm
import adaptarm.cli as cli

# heavy imports up front, so that no case pays for them inside its timing
import adaptarm.hardware  # noqa: F401
import adaptarm.hardware.runner  # noqa: F401
import adaptarm.reports.ch4  # noqa: F401
import adaptarm.reports.ch5  # noqa: F401
import adaptarm.sweeps  # noqa: F401
import adaptarm.verification  # noqa: F401
from adaptarm.actuators.chain import LinearTorqueToPWM, Motor, PWMActuation, RateLimiter, Saturation
from adaptarm.actuators.effectiveness import ConstantEffectiveness, StepFault
from adaptarm.cli import main
from adaptarm.errors import ParameterError
from adaptarm.laws.controllers import BAC, PAC, PD, SAC, ComputedTorque
from adaptarm.models import two_link_imi
from adaptarm.models.qarm import qarm_shoulder_elbow
from adaptarm.scenarios import get_scenario
from adaptarm.simulation.options import SimulationOptions
from adaptarm.simulation.plant import JointLimits, Sensor
from adaptarm.trajectories.trajectories import CallableTrajectory, SmoothSine

HERE = Path(__file__).resolve().parent
REPO = Path(adaptarm.__file__).resolve().parents[2]
EXAMPLES = REPO / "examples"
# a case still running after this is stopped (SIGALRM) and reported as hanging: a hang guard, far beyond
# what any case takes on a busy machine, not a bound on how fast a rejection is
HARD_S = 600.0

# --------------------------------------------------------------------------------------------------
# running one CLI call in-process


class CaseTimeout(Exception):
    pass


@dataclass
class Outcome:
    rc: Any
    out: str
    err: str
    exception: str | None = None

    @property
    def text(self) -> str:
        return self.out + "\n" + self.err


def run_cli(argv: list[str], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> Outcome:
    buf = io.StringIO()
    monkeypatch.setattr(cli, "err_console", Console(file=buf, width=200, soft_wrap=True, color_system=None, emoji=False, highlight=False))

    def alarm(*_: Any) -> None:
        raise CaseTimeout(f"still running after {HARD_S:g} s")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, HARD_S)
    exc_text = None
    try:
        rc: Any = main(argv)
    except SystemExit as exc:  # argparse
        rc = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except CaseTimeout as exc:
        rc = "hang"
        exc_text = str(exc)
    except Exception:  # what the user would see: a traceback and exit 1
        rc = 1
        exc_text = traceback.format_exc()
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    cap = capsys.readouterr()
    err = cap.err + buf.getvalue()
    if exc_text and rc == 1:
        err += "\n" + exc_text
    return Outcome(rc, cap.out, err, exc_text)


def _last_line(text: str) -> str:
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    line = lines[-1] if lines else ""
    return line if len(line) <= 300 else line[:300] + f"... ({len(line)} chars)"


def _error_line(o: Outcome) -> str:
    if o.exception and o.rc == 1:
        return "Traceback: " + _last_line(o.exception)
    if o.exception:
        return o.exception
    for ln in o.err.splitlines():
        if "error" in ln.lower() or "diverged" in ln.lower():
            return ln if len(ln) <= 300 else ln[:300] + f"... ({len(ln)} chars)"
    return "(no error message) last output: " + (_last_line(o.err) or _last_line(o.out))


def check_rejected(o: Outcome, names: tuple[str, ...]) -> list[str]:
    problems = []
    if o.rc != 2:
        problems.append(f"exit {o.rc}")
    if "Traceback" in o.text:
        problems.append("traceback")
    flat = o.err.replace("\n", "")
    for name in names:
        if name not in o.err and name not in flat:
            problems.append(f"stderr does not name {name[:60]!r}")
    return problems


# --------------------------------------------------------------------------------------------------
# CLI case table
#
# A case is (argv, expected names, files).  In argv, "{tmp}" is the case's temporary folder; files
# maps a name to text written into that folder before the call.

SHORT = "t_final=0.5"
CH4 = "thesis-ch4"
Q60 = "qarm-deficiency60"


def _sets(assignments: tuple[str, ...]) -> list[str]:
    out: list[str] = []
    for a in assignments:
        out += ["--set", a]
    return out


def run_case(scenario: str, *assignments: str, ctrl: str | None = None, short: bool = True,
             extra: tuple[str, ...] = ()) -> list[str]:
    """``run SCENARIO [--controller C] --set ...`` with ``t_final=0.5`` added unless the case sets t_final."""
    argv = ["run", scenario] + (["--controller", ctrl] if ctrl else []) + _sets(assignments)
    if short and not any(a.split("=", 1)[0].strip() == "t_final" for a in assignments):
        argv += ["--set", SHORT]
    return argv + list(extra)


def verify_case(*args: str, sets: tuple[str, ...] = (SHORT,), scenario: str = CH4) -> list[str]:
    return ["verify", scenario, *args, *_sets(sets)]


def P(argv: list[str], names: str | tuple[str, ...], case_id: str, files: dict[str, str] | None = None) -> Any:
    names = (names,) if isinstance(names, str) else tuple(names)
    return pytest.param(argv, names, files or {}, id=case_id)


def PF(pair: tuple[list[str], dict[str, str]], names: str | tuple[str, ...], case_id: str) -> Any:
    """A case whose argv and files come from :func:`sweep`, :func:`hw_check` or :func:`hw_run`."""
    return P(pair[0], names, case_id, pair[1])


# -- small valid files that the bad cases modify ---------------------------------------------------

SWEEP_OK = """\
scenario = "thesis-ch4"
controllers = ["pac"]
chunk_size = 5
[settings]
t_final = 0.2
engine = "python"
[[grid]]
key = "kr[0]"
values = [0.55, 0.6]
"""


def sweep(text: str, name: str = "spec.toml", args: tuple[str, ...] = ()) -> tuple[list[str], dict[str, str]]:
    return ["sweep", "{tmp}/" + name, "--out", "{tmp}/sweep-out", "--workers", "1", *args], {name: text}


HW_HEAD = """\
scenario = "qarm-deficiency60"
controller = "pac"
duration = 0.2
soft_start = 0.0
"""
HW_SETTINGS = """\
[settings]
rate_hz = 500.0
"""
HW_TAIL = """\
[supervisor]
joint_lower_deg = [-85.0, -95.0]
joint_upper_deg = [85.0, 75.0]
[sim]
paced = false
"""
HW_OK = HW_HEAD + HW_SETTINGS + HW_TAIL


def hw_check(text: str) -> tuple[list[str], dict[str, str]]:
    return ["hw", "check", "{tmp}/hw.toml"], {"hw.toml": text}


def hw_run(*args: str, text: str = HW_OK) -> tuple[list[str], dict[str, str]]:
    return ["hw", "run", "{tmp}/hw.toml", "--out", "{tmp}/hwlog", *args], {"hw.toml": text}


DEEP = "[" * 5000 + "1" + "]" * 5000
BIG = "1" * 5000
LONG_KEY = "k" * 100_000

CLI_CASES = [
    # ---- booleans for numbers ----------------------------------------------------------------------
    P(run_case(CH4, "t_final=true"), "t_final", "bool-t_final"),
    P(run_case(CH4, "kn=true"), "kn", "bool-kn"),
    P(run_case(CH4, "kr=[true,1]"), "kr", "bool-kr-entry"),
    P(run_case(CH4, "kr=true"), "kr", "bool-kr"),
    P(run_case(CH4, "rate_hz=true", "t_final=5"), "rate_hz", "bool-rate_hz"),
    P(run_case(CH4, "substeps=true"), "substeps", "bool-substeps"),
    P(run_case(CH4, "mu=true"), "mu", "bool-mu"),
    P(run_case(CH4, "gamma_delta=true", ctrl="bac"), "gamma_delta", "bool-gamma_delta"),
    P(run_case(CH4, "delta=true"), "delta", "bool-delta"),
    P(run_case(CH4, "omega=true"), "omega", "bool-omega"),
    P(run_case(CH4, "q0=[true,false]"), "q0", "bool-q0"),
    P(run_case(CH4, "p1=true"), "p1", "bool-p1"),
    P(run_case(CH4, "state_bound=true"), "state_bound", "bool-state_bound"),
    P(run_case(CH4, "phi_hat0=[true,1,1,1,1]"), "phi_hat0", "bool-phi_hat0-entry"),
    P(run_case(CH4, "record_every=true"), "record_every", "bool-record_every"),
    P(run_case(CH4, "zeta=[true,true,true,true]"), "zeta", "bool-zeta"),
    P(run_case(CH4, 'plant_error={"p1":true}'), "plant_error", "bool-plant_error"),
    P(run_case(CH4, "kp=true", ctrl="pd"), "kp", "bool-kp"),
    P(run_case(Q60, "kn=true"), "kn", "bool-qarm-kn"),
    P(run_case(Q60, "pwm_limit=true"), "pwm_limit", "bool-qarm-pwm_limit"),
    P(run_case(Q60, "m_L=true"), "m_L", "bool-qarm-m_L"),
    P(run_case(Q60, "amplitude_deg=[true,1]"), "amplitude_deg", "bool-qarm-amplitude_deg"),
    P(run_case(Q60, "servos=[true,true]"), "servos", "bool-qarm-servos"),
    P(verify_case("--horizon", "true"), "--horizon", "bool-verify-horizon"),
    # ---- strings and null where a number is needed -------------------------------------------------
    P(run_case(CH4, "t_final=abc"), "t_final", "str-t_final"),
    P(run_case(CH4, "kr=fast"), "kr", "str-kr"),
    P(run_case(CH4, "q0=a,b"), "q0", "str-q0-entries"),
    P(run_case(CH4, "rate_hz=1kHz"), "rate_hz", "str-rate_hz"),
    P(run_case(CH4, "delta=abc"), "delta", "str-delta"),
    P(run_case(CH4, "delta_max=abc", ctrl="bac"), "delta_max", "str-delta_max"),
    P(run_case(CH4, "substeps=1.5"), "substeps", "float-for-int-substeps"),
    P(run_case(CH4, "record_every=1.5"), "record_every", "float-for-int-record_every"),
    P(run_case(CH4, "strict=2"), "strict", "number-for-bool-strict"),
    P(run_case(Q60, "servos=two"), "servos", "str-qarm-servos"),
    P(run_case(Q60, "back_emf=0.5"), "back_emf", "number-for-bool-qarm-back_emf"),
    P(verify_case("--seed", "abc"), "--seed", "str-verify-seed"),
    P(verify_case("--seed", "1.5"), "--seed", "float-verify-seed"),
    P(run_case(CH4, "t_final=null"), "t_final", "null-t_final"),
    P(run_case(CH4, "kr=null"), "kr", "null-kr"),
    P(run_case(CH4, "q0=null"), "q0", "null-q0"),
    P(run_case(CH4, "delta=null"), "delta", "null-delta"),
    P(run_case(CH4, "kn=null"), "kn", "null-kn"),
    P(run_case(CH4, "rate_hz=null"), "rate_hz", "null-rate_hz"),
    P(run_case(CH4, "phi_hat0=null"), "phi_hat0", "null-phi_hat0"),
    P(run_case(Q60, "delta=null"), "delta", "null-qarm-delta"),
    P(run_case(CH4, "record_every=null"), "record_every", "null-record_every"),
    P(run_case(Q60, "omega=null"), "omega", "null-qarm-omega"),
    # ---- NaN / inf ---------------------------------------------------------------------------------
    P(run_case(CH4, "kr=NaN"), "kr", "nan-kr"),
    P(run_case(CH4, "kn=NaN"), "kn", "nan-kn"),
    P(run_case(CH4, "t_final=NaN"), "t_final", "nan-t_final"),
    P(run_case(CH4, "t_final=Infinity"), "t_final", "inf-t_final"),
    P(run_case(CH4, "rate_hz=Infinity"), "rate_hz", "inf-rate_hz"),
    P(run_case(CH4, "mu=NaN"), "mu", "nan-mu"),
    P(run_case(CH4, "omega=NaN"), "omega", "nan-omega"),
    P(run_case(CH4, "delta=NaN"), "delta", "nan-delta"),
    P(run_case(CH4, "q0=[NaN,0]"), "q0", "nan-q0"),
    P(run_case(CH4, "dq0=[Infinity,0]"), "dq0", "inf-dq0"),
    P(run_case(CH4, "amplitude=[Infinity,1]"), "amplitude", "inf-amplitude"),
    P(run_case(CH4, "state_bound=NaN"), "state_bound", "nan-state_bound"),
    P(run_case(CH4, "rtol=NaN"), "rtol", "nan-rtol"),
    P(run_case(CH4, "delta_min=NaN", ctrl="bac"), "delta_min", "nan-delta_min"),
    P(run_case(CH4, "gamma_phi=Infinity"), "gamma_phi", "inf-gamma_phi"),
    P(run_case(CH4, "epsilon=NaN"), "epsilon", "nan-epsilon"),
    P(run_case(CH4, "rho=Infinity"), "rho", "inf-rho"),
    P(run_case(CH4, "c=NaN"), "c", "nan-c"),
    P(run_case(CH4, "p1=NaN"), "p1", "nan-p1"),
    P(run_case(CH4, "kr=-Infinity"), "kr", "neginf-kr"),
    P(run_case(CH4, "delta_after=-0.5", "t_fault=NaN"), "t_fault", "nan-t_fault"),
    P(run_case(CH4, 'plant_error={"p1":NaN}'), "plant_error", "nan-plant_error"),
    P(run_case(Q60, "pwm_rate=Infinity"), "pwm_rate", "inf-qarm-pwm_rate"),
    P(run_case(Q60, "friction_width=NaN"), "friction_width", "nan-qarm-friction_width"),
    P(run_case(Q60, "m_L=Infinity"), "m_L", "inf-qarm-m_L"),
    P(run_case(Q60, "kr=NaN"), "kr", "nan-qarm-kr"),
    P(verify_case("--horizon", "nan"), "--horizon", "nan-verify-horizon"),
    P(verify_case("--horizon", "inf"), "--horizon", "inf-verify-horizon"),
    # ---- negative or zero where positive is required -------------------------------------------------
    P(run_case(CH4, "omega=0"), "omega", "zero-omega"),
    P(run_case(CH4, "omega=-1"), "omega", "neg-omega"),
    P(run_case(CH4, "rate_hz=0"), "rate_hz", "zero-rate_hz"),
    P(run_case(CH4, "substeps=0"), "substeps", "zero-substeps"),
    P(run_case(CH4, "gamma_delta=-1"), "gamma_delta", "neg-gamma_delta"),
    P(run_case(CH4, "epsilon=0"), "epsilon", "zero-epsilon"),
    P(run_case(CH4, "mu=0"), "mu", "zero-mu"),
    P(run_case(CH4, "kn=0"), "kn", "zero-kn"),
    P(run_case(CH4, "kn=-1"), "kn", "neg-kn"),
    P(run_case(CH4, "kr=[0.55,0]"), "kr", "zero-kr-entry"),
    P(run_case(CH4, "gamma_phi=0"), "gamma_phi", "zero-gamma_phi"),
    P(run_case(CH4, "c=0"), "c", "zero-c"),
    P(run_case(CH4, "t_final=0"), "t_final", "zero-t_final"),
    P(run_case(CH4, "t_final=-1"), "t_final", "neg-t_final"),
    P(run_case(CH4, "rho=-1"), "rho", "neg-rho"),
    P(run_case(CH4, "state_bound=0"), "state_bound", "zero-state_bound"),
    P(run_case(CH4, "record_dt=0", "mode=continuous"), "record_dt", "zero-record_dt"),
    P(run_case(CH4, "rtol=0"), "rtol", "zero-rtol"),
    P(run_case(CH4, "record_every=0"), "record_every", "zero-record_every"),
    P(run_case(CH4, "gamma_phi_sac=0", ctrl="sac"), "gamma_phi_sac", "zero-gamma_phi_sac"),
    P(run_case(CH4, "zeta=[1,1,1,0]"), "zeta", "zero-zeta-entry"),
    P(run_case(CH4, "kp=0", ctrl="pd"), "kp", "zero-kp"),
    P(run_case(CH4, "kd=-1", ctrl="ct"), "kd", "neg-kd"),
    P(run_case(CH4, "delta_after=-0.5", "t_fault=-1"), "t_fault", "neg-t_fault"),
    P(run_case(CH4, "delta=-1"), "delta", "dead-delta"),
    P(run_case(CH4, "delta=-2"), "delta", "below-dead-delta"),
    P(run_case(CH4, "p2=0"), "p2", "zero-p2"),
    P(run_case(CH4, "fd1=-1"), "fd1", "neg-fd1"),
    P(run_case(Q60, "pwm_limit=0"), "pwm_limit", "zero-qarm-pwm_limit"),
    P(run_case(Q60, "pwm_rate=0"), "pwm_rate", "zero-qarm-pwm_rate"),
    P(run_case(Q60, "servos=[0,1]"), "servos", "zero-qarm-servos"),
    P(run_case(Q60, "m_L=-1"), "m_L", "neg-qarm-m_L"),
    P(run_case(Q60, "friction_width=-1"), "friction_width", "neg-qarm-friction_width"),
    P(run_case(Q60, "omega=0"), "omega", "zero-qarm-omega"),
    P(run_case(Q60, "rate_hz=0"), "rate_hz", "zero-qarm-rate_hz"),
    P(run_case(Q60, "epsilon=0"), "epsilon", "zero-qarm-epsilon"),
    P(verify_case("--seed", "-1"), "--seed", "neg-verify-seed"),
    P(verify_case("--horizon", "-1"), "--horizon", "neg-verify-horizon"),
    P(verify_case("--horizon", "0"), "--horizon", "zero-verify-horizon"),
    # ---- out of range -------------------------------------------------------------------------------
    P(run_case(CH4, "t_final=1e9"), "t_final", "range-t_final-1e9"),
    P(run_case(CH4, "rate_hz=1e9"), "rate_hz", "range-rate_hz-1e9"),
    P(run_case(CH4, "substeps=100000"), "substeps", "range-substeps-1e5"),
    P(run_case(CH4, "rate_hz=0.01", "t_final=1"), "rate_hz", "range-period-longer-than-t_final"),
    P(run_case(CH4, "tfinal=1"), ("tfinal", "did you mean t_final or t_fault?"), "unknown-key-did-you-mean"),
    P(verify_case("--horizon", "1", sets=("rate_hz=0.5", "t_final=4")), ("horizon", "two controller periods"),
      "verify-horizon-shorter-than-two-periods"),
    P(run_case(CH4, "t_final=1e6"), "t_final", "range-too-many-samples"),
    P(run_case(CH4, "rtol=2"), "rtol", "range-rtol"),
    P(run_case(CH4, "delta_min=-1", ctrl="bac"), "delta_min", "range-delta_min-eq-minus1"),
    P(run_case(CH4, "delta_min=-5", ctrl="pac"), "delta_min", "range-delta_min-below-minus1"),
    P(run_case(CH4, "epsilon=0.5"), "epsilon", "range-epsilon-wider-than-bounds"),
    P(run_case(Q60, "pwm_limit=2"), "pwm_limit", "range-qarm-pwm_limit"),
    P(run_case(Q60, "t_final=1e9"), "t_final", "range-qarm-t_final"),
    P(run_case(Q60, "substeps=100000"), "substeps", "range-qarm-substeps"),
    P(run_case(CH4, "kr=" + BIG), "kr", "huge-5000-digit-kr"),
    P(run_case(CH4, "t_final=" + BIG), "t_final", "huge-5000-digit-t_final"),
    P(run_case(CH4, "kr=" + DEEP), "kr", "deep-5000-nested-kr"),
    P(run_case(CH4, "q0=" + DEEP), "q0", "deep-5000-nested-q0"),
    # ---- wrong vector lengths on the 2-joint scenarios ----------------------------------------------
    P(run_case(CH4, "delta=[-0.75,-0.75,-0.75]"), "delta", "len-delta-3"),
    P(run_case(CH4, "kr=[1,2,3]"), "kr", "len-kr-3"),
    P(run_case(CH4, "q0=[0.1]"), "q0", "len-q0-1"),
    P(run_case(CH4, "q0=[0.1,0.2,0.3]"), "q0", "len-q0-3"),
    P(run_case(CH4, "dq0=[0,0,0]"), "dq0", "len-dq0-3"),
    P(run_case(CH4, "amplitude=[1,2,3]"), "amplitude", "len-amplitude-3"),
    P(run_case(CH4, "amplitude=[1]"), "amplitude", "len-amplitude-1"),
    P(run_case(CH4, "omega=[1,2,3]"), "omega", "len-omega-3"),
    P(run_case(CH4, "c=[0.3,0.3,0.3]"), "c", "len-c-3"),
    P(run_case(CH4, "mu=[1,2,3]"), "mu", "len-mu-3"),
    P(run_case(CH4, "gamma_phi=[1,2]"), "gamma_phi", "len-gamma_phi-2-of-5"),
    P(run_case(CH4, "gamma_delta=[1,2,3]", ctrl="bac"), "gamma_delta", "len-gamma_delta-3"),
    P(run_case(CH4, "delta_min=[-0.77,-0.77,-0.77]", ctrl="bac"), "delta_min", "len-delta_min-3"),
    P(run_case(CH4, "delta_max=[-0.5]"), "delta_max", "len-delta_max-1"),
    P(run_case(CH4, "delta_hat0=[-0.6,-0.6,-0.6]"), "delta_hat0", "len-delta_hat0-3"),
    P(run_case(CH4, "phi_hat0=[1,2]"), "phi_hat0", "len-phi_hat0-2-of-5"),
    P(run_case(CH4, "kp=[1,2,3]", ctrl="pd"), "kp", "len-kp-3"),
    P(run_case(CH4, "kd=[1,2,3]", ctrl="ct"), "kd", "len-kd-3"),
    P(run_case(CH4, "zeta=[1,2]"), "zeta", "len-zeta-2-of-4"),
    P(run_case(CH4, "delta_after=[-0.5,-0.5,-0.5]", "t_fault=0.2"), "delta_after", "len-delta_after-3"),
    P(run_case(CH4, "kr=[[1,2],[3,4]]"), "kr", "nested-kr"),
    P(run_case(CH4, "q0=[[0.5],[0.5]]"), "q0", "nested-q0"),
    P(run_case(Q60, "kr=[1,2,3]"), "kr", "len-qarm-kr-3"),
    P(run_case(Q60, "servos=[1,1,1]"), "servos", "len-qarm-servos-3"),
    P(run_case(Q60, "pwm_scale=[1,1,1]"), "pwm_scale", "len-qarm-pwm_scale-3"),
    P(run_case(Q60, "amplitude_deg=[1,2,3]"), "amplitude_deg", "len-qarm-amplitude_deg-3"),
    P(run_case(Q60, "q0_deg=[0]"), "q0_deg", "len-qarm-q0_deg-1"),
    P(run_case(Q60, "gamma_phi_pac=[1,2]"), "gamma_phi_pac", "len-qarm-gamma_phi_pac"),
    P(run_case(Q60, "delta=[-0.6,-0.6,-0.6]"), "delta", "len-qarm-delta-3"),
    P(run_case(CH4, "gamma_phi_pac=[1,2,3]"), "gamma_phi_pac", "len-gamma_phi_pac-3-of-5"),
    # ---- cross-field rules -------------------------------------------------------------------------
    P(run_case(CH4, "mode=continuous", "record_dt=5"), "record_dt", "cross-record_dt-gt-t_final"),
    P(run_case(CH4, "delta_min=-0.5", "delta_max=-0.77", ctrl="bac"), "delta_min", "cross-delta_min-gt-delta_max"),
    P(run_case(CH4, "delta_min=-0.6", "delta_max=-0.6"), "delta_min", "cross-delta_min-eq-delta_max"),
    P(run_case(CH4, "delta_hat0=0"), "delta_hat0", "cross-delta_hat0-outside"),
    P(run_case(CH4, "delta_hat0=-0.77", ctrl="bac"), "delta_hat0", "cross-delta_hat0-on-bound-bac"),
    P(run_case(CH4, "state_bound=0.1"), "state_bound", "cross-state_bound-below-q0"),
    P(run_case(CH4, "delta_after=-0.5"), "t_fault", "cross-delta_after-without-t_fault"),
    P(run_case(CH4, "t_fault=0.2"), "delta_after", "cross-t_fault-without-delta_after"),
    P(run_case(CH4, "delta_after=-0.5", "t_fault=100"), "t_fault", "cross-t_fault-after-t_final"),
    P(run_case(CH4, 'plant_error={"p9":0.1}'), "plant_error", "cross-plant_error-unknown-param"),
    P(run_case(CH4, 'plant_error={"p1":-1}'), "plant_error", "cross-plant_error-minus1"),
    P(run_case(CH4, "kr=0.1", "strict=true"), "kr", "cross-gain-condition-strict"),
    P(run_case(Q60, "delta_hat0=0"), "delta_hat0", "cross-qarm-delta_hat0-outside"),
    P(run_case(Q60, "delta_min=-0.3"), "delta_min", "cross-qarm-delta_min-gt-delta_max"),
    P(run_case(Q60, "t_fault=0.2"), "delta_after", "cross-qarm-t_fault-without-delta_after"),
    P(run_case(Q60, "delta_after=-1", "t_fault=0.2"), "delta_after", "cross-qarm-dead-delta_after"),
    P(run_case(Q60, "mode=continuous", "record_dt=5"), "record_dt", "cross-qarm-record_dt-gt-t_final"),
    # ---- settings of controllers not in use --------------------------------------------------------
    P(run_case(CH4, "gamma_delta=-1", ctrl="sac"), "gamma_delta", "unused-sac-gamma_delta"),
    P(run_case(CH4, "epsilon=0", ctrl="sac"), "epsilon", "unused-sac-epsilon"),
    P(run_case(CH4, "epsilon=-1", ctrl="bac"), "epsilon", "unused-bac-epsilon"),
    P(run_case(CH4, "epsilon=0.5", ctrl="sac"), "epsilon", "unused-sac-epsilon-wider-than-bounds"),
    P(run_case(Q60, "epsilon=1e300", ctrl="bac"), "epsilon", "unused-qarm-bac-epsilon-huge"),
    P(run_case(CH4, "kr=-1", ctrl="pd"), "kr", "unused-pd-kr"),
    P(run_case(CH4, "kp=-1", ctrl="pac"), "kp", "unused-pac-kp"),
    P(run_case(CH4, "kd=[1,2,3]"), "kd", "unused-pac-kd-len"),
    P(run_case(CH4, "delta_min=-0.5", "delta_max=-0.77", ctrl="sac"), "delta_min", "unused-sac-bounds"),
    P(run_case(CH4, "mu=0", ctrl="pd"), "mu", "unused-pd-mu"),
    P(run_case(CH4, "gamma_phi=[1,2]", ctrl="ct"), "gamma_phi", "unused-ct-gamma_phi"),
    P(run_case(CH4, "phi_hat0=[1,2]", ctrl="pd"), "phi_hat0", "unused-pd-phi_hat0"),
    P(run_case(Q60, "gamma_phi_sac=-1", ctrl="pac"), "gamma_phi_sac", "unused-qarm-gamma_phi_sac"),
    P(run_case(Q60, "gamma_phi_bac=[1,2]", ctrl="pac"), "gamma_phi_bac", "unused-qarm-gamma_phi_bac-len"),
    P(run_case(Q60, "kd=0", ctrl="sac"), "kd", "unused-qarm-kd"),
    P(run_case(Q60, "gamma_delta=-1", ctrl="sac"), "gamma_delta", "unused-qarm-sac-gamma_delta"),
    P(run_case(Q60, "servos=[0,1]", "fidelity=ideal"), "servos", "unused-qarm-ideal-servos"),
    P(run_case(Q60, "pwm_scale=[1,1,1]", "fidelity=friction"), "pwm_scale", "unused-qarm-friction-pwm_scale"),
    # ---- keys: unknown, duplicated, malformed, huge, markup -----------------------------------------
    P(run_case(CH4, "nope=1"), "nope", "key-unknown"),
    P(run_case(CH4, "KR=1"), "KR", "key-wrong-case"),
    P(run_case(Q60, "case=deficiency20"), "case", "key-fixed-qarm-case"),
    P(run_case(CH4, "kr=1", "kr=2"), "kr", "key-duplicated-kr"),
    P(run_case(CH4, "t_final=0.5", "t_final=0.4"), "t_final", "key-duplicated-t_final"),
    P(run_case(CH4, "kr"), "--set", "key-missing-equals"),
    P(run_case(CH4, "=1"), "--set", "key-empty"),
    P(run_case(CH4, LONG_KEY + "=1"), LONG_KEY[:50], "key-100k-chars"),
    P(run_case(CH4, "mode=[/red]"), ("mode", "[/red]"), "markup-mode-closing-tag"),
    P(run_case(CH4, "kr=[bold]x"), ("kr", "[bold]x"), "markup-kr-bold"),
    P(run_case(CH4, "[red]x[/red]=1"), "[red]x[/red]", "markup-in-key"),
    P(run_case(CH4, "mode=:thumbs_up:"), ("mode", ":thumbs_up:"), "markup-emoji-code-in-value"),
    P(["run", ":red_circle:"], ("scenario", ":red_circle:"), "markup-emoji-code-in-scenario"),
    P(run_case(CH4, ":smile:=1"), ":smile:", "markup-emoji-code-in-key"),
    P(run_case(CH4, "kr=[1,2"), "kr", "malformed-list"),
    P(run_case(CH4, 'plant_error={"p1":0.1'), "plant_error", "malformed-dict"),
    P(run_case(CH4, "method=Euler"), "method", "literal-method"),
    P(run_case(CH4, "mode=hybrid"), "mode", "literal-mode"),
    P(run_case(CH4, "update_sign=printed"), "update_sign", "literal-update_sign"),
    P(run_case(CH4, "engine=1"), "engine", "literal-engine"),
    P(run_case(Q60, "fidelity=perfect"), "fidelity", "literal-qarm-fidelity"),
    P(run_case(Q60, "velocity=fast"), "velocity", "literal-qarm-velocity"),
    # ---- unknown scenario / controller / campaign / fidelity ----------------------------------------
    P(["run", "nope", "--set", SHORT], "scenario", "name-unknown-scenario"),
    P(["run", "[red]oops[/red]"], ("scenario", "[red]oops[/red]"), "name-markup-scenario"),
    P(run_case(CH4, ctrl="xyz"), "--controller", "name-unknown-controller"),
    P(run_case(CH4, ctrl="PAC"), "--controller", "name-uppercase-controller"),
    P(["verify", "nope"], "scenario", "name-verify-unknown-scenario"),
    P(verify_case("--controller", "xyz"), "--controller", "name-verify-unknown-controller"),
    P(["campaign", "nope", "--out", "{tmp}/o"], "campaign", "name-unknown-campaign"),
    P(["campaign", "thesis-ch5", "--fidelity", "nope", "--out", "{tmp}/o", "--skip-sensitivity"], "--fidelity",
      "name-campaign-bad-fidelity"),
    P(["campaign", "thesis-ch5", "--set", "fidelity=nope", "--out", "{tmp}/o", "--skip-sensitivity",
       "--set", "t_final=0.2"], "fidelity", "name-campaign-bad-fidelity-via-set"),
    P(["campaign", "thesis-ch5", "--set", "nope=1", "--out", "{tmp}/o", "--skip-sensitivity"], "nope",
      "name-campaign-unknown-key"),
    P(["campaign", "thesis-ch5", "--set", "kr=[1,2,3]", "--out", "{tmp}/o", "--skip-sensitivity"], "kr",
      "name-campaign-bad-kr"),
    P(["reproduce", "--set", "nope=1", "--out", "{tmp}/o", "--skip-sensitivity"], "nope", "name-reproduce-unknown-key"),
    P(["reproduce", "--set", "t_final=-1", "--out", "{tmp}/o", "--skip-sensitivity"], "t_final",
      "name-reproduce-neg-t_final"),
    P(["reproduce", "--set", "kr", "--out", "{tmp}/o"], "--set", "name-reproduce-missing-equals"),
    # ---- --out that cannot be written ---------------------------------------------------------------
    P(run_case(CH4, extra=("--out", "/proc/x")), "--out", "out-run-proc"),
    P(run_case(CH4, extra=("--out", "{tmp}/afile/sub")), "--out", "out-run-under-file", {"afile": "x"}),
    P(run_case(CH4, extra=("--out", "/dev/null")), "--out", "out-run-dev-null"),
    P(["reproduce", "--out", "/proc/x", "--skip-sensitivity", "--set", "t_final=0.2"], "--out", "out-reproduce-proc"),
    P(["reproduce", "--out", "{tmp}/afile/sub", "--skip-sensitivity", "--set", "t_final=0.2"], "--out",
      "out-reproduce-under-file", {"afile": "x"}),
    P(["campaign", "thesis-ch5", "--out", "/proc/x", "--skip-sensitivity", "--set", "t_final=0.2"], "--out",
      "out-campaign-proc"),
    P(["campaign", "thesis-ch5", "--out", "{tmp}/afile/sub", "--skip-sensitivity", "--set", "t_final=0.2"], "--out",
      "out-campaign-under-file", {"afile": "x"}),
    P(["sweep", "{tmp}/spec.toml", "--out", "/proc/x", "--workers", "1"], "--out", "out-sweep-proc",
      {"spec.toml": SWEEP_OK}),
    P(["sweep", "{tmp}/spec.toml", "--out", "{tmp}/afile/sub", "--workers", "1"], "--out", "out-sweep-under-file",
      {"spec.toml": SWEEP_OK, "afile": "x"}),
    P(hw_run()[0][:4] + ["/proc/x"] + hw_run()[0][5:], "--out", "out-hw-run-proc", hw_run()[1]),
    # ---- sweep specifications -----------------------------------------------------------------------
    P(["sweep", "{tmp}/missing.toml", "--out", "{tmp}/so"], "missing.toml", "sweep-missing-file"),
    PF(sweep("scenario = \n"), "spec.toml", "sweep-invalid-toml"),
    PF(sweep("colour = 1\n" + SWEEP_OK), "colour", "sweep-unknown-top-key"),
    PF(sweep(SWEEP_OK.replace('values = [0.55, 0.6]', 'values = [0.55, 0.6]\nstep = 1')), "step",
      "sweep-unknown-grid-key"),
    PF(sweep(SWEEP_OK.replace('key = "kr[0]"', 'key = "nope"')), "nope", "sweep-grid-unknown-setting"),
    PF(sweep(SWEEP_OK.replace("values = [0.55, 0.6]", "values = []")), "values", "sweep-grid-empty-values"),
    PF(sweep(SWEEP_OK.replace("values = [0.55, 0.6]", "values = [1.0]\nlinspace = [0, 1, 3]")), "linspace",
      "sweep-grid-values-and-linspace"),
    PF(sweep(SWEEP_OK.replace("values = [0.55, 0.6]", "linspace = [0.5, 0.6, 0]")), "linspace",
      "sweep-grid-linspace-count-0"),
    PF(sweep(SWEEP_OK.replace("values = [0.55, 0.6]", "linspace = [nan, 0.6, 3]")), "linspace",
      "sweep-grid-linspace-nan"),
    PF(sweep(SWEEP_OK.replace("values = [0.55, 0.6]", "values = [true, false]")), "kr[0]", "sweep-grid-bool-values"),
    PF(sweep(SWEEP_OK.replace('key = "kr[0]"', 'key = "t_final"').replace("t_final = 0.2\n", "")
             .replace("values = [0.55, 0.6]", 'values = ["abc"]')), "t_final", "sweep-grid-string-t_final"),
    PF(sweep(SWEEP_OK.replace('key = "kr[0]"', 'key = "t_final"').replace("t_final = 0.2\n", "")
             .replace("values = [0.55, 0.6]", "values = [true]")), "t_final", "sweep-grid-bool-t_final"),
    PF(sweep(SWEEP_OK.replace('key = "kr[0]"', 'key = "kr[5]"')), "kr[5]", "sweep-grid-joint-index"),
    PF(sweep(SWEEP_OK.replace('key = "kr[0]"', 'key = "kn"').replace("values = [0.55, 0.6]", "values = [-1.0]")),
      "kn", "sweep-grid-negative-kn"),
    PF(sweep(SWEEP_OK.replace('key = "kr[0]"', 'key = "kn"').replace("values = [0.55, 0.6]", "values = [nan]")),
      "kn", "sweep-grid-nan-kn"),
    PF(sweep(SWEEP_OK.replace('key = "kr[0]"', 'key = "gamma_delta"').replace("values = [0.55, 0.6]",
                                                                             "values = [-1.0]")
             .replace('controllers = ["pac"]', 'controllers = ["sac"]')), "gamma_delta", "sweep-grid-unused-gamma_delta"),
    PF(sweep(SWEEP_OK.replace('["pac"]', '["nope"]')), "controllers", "sweep-unknown-controller"),
    PF(sweep(SWEEP_OK.replace('["pac"]', "[]")), "controllers", "sweep-no-controllers"),
    PF(sweep(SWEEP_OK.replace('["pac"]', '["pac", "pac"]')), "controllers", "sweep-duplicate-controllers"),
    PF(sweep(SWEEP_OK.replace('"thesis-ch4"', '"nope"')), "scenario", "sweep-unknown-scenario"),
    PF(sweep("seed = -1\n" + SWEEP_OK), "seed", "sweep-negative-seed"),
    PF(sweep(SWEEP_OK.replace("chunk_size = 5", "chunk_size = 0")), "chunk_size", "sweep-zero-chunk_size"),
    PF(sweep("draws = 0\n" + SWEEP_OK), "draws", "sweep-zero-draws"),
    PF(sweep("seed = true\n" + SWEEP_OK), "seed", "sweep-bool-seed"),
    PF(sweep(SWEEP_OK.replace("chunk_size = 5", "chunk_size = true")), "chunk_size", "sweep-bool-chunk_size"),
    PF(sweep(SWEEP_OK + '[[random]]\nkey = "rate_hz"\ndist = "loguniform"\nlow = 0.0\nhigh = 10.0\n'), "low",
      "sweep-random-loguniform-low-0"),
    PF(sweep(SWEEP_OK + '[[random]]\nkey = "rate_hz"\ndist = "uniform"\nlow = 10.0\nhigh = 1.0\n'), "low",
      "sweep-random-low-gt-high"),
    PF(sweep(SWEEP_OK + '[[random]]\nkey = "rate_hz"\ndist = "normal"\nmean = 500.0\nstd = -1.0\n'), "std",
      "sweep-random-negative-std"),
    PF(sweep(SWEEP_OK + '[[random]]\nkey = "rate_hz"\ndist = "gamma"\nlow = 1.0\nhigh = 2.0\n'), "dist",
      "sweep-random-unknown-dist"),
    PF(sweep(SWEEP_OK + "[model_error]\nrelative = 2.0\n"), "relative", "sweep-model_error-relative-2"),
    PF(sweep(SWEEP_OK + '[model_error]\nrelative = 0.1\nparameters = ["nope"]\n'), "nope",
      "sweep-model_error-unknown-param"),
    PF(sweep(SWEEP_OK.replace('engine = "python"', 'engine = "python"\nkr = [1.0, 2.0, 3.0]')), "kr",
      "sweep-settings-kr-len"),
    PF(sweep(SWEEP_OK.replace('engine = "python"', 'engine = "python"\nnope = 1')), "nope",
      "sweep-settings-unknown-key"),
    PF(sweep("requirement = { nope = 1.0 }\n" + SWEEP_OK), "nope", "sweep-requirement-unknown-metric"),
    PF(sweep('metric = "nope"\n' + SWEEP_OK), "metric", "sweep-unknown-metric"),
    PF(sweep("trace_decimation = 0\n" + SWEEP_OK), "trace_decimation", "sweep-zero-trace_decimation"),
    PF(sweep(SWEEP_OK + "[[grid]]\nkey = \"kr[1]\"\nlinspace = [0.5, 0.6, 5000000]\n"
             "[[grid]]\nkey = \"kn\"\nlinspace = [0.5, 0.6, 5000000]\n"), "grid", "sweep-too-many-runs"),
    PF(sweep(SWEEP_OK, args=("--workers", "0")), "--workers", "sweep-workers-0"),
    PF(sweep(SWEEP_OK, args=("--workers", "-3")), "--workers", "sweep-workers-negative"),
    PF(sweep(SWEEP_OK, args=("--workers", "two")), "--workers", "sweep-workers-string"),
    P(["sweep", "{tmp}", "--out", "{tmp}/so"], "{tmp}", "sweep-spec-is-a-directory"),
    # ---- hw configurations and options --------------------------------------------------------------
    P(["hw", "check", "{tmp}/missing.toml"], "missing.toml", "hw-check-missing-file"),
    PF(hw_check("scenario = \n"), "hw.toml", "hw-check-invalid-toml"),
    PF(hw_check("colour = 1\n" + HW_OK), "colour", "hw-check-unknown-top-key"),
    PF(hw_check(HW_OK.replace("[sim]", "pwm_limit = 0.3\n[sim]")), "pwm_limit", "hw-check-unknown-supervisor-key"),
    PF(hw_check(HW_OK.replace("[sim]", "max_missed_fraction = 1.5\n[sim]")), "supervisor.max_missed_fraction",
       "hw-check-missed-fraction-above-1"),
    PF(hw_check(HW_OK.replace("[sim]", "max_missed_fraction = -0.01\n[sim]")), "supervisor.max_missed_fraction",
       "hw-check-missed-fraction-negative"),
    PF(hw_check(HW_OK.replace("[sim]", 'max_missed_fraction = "1 %"\n[sim]')), "supervisor.max_missed_fraction",
       "hw-check-missed-fraction-string"),
    PF(hw_check(HW_OK.replace("[sim]", "max_missed_fraction = nan\n[sim]")), "supervisor.max_missed_fraction",
       "hw-check-missed-fraction-nan"),
    PF(hw_check(HW_OK.replace("duration = 0.2", "duration = -1.0")), "duration", "hw-check-negative-duration"),
    PF(hw_check(HW_OK.replace("duration = 0.2", "duration = true")), "duration", "hw-check-bool-duration"),
    PF(hw_check(HW_OK.replace("duration = 0.2", "duration = nan")), "duration", "hw-check-nan-duration"),
    PF(hw_check(HW_OK.replace("duration = 0.2", "duration = inf")), "duration", "hw-check-inf-duration"),
    PF(hw_check(HW_OK.replace("soft_start = 0.0", "soft_start = -1.0")), "soft_start", "hw-check-negative-soft_start"),
    PF(hw_check(HW_OK.replace('"qarm-deficiency60"', '"nope"')), "scenario", "hw-check-unknown-scenario"),
    PF(hw_check(HW_OK.replace('controller = "pac"', 'controller = "xyz"')), "controller", "hw-check-unknown-controller"),
    PF(hw_check(HW_OK.replace("rate_hz = 500.0", "rate_hz = 500.0\nkr = [1.0, 2.0, 3.0]")), "kr",
      "hw-check-settings-kr-len"),
    PF(hw_check(HW_OK.replace("rate_hz = 500.0", "rate_hz = 500.0\nkn = true")), "kn", "hw-check-settings-bool-kn"),
    PF(hw_check(HW_OK.replace("rate_hz = 500.0", 'rate_hz = 500.0\nfidelity = "ideal"')), "fidelity",
      "hw-check-settings-ideal-fidelity"),
    PF(hw_check(HW_OK.replace("rate_hz = 500.0", "rate_hz = 500.0\nnope = 1")), "nope", "hw-check-settings-unknown"),
    PF(hw_check(HW_OK.replace("rate_hz = 500.0", "rate_hz = 1e9")), "rate_hz", "hw-check-settings-rate_hz-1e9"),
    PF(hw_check(HW_OK.replace("[sim]", "pwm_cap = 2.0\n[sim]")), "pwm_cap", "hw-check-pwm_cap-2"),
    PF(hw_check(HW_OK.replace("[sim]", "speed_limit = nan\n[sim]")), "speed_limit", "hw-check-nan-speed_limit"),
    PF(hw_check(HW_OK.replace("[sim]", "temperature_limit = inf\n[sim]")), "temperature_limit",
      "hw-check-inf-temperature_limit"),
    PF(hw_check(HW_OK.replace("[sim]", "frozen_cycles = 1\n[sim]")), "frozen_cycles", "hw-check-frozen_cycles-1"),
    PF(hw_check(HW_OK.replace("joint_upper_deg = [85.0, 75.0]", "joint_upper_deg = [-90.0, 75.0]")),
      "joint_upper_deg", "hw-check-upper-below-lower"),
    PF(hw_check(HW_OK.replace("joint_lower_deg = [-85.0, -95.0]", "joint_lower_deg = [-85.0, -95.0, -90.0]")
                .replace("joint_upper_deg = [85.0, 75.0]", "joint_upper_deg = [85.0, 75.0, 90.0]")),
      "joint_lower_deg", "hw-check-3-joint-limits"),
    PF(hw_check(HW_OK + "[dynamixel]\nbaudrate = 123\n"), "baudrate", "hw-check-bad-baudrate"),
    PF(hw_check(HW_OK + "[dynamixel]\nids = [[1], [1]]\n"), "ids", "hw-check-duplicate-ids"),
    PF(hw_check(HW_OK + "[dynamixel]\ndirections = [2.0, 1.0]\n"), "directions", "hw-check-bad-directions"),
    PF(hw_check(HW_OK + "[dynamixel]\ngear = [0.0, 1.0]\n"), "gear", "hw-check-zero-gear"),
    PF(hw_check(HW_OK.replace("paced = false", 'paced = "maybe"')), "paced", "hw-check-bad-paced"),
    PF(hw_check(HW_OK.replace("soft_start = 0.0", 'soft_start = 0.0\nengine = "compiled"')), "engine",
      "hw-check-bad-engine"),
    PF(hw_check(HW_OK.replace("soft_start = 0.0", "soft_start = 0.0\nlog_chunk = 0")), "log_chunk",
      "hw-check-zero-log_chunk"),
    PF(hw_run("--duration", "-1"), "--duration", "hw-run-negative-duration"),
    PF(hw_run("--duration", "0"), "--duration", "hw-run-zero-duration"),
    PF(hw_run("--duration", "nan"), "--duration", "hw-run-nan-duration"),
    PF(hw_run("--duration", "inf"), "--duration", "hw-run-inf-duration"),
    PF(hw_run("--duration", "abc"), "--duration", "hw-run-string-duration"),
    PF(hw_run("--backend", "nope"), "--backend", "hw-run-unknown-backend"),
    P(["hw", "emulate", "{tmp}/hw.toml", "--fault", "nope:1:0", "--duration", "0.1"], "--fault",
      "hw-emulate-unknown-fault", {"hw.toml": HW_OK}),
    P(["hw", "emulate", "{tmp}/hw.toml", "--fault", "no_reply", "--duration", "0.1"], ("--fault", "KIND:ID:T"),
      "hw-emulate-malformed-fault", {"hw.toml": HW_OK}),
    P(["hw", "emulate", "{tmp}/hw.toml", "--fault", "no_reply:1:nan", "--duration", "0.1"], "--fault",
      "hw-emulate-nan-fault-time", {"hw.toml": HW_OK}),
    P(["hw", "emulate", "{tmp}/hw.toml", "--duration", "-1"], "--duration", "hw-emulate-negative-duration",
      {"hw.toml": HW_OK}),
    P(["hw", "emulate", "{tmp}/hw.toml", "--duration", "nan"], "--duration", "hw-emulate-nan-duration",
      {"hw.toml": HW_OK}),
    # ---- sweep-report (on a real, tiny sweep folder made once: {sweep}) -----------------------------
    P(["sweep-report", "{tmp}/nothing-here"], "nothing-here", "sweep-report-missing-folder"),
    P(["sweep-report", "{sweep}", "--metric", "nope"], "--metric", "sweep-report-unknown-metric"),
    P(["sweep-report", "{sweep}", "--x", "nope"], "--x", "sweep-report-unknown-x"),
    P(["sweep-report", "{sweep}", "--require", "max_error_deg=abc"], "--require", "sweep-report-require-string"),
    P(["sweep-report", "{sweep}", "--require", "max_error_deg"], "--require", "sweep-report-require-no-equals"),
    P(["sweep-report", "{sweep}", "--require", "max_error_deg=NaN"], "--require", "sweep-report-require-nan"),
    P(["sweep-report", "{sweep}", "--require", "max_error_deg=true"], "--require", "sweep-report-require-bool"),
    P(["sweep-report", "{sweep}", "--require", "nope=1"], ("--require", "nope"), "sweep-report-require-unknown-metric"),
]


@pytest.fixture(scope="module")
def sweep_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny finished sweep (2 runs of 0.2 s) for the sweep-report cases."""
    root = tmp_path_factory.mktemp("sweep")
    spec = root / "tiny.toml"
    spec.write_text(SWEEP_OK)
    out = root / "out"
    cwd = os.getcwd()
    os.chdir(root)
    try:
        rc = main(["sweep", str(spec), "--out", str(out), "--workers", "1"])
    finally:
        os.chdir(cwd)
    assert rc == 0, "could not make the sweep folder for the sweep-report cases"
    return out


@pytest.mark.parametrize(("argv", "names", "files"), CLI_CASES)
def test_cli_bad_input(argv: list[str], names: tuple[str, ...], files: dict[str, str], tmp_path: Path,
                       monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
                       request: pytest.FixtureRequest) -> None:
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    sub = {"{tmp}": str(tmp_path)}
    if any("{sweep}" in a for a in argv):
        sub["{sweep}"] = str(request.getfixturevalue("sweep_folder"))

    def fill(s: str) -> str:
        for k, v in sub.items():
            s = s.replace(k, v)
        return s

    argv = [fill(a) for a in argv]
    names = tuple(fill(n) for n in names)
    monkeypatch.chdir(tmp_path)  # default output folders (out/...) land in the case's temporary folder
    o = run_cli(argv, monkeypatch, capsys)
    problems = check_rejected(o, names)
    assert not problems, "; ".join(problems) + f"\n--- stderr (tail) ---\n{o.err[-1500:]}"


# --------------------------------------------------------------------------------------------------
# Python API case table: (callable, expected .parameter)

ARM = two_link_imi()
G = dict(kr=[0.55, 0.6], mu=1.5, kn=0.5, gamma_phi=0.55, rho=0.35)
E = dict(G, gamma_delta=25.0, delta_min=-0.77, delta_max=-0.5)
NAN, INF = float("nan"), float("inf")
LIN = LinearTorqueToPWM(servos=[1.0, 1.0])
EFF2 = ConstantEffectiveness([0.0, 0.0])


def _with(base: dict[str, Any], **kw: Any) -> dict[str, Any]:
    return {**base, **kw}


def A(fn: Callable[[], Any], parameter: str, case_id: str) -> Any:
    return pytest.param(fn, parameter, id=case_id)


API_CASES = [
    # controllers
    A(lambda: SAC(ARM, **_with(G, kr=[1, 2, 3])), "kr", "sac-kr-len"),
    A(lambda: SAC(ARM, **_with(G, kr=True)), "kr", "sac-kr-bool"),
    A(lambda: SAC(ARM, **_with(G, kr=[NAN, 1])), "kr", "sac-kr-nan"),
    A(lambda: SAC(ARM, **_with(G, kr=np.array([0.55 + 1j, 0.6]))), "kr", "sac-kr-complex-array"),
    A(lambda: SAC(ARM, **_with(G, kr=[0.55 + 0j, 0.6])), "kr", "sac-kr-complex-entry"),
    A(lambda: SAC(ARM, **_with(G, mu=np.array(1.5 + 0j))), "mu", "sac-mu-complex-0d"),
    A(lambda: SAC(ARM, **_with(G, kr="abc")), "kr", "sac-kr-str"),
    A(lambda: SAC(ARM, **_with(G, kr=[[1, 2], [3, 4]])), "kr", "sac-kr-non-diagonal"),
    A(lambda: SAC(ARM, **_with(G, kr=None)), "kr", "sac-kr-none"),
    A(lambda: SAC(ARM, **_with(G, kn=True)), "kn", "sac-kn-bool"),
    A(lambda: SAC(ARM, **_with(G, kn=NAN)), "kn", "sac-kn-nan"),
    A(lambda: SAC(ARM, **_with(G, kn=0)), "kn", "sac-kn-zero"),
    A(lambda: SAC(ARM, **_with(G, kn="fast")), "kn", "sac-kn-str"),
    A(lambda: SAC(ARM, **_with(G, mu=0)), "mu", "sac-mu-zero"),
    A(lambda: SAC(ARM, **_with(G, mu=[1, 2, 3])), "mu", "sac-mu-len"),
    A(lambda: SAC(ARM, **_with(G, gamma_phi=[1, 2])), "gamma_phi", "sac-gamma_phi-len"),
    A(lambda: SAC(ARM, **_with(G, gamma_phi=INF)), "gamma_phi", "sac-gamma_phi-inf"),
    A(lambda: SAC(ARM, **_with(G, rho=-1)), "rho", "sac-rho-neg"),
    A(lambda: SAC(ARM, **_with(G, rho=True)), "rho", "sac-rho-bool"),
    A(lambda: SAC(ARM, **_with(G, zeta=[1, 2])), "zeta", "sac-zeta-len"),
    A(lambda: SAC(ARM, **_with(G, zeta=[1, 1, 1, 0])), "zeta", "sac-zeta-zero"),
    A(lambda: SAC(ARM, **_with(G, phi_hat0=[1, 2])), "phi_hat0", "sac-phi_hat0-len"),
    A(lambda: SAC(ARM, **_with(G, phi_hat0=[NAN] * 5)), "phi_hat0", "sac-phi_hat0-nan"),
    A(lambda: SAC(None, **G), "model", "sac-model-none"),
    A(lambda: SAC("two-link", **G), "model", "sac-model-str"),
    A(lambda: BAC(ARM, **_with(E, delta_min=-1)), "delta_min", "bac-delta_min-minus1"),
    A(lambda: BAC(ARM, **_with(E, delta_min=-0.5, delta_max=-0.77)), "delta_min", "bac-bounds-swapped"),
    A(lambda: BAC(ARM, **_with(E, delta_hat0=-0.77)), "delta_hat0", "bac-delta_hat0-on-bound"),
    A(lambda: BAC(ARM, **_with(E, gamma_delta=-1)), "gamma_delta", "bac-gamma_delta-neg"),
    A(lambda: BAC(ARM, **_with(E, gamma_delta=True)), "gamma_delta", "bac-gamma_delta-bool"),
    A(lambda: BAC(ARM, **_with(E, update_sign="printed")), "update_sign", "bac-update_sign"),
    A(lambda: BAC(ARM, **_with(E, delta_max=[-0.5, -0.5, -0.5])), "delta_max", "bac-delta_max-len"),
    A(lambda: PAC(ARM, **E, epsilon=0), "epsilon", "pac-epsilon-zero"),
    A(lambda: PAC(ARM, **E, epsilon=NAN), "epsilon", "pac-epsilon-nan"),
    A(lambda: PAC(ARM, **_with(E, delta_min=-0.9, delta_max=5.0), epsilon=True), "epsilon", "pac-epsilon-bool"),
    A(lambda: PAC(ARM, **E, epsilon=0.5), "epsilon", "pac-epsilon-too-wide"),
    A(lambda: PAC(ARM, **_with(E, delta_hat0=[0, 0])), "delta_hat0", "pac-delta_hat0-outside"),
    A(lambda: PAC(None, **E), "model", "pac-model-none"),
    A(lambda: PD(None, kp=1, kd=1), "model", "pd-model-none"),
    A(lambda: PD(ARM, kp=0, kd=1), "kp", "pd-kp-zero"),
    A(lambda: PD(ARM, kp=[1, 2, 3], kd=1), "kp", "pd-kp-len"),
    A(lambda: PD(ARM, kp=1, kd=NAN), "kd", "pd-kd-nan"),
    A(lambda: PD(ARM, kp=True, kd=1), "kp", "pd-kp-bool"),
    A(lambda: ComputedTorque(None, kp=1, kd=1), "model", "ct-model-none"),
    A(lambda: ComputedTorque(ARM, kp=1, kd=-1), "kd", "ct-kd-neg"),
    A(lambda: ComputedTorque(ARM, kp=1, kd=1, nominal="abc"), "nominal", "ct-nominal-str"),
    # trajectories
    A(lambda: SmoothSine(amplitude=[1, 1], omega=0, c=0.3), "omega", "smoothsine-omega-zero"),
    A(lambda: SmoothSine(amplitude=[1, 1], omega=-1, c=0.3), "omega", "smoothsine-omega-neg"),
    A(lambda: SmoothSine(amplitude=[1, 1], omega=NAN, c=0.3), "omega", "smoothsine-omega-nan"),
    A(lambda: SmoothSine(amplitude=[1, 1], omega=True, c=0.3), "omega", "smoothsine-omega-bool"),
    A(lambda: SmoothSine(amplitude=[1, 1], omega=1, c=0), "c", "smoothsine-c-zero"),
    A(lambda: SmoothSine(amplitude=[], omega=1, c=0.3), "amplitude", "smoothsine-amplitude-empty"),
    A(lambda: SmoothSine(amplitude=[[1, 2]], omega=1, c=0.3), "amplitude", "smoothsine-amplitude-nested"),
    A(lambda: SmoothSine(amplitude=True, omega=1, c=0.3), "amplitude", "smoothsine-amplitude-bool"),
    A(lambda: SmoothSine(amplitude=[1, 1], omega=[1, 2, 3], c=0.3), "omega", "smoothsine-omega-len"),
    A(lambda: SmoothSine(amplitude=[1, 1], omega=1, c=0.3, offset=INF), "offset", "smoothsine-offset-inf"),
    A(lambda: CallableTrajectory("notcallable"), "position", "callable-traj-not-callable"),
    A(lambda: CallableTrajectory(lambda t: [0.0, 0.0], h=0), "h", "callable-traj-h-zero"),
    A(lambda: CallableTrajectory(lambda t: [0.0, 0.0], h=NAN), "h", "callable-traj-h-nan"),
    # actuator chain
    A(lambda: Motor(servos=()), "servos", "motor-servos-empty"),
    A(lambda: Motor(servos=(0.0, 1.0)), "servos", "motor-servos-zero"),
    A(lambda: Motor(servos=(1.0, 1.0), resistance=0), "resistance", "motor-resistance-zero"),
    A(lambda: Motor(servos=(1.0, 1.0), kt=-1), "kt", "motor-kt-neg"),
    A(lambda: Motor(servos=(1.0, 1.0), supply=NAN), "supply", "motor-supply-nan"),
    A(lambda: Motor(servos=(1.0, 1.0), ke=INF), "ke", "motor-ke-inf"),
    A(lambda: Motor(servos=(1.0, 1.0), back_emf="no"), "back_emf", "motor-back_emf-str"),
    A(lambda: RateLimiter(initial=NAN), "initial", "ratelimiter-initial-nan"),
    A(lambda: RateLimiter(rate=0), "rate", "ratelimiter-rate-zero"),
    A(lambda: RateLimiter(rate=True), "rate", "ratelimiter-rate-bool"),
    A(lambda: Saturation(limit=0), "limit", "saturation-limit-zero"),
    A(lambda: Saturation(limit=2), "limit", "saturation-limit-2"),
    A(lambda: Saturation(limit=NAN), "limit", "saturation-limit-nan"),
    A(lambda: LinearTorqueToPWM(servos=[0, 1]), "servos", "linear-pwm-servos-zero"),
    A(lambda: LinearTorqueToPWM(servos=[]), "servos", "linear-pwm-servos-empty"),
    A(lambda: LinearTorqueToPWM(servos=[1, 1], scale=[1, 2, 3]), "scale", "linear-pwm-scale-len"),
    A(lambda: LinearTorqueToPWM(servos=[1, 1], kt=0), "kt", "linear-pwm-kt-zero"),
    A(lambda: LinearTorqueToPWM(servos=[1, 1], resistance=NAN), "resistance", "linear-pwm-resistance-nan"),
    A(lambda: PWMActuation(effectiveness=EFF2, conversion=LinearTorqueToPWM(servos=[1, 1, 1])), "conversion",
      "pwm-actuation-conversion-joints"),
    A(lambda: PWMActuation(effectiveness=EFF2, conversion=LIN, motor=Motor(servos=(1.0, 1.0, 1.0))), "motor",
      "pwm-actuation-motor-joints"),
    A(lambda: PWMActuation(effectiveness="x", conversion=LIN), "effectiveness", "pwm-actuation-effectiveness-str"),
    A(lambda: PWMActuation(effectiveness=EFF2, conversion=None), "conversion", "pwm-actuation-conversion-none"),
    # effectiveness
    A(lambda: ConstantEffectiveness([-1, 0]), "delta", "constant-delta-dead"),
    A(lambda: ConstantEffectiveness([NAN, 0]), "delta", "constant-delta-nan"),
    A(lambda: ConstantEffectiveness([]), "delta", "constant-delta-empty"),
    A(lambda: ConstantEffectiveness(True), "delta", "constant-delta-bool"),
    A(lambda: StepFault([0, 0], [0, 0], t_fault=-1), "t_fault", "stepfault-t_fault-neg"),
    A(lambda: StepFault([0, 0], [0, 0], t_fault=NAN), "t_fault", "stepfault-t_fault-nan"),
    A(lambda: StepFault([0, 0], [0, 0], t_fault=True), "t_fault", "stepfault-t_fault-bool"),
    A(lambda: StepFault([0, 0], [0, 0, 0], t_fault=1), "after", "stepfault-after-len"),
    A(lambda: StepFault([-1.5, 0], [0, 0], t_fault=1), "before", "stepfault-before-dead"),
    # simulation options
    A(lambda: SimulationOptions(t_final=True), "t_final", "options-t_final-bool"),
    A(lambda: SimulationOptions(rate_hz=1e9), "rate_hz", "options-rate_hz-1e9"),
    A(lambda: SimulationOptions(t_final=-1), "t_final", "options-t_final-neg"),
    A(lambda: SimulationOptions(t_final=NAN), "t_final", "options-t_final-nan"),
    A(lambda: SimulationOptions(substeps=0), "substeps", "options-substeps-zero"),
    A(lambda: SimulationOptions(substeps=True), "substeps", "options-substeps-bool"),
    A(lambda: SimulationOptions(mode="hybrid"), "mode", "options-mode"),
    A(lambda: SimulationOptions(t_final=1, rate_hz=0.01), "t_final", "options-period-longer-than-t_final"),
    A(lambda: SimulationOptions(t_final=1, mode="continuous", record_dt=5), "record_dt", "options-record_dt-gt-t_final"),
    A(lambda: SimulationOptions(max_step=0), "max_step", "options-max_step-zero"),
    A(lambda: SimulationOptions(state_bound=NAN), "state_bound", "options-state_bound-nan"),
    # sensing and joint limits
    A(lambda: Sensor(counts_per_rev=1), "counts_per_rev", "sensor-counts-1"),
    A(lambda: Sensor(counts_per_rev=4096.5), "counts_per_rev", "sensor-counts-fractional"),
    A(lambda: Sensor(counts_per_rev="abc"), "counts_per_rev", "sensor-counts-str"),
    A(lambda: Sensor(velocity="x"), "velocity", "sensor-velocity"),
    A(lambda: Sensor(cutoff_hz=0), "cutoff_hz", "sensor-cutoff-zero"),
    A(lambda: JointLimits([0, 0], [-1, -1]), "lower", "jointlimits-lower-above-upper"),
    A(lambda: JointLimits([0], [1, 2]), "upper", "jointlimits-len"),
    A(lambda: JointLimits([NAN], [1]), "lower", "jointlimits-nan"),
    # models
    A(lambda: two_link_imi(p1=0), "p1", "two_link-p1-zero"),
    A(lambda: two_link_imi(p1=True), "p1", "two_link-p1-bool"),
    A(lambda: two_link_imi(p3=10), "p3", "two_link-p3-not-pd"),
    A(lambda: two_link_imi(fd1=-1), "fd1", "two_link-fd1-neg"),
    A(lambda: two_link_imi(p1="abc"), "p1", "two_link-p1-str"),
    A(lambda: two_link_imi(p2=NAN), "p2", "two_link-p2-nan"),
    A(lambda: qarm_shoulder_elbow(m_L=-1), "m_L", "qarm-m_L-neg"),
    A(lambda: qarm_shoulder_elbow(m_L=NAN), "m_L", "qarm-m_L-nan"),
    A(lambda: qarm_shoulder_elbow(m_L=True), "m_L", "qarm-m_L-bool"),
    A(lambda: qarm_shoulder_elbow(m_L="abc"), "m_L", "qarm-m_L-str"),
    A(lambda: qarm_shoulder_elbow(friction_width=-1), "friction_width", "qarm-friction_width-neg"),
    A(lambda: qarm_shoulder_elbow(regressor="x"), "regressor", "qarm-regressor"),
    A(lambda: qarm_shoulder_elbow(nope=1), "nope", "qarm-unknown-override"),
]


@pytest.mark.parametrize(("fn", "parameter"), API_CASES)
def test_api_bad_input(fn: Callable[[], Any], parameter: str, request: pytest.FixtureRequest) -> None:
    import warnings

    problems: list[str] = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            fn()
        except ParameterError as exc:
            if exc.parameter != parameter:
                problems.append(f"ParameterError names {exc.parameter!r}, expected {parameter!r}")
            detail = f"ParameterError: {exc}"
        except Exception as exc:  # noqa: BLE001
            problems.append(f"raised {type(exc).__name__}, not ParameterError")
            detail = f"{type(exc).__name__}: {str(exc).splitlines()[0][:250] if str(exc) else ''}"
            if hasattr(exc, "errors"):  # pydantic: say which field it named
                err = exc.errors()[0]
                detail += f" [loc={'.'.join(map(str, err['loc'])) or '()'}: {err['msg']}]"
        else:
            problems.append("accepted (no exception)")
            detail = "accepted"
    assert not problems, "; ".join(problems) + f" -- {detail}"


# --------------------------------------------------------------------------------------------------
# seeded fuzzer over every setting of thesis-ch4 and qarm-deficiency60

FUZZ_SEED = 20240611
FUZZ_DRAWS = 100
FUZZ_SCENARIOS = (CH4, Q60)
FUZZ_CONTROLLERS = ("sac", "bac", "pac", "pd", "ct")  # a setting must be validated whichever controller runs
ALWAYS_BAD = ("bool", "nan", "string", "nested", "wrong_length")
SOMETIMES_BAD = ("negative", "huge")


def _fuzz_value(kind: str, rng: np.random.Generator) -> str:
    if kind == "bool":
        return str(rng.choice(["true", "false"]))
    if kind == "nan":
        return str(rng.choice(["NaN", "Infinity", "-Infinity"]))
    if kind == "huge":
        return str(rng.choice(["1e300", "1e18", str(10 ** int(rng.integers(9, 40)))]))
    if kind == "negative":
        return str(rng.choice(["-1", "-1e6", "-0.5"]))
    if kind == "wrong_length":
        n = int(rng.choice([1, 3, 7]))
        return "[" + ",".join(f"{v:.3g}" for v in rng.uniform(0.1, 2.0, n)) + "]"
    if kind == "string":
        return str(rng.choice(["abc", "fast", "1kHz", "[/red]", "[bold]x"]))
    if kind == "nested":
        return "[[1,2],[3,4]]"
    raise AssertionError(kind)


def _fuzz_draws() -> list[Any]:
    rng = np.random.default_rng(FUZZ_SEED)
    keys = {name: [k for k in get_scenario(name).settings().model_dump() if k != "case"] for name in FUZZ_SCENARIOS}
    bool_keys = {name: {k for k, v in get_scenario(name).settings().model_dump().items() if isinstance(v, bool)}
                 for name in FUZZ_SCENARIOS}
    draws = []
    for i in range(FUZZ_DRAWS):
        scen = FUZZ_SCENARIOS[int(rng.integers(len(FUZZ_SCENARIOS)))]
        key = keys[scen][int(rng.integers(len(keys[scen])))]
        kind = str(rng.choice(ALWAYS_BAD + SOMETIMES_BAD))
        value = _fuzz_value(kind, rng)
        ctrl = FUZZ_CONTROLLERS[int(rng.integers(len(FUZZ_CONTROLLERS)))]
        must_reject = kind in ALWAYS_BAD and not (kind == "bool" and key in bool_keys[scen])
        draws.append(pytest.param(scen, ctrl, key, kind, value, must_reject,
                                  id=f"fuzz{i:03d}-{scen}-{ctrl}-{key}-{kind}"))
    return draws


@pytest.mark.parametrize(("scenario", "ctrl", "key", "kind", "value", "must_reject"), _fuzz_draws())
def test_fuzz_settings(scenario: str, ctrl: str, key: str, kind: str, value: str, must_reject: bool, tmp_path: Path,
                       monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
                       request: pytest.FixtureRequest) -> None:
    argv = ["run", scenario, "--controller", ctrl, "--set", f"{key}={value}"]
    if key != "t_final":
        argv += ["--set", "t_final=0.2"]
    if key != "engine":
        argv += ["--set", "engine=python"]
    monkeypatch.chdir(tmp_path)
    o = run_cli(argv, monkeypatch, capsys)
    problems = []
    # exit 3 (the documented 'diverged') is tolerated for a negative or huge value that is otherwise valid
    allowed = {2} if must_reject else {0, 2, 3}
    if o.rc not in allowed:
        problems.append(f"exit {o.rc}" + (" (value accepted)" if o.rc == 0 else ""))
    if "Traceback" in o.text:
        problems.append("traceback")
    if o.rc == 2:
        if key not in o.err and key not in o.err.replace("\n", ""):
            problems.append(f"stderr does not name {key!r}")
    assert not problems, "; ".join(problems) + f"\nargv: {argv}\n--- stderr (tail) ---\n{o.err[-1500:]}"


# --------------------------------------------------------------------------------------------------
# control: good inputs (documented forms) that must still be accepted -- guards against a harness, or a
# validation, that rejects everything.  Not part of the bad-input count.

GOOD_CASES = [
    P(run_case(CH4), (), "good-defaults"),
    P(run_case(CH4, "zeta=[0.1,0.1,0.1,0.1]"), (), "good-zeta-4-entries"),
    P(run_case(CH4, "gamma_phi=[0.55,0.55,0.55,0.55,0.55]"), (), "good-gamma_phi-one-per-parameter"),
    P(run_case(CH4, "gamma_phi_bac=[0.55,0.55,0.55,0.55,0.55]", ctrl="bac"), (), "good-gamma_phi_bac-one-per-parameter"),
    P(run_case(Q60, "gamma_phi_pac=[1,1,1,1,1,1]"), (), "good-qarm-gamma_phi_pac-one-per-parameter"),
    P(run_case(CH4, "phi_hat0=zero"), (), "good-phi_hat0-zero"),
    P(run_case(CH4, "delta_after=-0.5", "t_fault=0.2"), (), "good-step-fault"),
    P(run_case(CH4, "q0=0.5,0.5"), (), "good-comma-list"),
    P(run_case(CH4, "kn=0.5", ctrl="pd"), (), "good-pd"),
    P(run_case(Q60, "fidelity=limits"), (), "good-qarm-limits"),
    P(verify_case(), (), "good-verify"),
]


@pytest.mark.parametrize(("argv", "names", "files"), GOOD_CASES)
def test_cli_good_input_control(argv: list[str], names: tuple[str, ...], files: dict[str, str], tmp_path: Path,
                                monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
                                request: pytest.FixtureRequest) -> None:
    monkeypatch.chdir(tmp_path)
    o = run_cli(argv, monkeypatch, capsys)
    problems = [] if o.rc in (0, 1) and "Traceback" not in o.text else [f"exit {o.rc}"]  # verify may exit 1
    assert not problems, f"a good input was refused: {_error_line(o)}"


def test_case_counts() -> None:
    assert len(CLI_CASES) + len(API_CASES) >= 170


def test_a_reader_that_leaves_early_ends_the_command_quietly(tmp_path: Path) -> None:
    """``adaptarm run ... --json | head``: the closed pipe ends the command with 141 (128 + SIGPIPE), as
    a shell reports for any writer whose reader left, and no traceback."""
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "adaptarm.cli", "run", CH4, "--set", "t_final=0.2", "--json"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # the reader leaves before the command writes
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=300) == 141, err
    assert "Traceback" not in err and "BrokenPipe" not in err
