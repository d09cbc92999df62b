"""Benchmarks (``make bench``): wall-time ratios against a reference run in the same process.

Reference: the Python sampled-data engine, thesis-ch4 PAC, 10 s at 1 kHz.  Reported as ratios
(reference time / variant time, > 1 means faster), plus absolute per-sample costs for context.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

from adaptarm._io import atomic_write_text
from adaptarm.scenarios import get_scenario
from adaptarm.simulation import simulate


def timed(setup, **changes) -> tuple[float, object]:
    opts = setup.options.model_copy(update=changes)
    start = time.perf_counter()
    res = simulate(setup.model, setup.controller, setup.trajectory, setup.effectiveness, setup.q0, setup.dq0, opts)
    return time.perf_counter() - start, res


def best_of(repeats: int, setup, **changes) -> float:
    return min(timed(setup, **changes)[0] for _ in range(repeats))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", type=Path, default=Path("bench-out"))
    parser.add_argument("--t-final", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    sc = get_scenario("thesis-ch4")
    setup = sc.build(sc.settings({"t_final": args.t_final}), "pac")
    samples = int(args.t_final * setup.options.rate_hz)

    ref = best_of(args.repeats, setup, engine="python", mode="sampled")
    t0 = time.perf_counter()
    timed(setup, engine="compiled", mode="sampled", t_final=0.01)  # compile once
    compile_s = time.perf_counter() - t0
    rows = {
        "python sampled (reference)": ref,
        "compiled sampled (incl. result assembly)": best_of(args.repeats, setup, engine="compiled", mode="sampled"),
        "python continuous RK45 rtol 1e-8": best_of(1, setup, mode="continuous"),
        "python sampled, 4 RK4 sub-steps": best_of(1, setup, engine="python", mode="sampled", substeps=4),
    }
    table = Table(title=f"thesis-ch4 PAC, {args.t_final:g} s, {samples} samples")
    for col in ("variant", "wall [s]", "speed-up vs reference", "us per sample"):
        table.add_column(col)
    out = {"reference": "python sampled", "t_final": args.t_final, "compile_s": compile_s, "variants": {}}
    for name, wall in rows.items():
        table.add_row(name, f"{wall:.3f}", f"{ref / wall:.1f}x", f"{1e6 * wall / samples:.1f}")
        out["variants"][name] = {"wall_s": wall, "speedup_vs_reference": ref / wall}
    console = Console()
    console.print(table)
    console.print(f"one-off numba compilation: {compile_s:.1f} s")
    atomic_write_text(args.out / "bench.json", json.dumps(out, indent=2) + "\n")
    console.print(f"wrote {args.out / 'bench.json'}")


if __name__ == "__main__":
    main()
