"""Benchmarks (``make bench``): adaptarm's engine against references timed in the same process.

Workloads, with the targets of the engine's second step (issue 19) for the 2-core development machine:

1. thesis-ch4 PAC, 20 s at 1 kHz: adaptarm's compiled engine (with result assembly, and the bare
   loop), the hand-written scalar numba loop of ``benchmarks/handwritten_ch4.py`` (the reference for
   the loop's limit; the test-suite checks it is the same system), adaptarm's Python engine (a plain
   NumPy per-step loop) and ``scipy.integrate.solve_ivp`` (adaptarm's continuous mode).
   Target: with result assembly, at most 8x the hand-written loop (stretch: 2x).
2. The QArm 60 % deficiency case, 100 s, fidelity ``motor``: target <= 120 ms.
3. The 15 runs of the chapter 5 campaign after compilation (no I/O).
4. ``adaptarm run thesis-ch4`` in a fresh process, with an empty compilation cache and then with it
   warm: targets <= 8 s and <= 1 s.
5. One QArm PAC controller step plus the actuator chain, called from Python (what a real-time loop
   calls each sample), through the controller objects and through the compiled step
   (:func:`adaptarm.simulation.compiled.controller_step_function`): target 99th percentile <= 50 us for
   the compiled step itself (the issue's workload); the same with the trajectory evaluated in NumPy in
   each call is reported beside it, without a target.
6. The seven-joint URDF arm: inverse dynamics, mass matrix and regressor per call in compiled code
   against Pinocchio's per call from Python (target: no slower); a 20 s, 1 kHz PAC run (target
   >= 150x real time).  ``--only tree`` runs this group alone.
7. Sweeps: a thesis-ch4 sweep of 300 runs of 20 s on all cores, on local processes and on a Dask
   ``LocalCluster`` (target: within 1.5x of local); the 10,000-run target (<= 150 s) projected from
   its rate; 30 QArm runs of 100 s (motor fidelity, model error), 1,000 runs projected; the sweep
   process's peak RSS at 1,000 and 10,000 short runs (flat).
8. ``--only sweeps-full`` (``make bench-sweeps``, minutes): the README's 675-run chapter 4 map, warm,
   in this process and by the command line (target <= 10 s), and a 10,050-run chapter 4 sweep
   actually run (target: 10,000 runs <= 150 s).

Timings are medians of interleaved repeats; ratios are against the reference of the same workload
measured in this process.  Results go to ``<out>/bench.json``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from adaptarm._io import atomic_write_text
from adaptarm.actuators.chain import IdealActuation
from adaptarm.scenarios import CASES, get_scenario
from adaptarm.simulation import compiled, simulate
from adaptarm.simulation.binding import LoopComponents

HERE = Path(__file__).resolve().parent


def median_time(fns: dict[str, Callable[[], Any]], repeats: int) -> dict[str, float]:
    """Median wall time of each callable, the repeats interleaved so drift hits all alike."""
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    return {k: statistics.median(v) for k, v in times.items()}


def handwritten():
    spec = importlib.util.spec_from_file_location("handwritten_ch4", HERE / "handwritten_ch4.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    return module


def ch4(repeats: int, t_final: float) -> list[dict[str, Any]]:
    sc = get_scenario("thesis-ch4")
    setup = sc.build(sc.settings({"t_final": t_final}), "pac")
    args = (setup.model, setup.controller, setup.trajectory, setup.effectiveness, setup.q0, setup.dq0)
    opts = setup.options
    n = opts.n_samples
    hand = handwritten().compiled()
    ctrl = setup.controller
    hand_args = (n, opts.period, tuple(setup.model.theta), tuple(ctrl.phi_hat0), -0.75,
                 (0.55, 0.6, 1.5, 0.5, 0.35, 0.55, 25.0), (-0.77, -0.5, 0.01))
    parts = LoopComponents(setup.model, ctrl, setup.trajectory, IdealActuation(setup.effectiveness))
    fns = {
        "hand-written scalar numba loop (reference)": lambda: hand(*hand_args),
        "adaptarm compiled, with result assembly": lambda: simulate(*args, opts.model_copy(update={"engine": "compiled"})),
        "adaptarm compiled, bare loop": lambda: compiled.run_compiled(
            parts, np.asarray(setup.q0, float), np.asarray(setup.dq0, float), opts),
    }
    for fn in fns.values():
        fn()  # compile (or load from the disk cache) before timing
    times = median_time(fns, repeats)
    slow = median_time({
        "adaptarm Python engine (NumPy per step)": lambda: simulate(*args, opts.model_copy(update={"engine": "python"})),
        "solve_ivp RK45, rtol 1e-8 (adaptarm continuous mode)": lambda: simulate(*args, opts.model_copy(update={"mode": "continuous"})),
    }, 1)
    ref = times["hand-written scalar numba loop (reference)"]
    rows = []
    for name, wall in {**times, **slow}.items():
        target = None
        if name == "adaptarm compiled, with result assembly":
            target = {"what": "<= 8x the reference (stretch 2x)", "met": bool(wall <= 8 * ref)}
        rows.append({"workload": f"thesis-ch4 PAC {t_final:g} s", "variant": name, "wall_s": wall,
                     "ratio_to_reference": wall / ref, "real_time_factor": t_final / wall, "target": target})
    return rows


def qarm(repeats: int) -> list[dict[str, Any]]:
    sc = get_scenario("qarm-deficiency60")
    s = sc.settings({"engine": "compiled"})
    sc.run(s, "pac")
    wall = median_time({"run": lambda: sc.run(s, "pac")}, repeats)["run"]
    t_final = float(s.t_final)
    return [{"workload": "qarm-deficiency60 PAC, 100 s, motor", "variant": "adaptarm compiled, with result assembly",
             "wall_s": wall, "real_time_factor": t_final / wall,
             "target": {"what": "<= 120 ms", "met": bool(wall <= 0.120)}}]


def campaign() -> list[dict[str, Any]]:
    jobs = []
    for case in CASES:
        sc = get_scenario(f"qarm-{case}")
        for c in ("sac", "bac", "pac"):
            s = sc.settings({"engine": "compiled"})
            sc.run(s.model_copy(update={"t_final": 0.1}), c)  # compile every controller kind first
            jobs.append((sc, s, c))
    start = time.perf_counter()
    for sc, s, c in jobs:
        sc.run(s, c)
    wall = time.perf_counter() - start
    return [{"workload": "chapter 5 campaign, 15 runs of 100 s (no I/O)", "variant": "adaptarm compiled",
             "wall_s": wall, "target": {"what": "< 1 s after compilation", "met": bool(wall < 1.0)}}]


def cold_start() -> list[dict[str, Any]]:
    rows = []
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, ADAPTARM_CACHE_DIR=cache)
        # Python's default: the process writes and reuses .pyc files (this development machine's shell
        # sets PYTHONDONTWRITEBYTECODE, which would recompile every module from source at each start)
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        cmd = [sys.executable, "-m", "adaptarm", "run", "thesis-ch4", "--controller", "pac", "--json"]
        for label, limit in (("first time (empty cache)", 8.0), ("second time (warm cache)", 1.0)):
            start = time.perf_counter()
            subprocess.run(cmd, env=env, capture_output=True, check=True)
            wall = time.perf_counter() - start
            rows.append({"workload": "adaptarm run thesis-ch4 --controller pac, fresh process", "variant": label,
                         "wall_s": wall, "target": {"what": f"<= {limit:g} s", "met": bool(wall <= limit)}})
    return rows


def python_step(calls: int) -> list[dict[str, Any]]:
    sc = get_scenario("qarm-deficiency60")
    setup = sc.build(sc.settings(), "pac")
    ctrl, act, traj = setup.controller, setup.effectiveness, setup.trajectory
    h = setup.options.period
    q, dq = np.zeros(2), np.zeros(2)
    step = compiled.controller_step_function(ctrl, act)

    def objects(x, state, t):  # the controller objects and the chain's objects
        qd, dqd, ddqd = traj.evaluate(t)
        tau, dx = ctrl.evaluate(x, t, q, dq, qd, dqd, ddqd)
        x, _ = ctrl.advance(x, dx, h)
        _, state, _ = act.sample(state, t, tau, h)
        return x, state

    def kernel(x, state, t):  # one compiled call for law, update and chain, the trajectory in NumPy
        qd, dqd, ddqd = traj.evaluate(t)
        _, x, _, _, state, _, _ = step(x, q, dq, qd, dqd, ddqd, h, t, state)
        return x, state

    references = [traj.evaluate(i * h) for i in range(calls)]

    def step_alone(x, state, t):  # the workload: the step itself, its reference evaluated beforehand
        qd, dqd, ddqd = references[int(round(t / h))]
        _, x, _, _, state, _, _ = step(x, q, dq, qd, dqd, ddqd, h, t, state)
        return x, state

    rows = []
    for label, fn in (("controller and chain objects", objects), ("compiled controller + chain step, trajectory in NumPy", kernel),
                      ("compiled controller + chain step", step_alone)):
        x, state = ctrl.init(), act.init()
        fn(x, state, 0.0)
        samples = np.empty(calls)
        for i in range(calls):
            t = i * h
            start = time.perf_counter_ns()
            x, state = fn(x, state, t)
            samples[i] = time.perf_counter_ns() - start
        med, p99 = np.median(samples) / 1e3, np.percentile(samples, 99) / 1e3
        rows.append({"workload": "one QArm PAC step + PWM chain from Python",
                     "variant": f"{label}: median {med:.1f} us, p99 {p99:.1f} us", "wall_s": p99 * 1e-6,
                     "target": {"what": "p99 < 50 us", "met": bool(p99 < 50.0)} if fn is step_alone else None})
    return rows


SWEEP_CH4 = {"scenario": "thesis-ch4", "controllers": ["sac", "bac", "pac"], "chunk_size": 25,
             "settings": {"t_final": 20.0, "delta_min": -0.95, "delta_max": 0.6},
             "grid": [{"key": "delta[0]", "linspace": [-0.9, 0.5, 10]}, {"key": "delta[1]", "linspace": [-0.9, 0.5, 10]}]}
MEMORY_PROBE = """
import resource, sys, tempfile
from pathlib import Path
from adaptarm.sweeps import parse_spec, run_sweep
n = int(sys.argv[1])
spec = parse_spec({"scenario": "thesis-ch4", "controllers": ["sac", "bac", "pac"], "chunk_size": 100,
                   "settings": {"t_final": 0.005}, "grid": [{"key": "kn", "linspace": [0.5, 2.0, n // 3]}]})
if __name__ == "__main__":
    with tempfile.TemporaryDirectory() as d:
        run_sweep(spec, Path(d) / "s", workers=2)
    print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def sweeps() -> list[dict[str, Any]]:
    """Sweep workloads of the sweep issue, on all cores; the 10,000- and 1,000-run targets are projected
    from the measured rate (the full sweeps take minutes on this machine)."""
    from adaptarm.sweeps import parse_spec, run_sweep

    rows = []
    workers = os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as tmp:
        spec = parse_spec(SWEEP_CH4)
        run_sweep(parse_spec({**SWEEP_CH4, "settings": {**SWEEP_CH4["settings"], "t_final": 0.01}}), Path(tmp) / "warm",
                  workers=1)  # compile every controller first
        timings = {}
        for label, kw in (("local processes", {}), ("Dask LocalCluster", {"dask": "local"})):
            start = time.perf_counter()
            _, stats = run_sweep(spec, Path(tmp) / label.replace(" ", "-"), workers=workers, **kw)
            timings[label] = time.perf_counter() - start
        n = stats["runs"]
        local = timings["local processes"]
        rows.append({"workload": f"sweep thesis-ch4, 3 controllers x 100 points of 20 s ({n} runs), {workers} workers",
                     "variant": f"local processes: {n / local:.1f} runs/s, 10,000 runs projected {10_000 * local / n:.0f} s",
                     "wall_s": local, "target": {"what": "10,000 runs <= 150 s (projected; make bench-sweeps runs them)",
                                                 "met": bool(10_000 * local / n <= 150)}})
        dask = timings["Dask LocalCluster"]
        rows.append({"workload": f"sweep thesis-ch4 ({n} runs), {workers} workers", "variant": "Dask LocalCluster",
                     "wall_s": dask, "ratio_to_reference": dask / local,
                     "target": {"what": "<= 1.5x the local executor", "met": bool(dask <= 1.5 * local)}})
        qspec = parse_spec({"scenario": "qarm-deficiency60", "controllers": ["pac"], "draws": 30, "chunk_size": 3,
                            "settings": {"t_final": 100.0}, "model_error": {"relative": 0.2}, "seed": 1})
        run_sweep(parse_spec({**qspec.model_dump(), "settings": {"t_final": 0.01}}), Path(tmp) / "qwarm", workers=1)
        start = time.perf_counter()
        _, stats = run_sweep(qspec, Path(tmp) / "qarm", workers=workers)
        wall = time.perf_counter() - start
        rows.append({"workload": "sweep QArm 60 %, motor, 100 s, +-20 % model error (30 runs)",
                     "variant": f"local processes: 1,000 runs projected {1000 * wall / 30:.0f} s", "wall_s": wall,
                     "target": {"what": "1,000 runs < 60 s", "met": bool(1000 * wall / 30 < 60)}})
    rss = {}
    for n in (1_000, 10_000):
        out = subprocess.run([sys.executable, "-c", MEMORY_PROBE, str(n)], capture_output=True, text=True, check=True)
        rss[n] = int(out.stdout.split()[-1]) / 1024
    rows.append({"workload": "sweep process peak RSS, 1,000 vs 10,000 short runs",
                 "variant": f"{rss[1_000]:.0f} MiB vs {rss[10_000]:.0f} MiB", "wall_s": 0.0,
                 "ratio_to_reference": rss[10_000] / rss[1_000],
                 "target": {"what": "flat in the number of runs (< 1.2x)", "met": bool(rss[10_000] < 1.2 * rss[1_000])}})
    return rows


def full_sweeps(workers: int) -> list[dict[str, Any]]:
    """``make bench-sweeps``: the sweeps of the engine issue actually run, not projected: the README's
    675-run chapter 4 map (``examples/ch4-deficiency-map.toml``) in this process and by the command
    line, and a 10,050-run chapter 4 sweep (3 controllers x 50 x 67 deficiencies of 20 s); every
    controller compiled first, so the figures are warm."""
    from adaptarm.sweeps import load_spec, parse_spec, run_sweep

    rows = []
    example = HERE.parent / "examples" / "ch4-deficiency-map.toml"
    big = parse_spec({**SWEEP_CH4, "chunk_size": 50, "grid": [{"key": "delta[0]", "linspace": [-0.9, 0.5, 50]},
                                                              {"key": "delta[1]", "linspace": [-0.9, 0.5, 67]}]})
    with tempfile.TemporaryDirectory() as tmp:
        run_sweep(parse_spec({**SWEEP_CH4, "settings": {**SWEEP_CH4["settings"], "t_final": 0.01}}), Path(tmp) / "warm",
                  workers=1)  # compile every controller first
        start = time.perf_counter()
        _, stats = run_sweep(load_spec(example), Path(tmp) / "map", workers=workers)
        wall = time.perf_counter() - start
        rows.append({"workload": f"examples/ch4-deficiency-map.toml ({stats['runs']} runs), {workers} workers, warm",
                     "variant": "run_sweep in this process", "wall_s": wall,
                     "target": {"what": "<= 10 s", "met": bool(wall <= 10.0)}})
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "adaptarm", "sweep", str(example), "--out", str(Path(tmp) / "map-cli"),
                        "--workers", str(workers)], capture_output=True, check=True)
        wall = time.perf_counter() - start
        rows.append({"workload": f"adaptarm sweep examples/ch4-deficiency-map.toml, {workers} workers, warm cache",
                     "variant": "fresh process, with its start-up", "wall_s": wall,
                     "target": {"what": "<= 10 s", "met": bool(wall <= 10.0)}})
        start = time.perf_counter()
        _, stats = run_sweep(big, Path(tmp) / "big", workers=workers)
        wall = time.perf_counter() - start
        rows.append({"workload": f"sweep thesis-ch4, {stats['runs']:,} runs of 20 s, {workers} workers, actually run",
                     "variant": f"local processes: {stats['runs'] / wall:.1f} runs/s", "wall_s": wall,
                     "target": {"what": "10,000 runs <= 150 s", "met": bool(wall * 10_000 / stats["runs"] <= 150.0)}})
    return rows


def tree(repeats: int, calls: int = 20000) -> list[dict[str, Any]]:
    """URDF issue: the seven-joint arm's inverse dynamics, mass matrix and regressor per call inside
    compiled code, against Pinocchio's ``rnea``, ``crba`` and ``computeJointTorqueRegressor`` per
    call from Python in a tight loop; and a 20 s, 1 kHz PAC run on it (target >= 300x real time)."""
    try:
        import pinocchio as pin
    except ImportError:
        return [{"workload": "seven-joint arm (URDF)", "variant": "skipped: pinocchio is not installed",
                 "wall_s": 0.0}]
    import numba

    from adaptarm.models import tree as T
    from adaptarm.models.urdf import shipped_urdf

    sc = get_scenario("arm7")
    theta = sc.model.theta
    n = sc.model.n_joints
    model = pin.buildModelFromUrdf(str(shipped_urdf("arm7")))
    data = model.createData()
    rng = np.random.default_rng(7)
    qs, dqs, ddqs = (rng.uniform(-1.0, 1.0, (calls, n)) for _ in range(3))

    @numba.njit(cache=False)
    def rnea_loop(theta, qs, dqs, ddqs):  # type: ignore[no-untyped-def]
        acc = 0.0
        for k in range(qs.shape[0]):
            acc += T.tree_rnea(theta, qs[k], dqs[k], ddqs[k], True)[0]
        return acc

    @numba.njit(cache=False)
    def crba_loop(theta, qs):  # type: ignore[no-untyped-def]
        acc = 0.0
        for k in range(qs.shape[0]):
            acc += T.tree_inertia(theta, qs[k])[0, 0]
        return acc

    @numba.njit(cache=False)
    def regressor_loop(theta, qs, dqs, ddqs):  # type: ignore[no-untyped-def]
        acc = 0.0
        for k in range(qs.shape[0]):
            acc += T.tree_regressor(theta, qs[k], dqs[k], ddqs[k])[0, 0]
        return acc

    def pin_loop(fn, *arrays):  # type: ignore[no-untyped-def]
        def run() -> None:
            for k in range(calls):
                fn(model, data, *(a[k] for a in arrays))
        return run

    for warm in (rnea_loop(theta, qs[:2], dqs[:2], ddqs[:2]), crba_loop(theta, qs[:2]),
                 regressor_loop(theta, qs[:2], dqs[:2], ddqs[:2])):
        del warm  # compiled before timing
    fns = {"adaptarm rnea": lambda: rnea_loop(theta, qs, dqs, ddqs), "pinocchio rnea": pin_loop(pin.rnea, qs, dqs, ddqs),
           "adaptarm mass matrix": lambda: crba_loop(theta, qs), "pinocchio crba": pin_loop(pin.crba, qs),
           "adaptarm regressor": lambda: regressor_loop(theta, qs, dqs, ddqs),
           "pinocchio computeJointTorqueRegressor": pin_loop(pin.computeJointTorqueRegressor, qs, dqs, ddqs)}
    t = median_time(fns, repeats)
    rows = []
    for ours, theirs in (("adaptarm rnea", "pinocchio rnea"), ("adaptarm mass matrix", "pinocchio crba"),
                         ("adaptarm regressor", "pinocchio computeJointTorqueRegressor")):
        rows.append({"workload": "seven-joint arm, per call", "variant": f"{ours} (compiled) vs {theirs} (from Python)",
                     "wall_s": t[ours] / calls, "reference_s": t[theirs] / calls,
                     "ratio_to_reference": t[ours] / t[theirs],
                     "target": {"what": "no slower than Pinocchio from Python", "met": bool(t[ours] <= t[theirs])}})
    settings = sc.settings({"t_final": 20.0})
    sc.run(settings, "pac")  # compile (or load) the loop
    run_t = median_time({"pac": lambda: sc.run(settings, "pac")}, max(1, repeats // 2))["pac"]
    rows.append({"workload": "seven-joint arm, PAC 20 s at 1 kHz", "variant": "compiled, with result assembly",
                 "wall_s": run_t, "real_time_factor": 20.0 / run_t,
                 "target": {"what": ">= 150x real time", "met": bool(20.0 / run_t >= 150.0)}})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", type=Path, default=Path("bench-out"))
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--t-final", type=float, default=20.0)
    parser.add_argument("--calls", type=int, default=20000)
    parser.add_argument("--skip-cold-start", action="store_true")
    parser.add_argument("--skip-sweeps", action="store_true")
    parser.add_argument("--only", choices=("tree", "sweeps-full"), help="run one workload group only")
    args = parser.parse_args()
    if args.only == "tree":
        rows = tree(args.repeats)
    elif args.only == "sweeps-full":
        rows = full_sweeps(os.cpu_count() or 1)
    else:
        rows = ch4(args.repeats, args.t_final) + qarm(args.repeats) + campaign() + python_step(args.calls) + tree(args.repeats)
    if not args.skip_cold_start and args.only is None:
        rows += cold_start()
    if not args.skip_sweeps and args.only is None:
        rows += sweeps()
    table = Table(title="adaptarm benchmarks (medians; ratios against the reference of the same workload)")
    for col in ("workload", "variant", "wall", "x reference", "x real time", "target", "met"):
        table.add_column(col)
    for r in rows:
        target = r.get("target") or {}
        table.add_row(
            r["workload"], r["variant"], f"{1e3 * r['wall_s']:.2f} ms",
            f"{r['ratio_to_reference']:.1f}" if "ratio_to_reference" in r else "",
            f"{r['real_time_factor']:.0f}" if "real_time_factor" in r else "",
            target.get("what", ""), {True: "yes", False: "NO"}.get(target.get("met"), ""),
        )
    console = Console(width=200)
    console.print(table)
    atomic_write_text(args.out / "bench.json", json.dumps({"rows": rows}, indent=2) + "\n")
    console.print(f"wrote {args.out / 'bench.json'}")


if __name__ == "__main__":
    main()
