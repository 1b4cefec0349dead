"""The robustness suite on the shipped gaits: stabilized against nominal controllers, one table.

For each gait (walk, amble, trot): the stabilized file ``gaits/vision60_<gait>_stable.npz``
under ``pd``, ``vc`` and ``io``, and the nominal file ``gaits/vision60_<gait>.npz`` under
``vc`` and ``io`` (its Bezier outputs at the file's own IO gain; ``pd`` is the same law on both
files).  Every run is 20 s of :func:`quadhzd.playback.robustness.run_suite` in MuJoCo with the playback
defaults.  A cell is ``ok <speed %>`` (mean forward speed / design) or ``fell <t>s``; the last
row counts the scenarios survived.

    python benchmarks/bench_robustness.py [--seconds 20] [--workers 2] [--gaits walk,amble,trot]

About 25 min on 2 cores with 2 workers (an io run that survives takes ~30 s).  Writes nothing.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from quadhzd.model.robot import load_robot
from quadhzd.playback.robustness import run_suite

ROOT = Path(__file__).resolve().parents[1]


def cell(row):
    if row is None:
        return "-"
    return f"ok {100 * row.speed_ratio:.0f}%" if row.survived else f"fell {row.time:.1f}s"


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--gaits", default="walk,amble,trot")
    args = ap.parse_args(argv)
    robot = load_robot("vision60")
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at the start")
    results, scenarios, walls = {}, None, {}
    for g in args.gaits.split(","):
        for kind, file, controllers in (
                ("stabilized", ROOT / "gaits" / f"vision60_{g}_stable.npz", ("pd", "vc", "io")),
                ("nominal", ROOT / "gaits" / f"vision60_{g}.npz", ("vc", "io"))):
            t0 = time.perf_counter()
            res = run_suite(file, robot, controllers=controllers, seconds=args.seconds,
                            workers=args.workers,
                            progress=lambda line: print(line, file=sys.stderr, flush=True))
            walls[(g, kind)] = time.perf_counter() - t0
            scenarios = [s.name for s in res.scenarios]
            for r in res.rows:
                label = r.controller if kind == "stabilized" else f"{r.controller} nominal"
                results[(g, label, r.scenario)] = r
    cols = [(g, c) for g in args.gaits.split(",")
            for c in ("pd", "vc nominal", "vc", "io nominal", "io")]
    print(f"\n{args.seconds:g} s per run in MuJoCo; 'nominal': the gait's Bezier outputs at the "
          f"nominal file's IO gain; else the stabilized file's controller")
    print("| scenario | " + " | ".join(f"{g} {c}" for g, c in cols) + " |")
    print("|---|" + "---|" * len(cols))
    for s in scenarios:
        print(f"| {s} | " + " | ".join(cell(results.get((g, c, s))) for g, c in cols) + " |")
    counts = []
    for g, c in cols:
        rows = [results[(g, c, s)] for s in scenarios if (g, c, s) in results]
        counts.append(f"{sum(r.survived for r in rows)}/{len(rows)}")
    print("| survived | " + " | ".join(counts) + " |")
    print("\nwall time per suite: " + ", ".join(f"{g} {k} {w:.0f} s" for (g, k), w in walls.items()))
    print(f"load average {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
