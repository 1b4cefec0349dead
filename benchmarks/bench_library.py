"""Gait-library throughput (issue 13): a trot sweep over 15 speeds, cold seeds against
continuation, on a local Dask cluster of 1 and of 2 worker processes.

    python benchmarks/bench_library.py [--nodes 4] [--speeds 0.1:0.8:0.05] [--gait trot]

Per configuration: entries per minute (the whole build: cluster start, solves, writing), the
median solve time of the warm-started entries (continuation) or of all entries (cold), the
median Ipopt iterations, and failures.  Every configuration builds into a fresh folder, so
nothing is skipped.  The machine's load average is printed before and after: on a shared
machine the numbers move with it.  Compiled derivatives are warmed up first (one solve), so no
configuration pays the one-time C compilation.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import baseline  # noqa: E402 (next to this script)

from quadhzd.library import build, parse_speeds  # noqa: E402
from quadhzd.model.robot import load_robot  # noqa: E402
from quadhzd.opt import ProblemOptions, optimize  # noqa: E402


def _median(xs):
    return statistics.median(xs) if xs else float("nan")


def run(gait, speeds, nodes, workers, continuation, root):
    folder = Path(root) / f"{gait}_{'cont' if continuation else 'cold'}_{workers}w"
    t0 = time.perf_counter()
    rep = build(folder, gaits=[gait], speeds=speeds, options=ProblemOptions(nodes=nodes),
                workers=workers, continuation=continuation)
    wall = time.perf_counter() - t0
    ok = [r for r in rep.rows if r["status"] == "ok"]
    warm = [r for r in ok if r["warm_from"] != "seed"] if continuation else ok
    return {"mode": "continuation" if continuation else "cold seeds", "workers": workers,
            "entries": len(rep.rows), "failed": rep.failed + rep.lost, "wall": wall,
            "per_min": 60.0 * len(rep.rows) / wall,
            "median": _median([r["solve_time"] for r in warm]),
            "iters": _median([r["iterations"] for r in warm]),
            "n_median": len(warm),
            "failures": [(r["speed"], r["reason"]) for r in rep.rows if r["status"] != "ok"]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gait", default="trot")
    ap.add_argument("--speeds", default="0.1:0.8:0.05")
    ap.add_argument("--nodes", type=int, default=4)
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--modes", default="cold,continuation")
    baseline.add_argument(ap)
    args = ap.parse_args(argv)
    speeds = parse_speeds(args.speeds)
    load0 = os.getloadavg()
    robot = load_robot("vision60")
    t = time.perf_counter()
    optimize(robot, args.gait, ProblemOptions(nodes=args.nodes))  # compile (cached) before timing
    print(f"warm-up solve {time.perf_counter() - t:.1f} s", file=sys.stderr)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-library-") as root:
        for mode in args.modes.split(","):
            for w in (int(x) for x in args.workers.split(",")):
                r = run(args.gait, speeds, args.nodes, w, mode == "continuation", root)
                rows.append(r)
                print(f"done {r['mode']} {w} worker(s): {r['wall']:.1f} s", file=sys.stderr, flush=True)
    load1 = os.getloadavg()
    print(f"{args.gait} sweep {speeds[0]:g}-{speeds[-1]:g} m/s ({len(speeds)} speeds), nodes {args.nodes}, "
          f"Vision 60; {os.cpu_count()} cores; load average {load0[0]:.2f} before, {load1[0]:.2f} after")
    print(f"{'mode':<13} {'workers':>7} {'entries':>7} {'failed':>6} {'wall [s]':>9} {'entries/min':>11} "
          f"{'median solve [s]':>16} {'median iters':>12}")
    for r in rows:
        print(f"{r['mode']:<13} {r['workers']:>7} {r['entries']:>7} {r['failed']:>6} {r['wall']:>9.1f} "
              f"{r['per_min']:>11.1f} {r['median']:>12.2f} ({r['n_median']:>2}) {r['iters']:>12.0f}")
    print("median solve: over the warm-started entries (continuation) or all entries (cold), their count "
          "in parentheses; wall: the whole build, cluster start included")
    for r in rows:
        for speed, reason in r["failures"]:
            print(f"failed ({r['mode']}, {r['workers']} w) {speed:g} m/s: {reason}")
    baseline.report(args, "bench_library.py", ["--gait", args.gait, "--speeds", args.speeds, "--nodes", args.nodes,
                                               "--workers", args.workers, "--modes", args.modes])


if __name__ == "__main__":
    main()
