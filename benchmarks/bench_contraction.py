"""Does the analysis predict physics?  For each gait file and law: the spectral radius of the
half-cycle Poincare map (``quadhzd analyze --law``) beside the contraction per half cycle
measured in MuJoCo after a small shove (quadhzd.playback.measure), and their difference.

    python benchmarks/bench_contraction.py [GAIT.npz ...] [--laws io,vc,vc+ff] [--push 2]
        [--no-analysis vc]

Default: the shipped ``gaits/vision60_{walk,amble,trot}{,_stable}.npz`` under io and vc.  An
analysis that cannot be made (no fixed point, no half cycle at the file's gain) is reported as
such; ``--no-analysis LAW`` skips the (slow: minutes per gait) analysis of that law and
measures only.  Wall times of both, and the load average, are printed.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

from quadhzd.errors import QuadhzdError
from quadhzd.io.gaitfile import Gait
from quadhzd.model.robot import load_robot
from quadhzd.playback.measure import measure_contraction
from quadhzd.stability.analysis import analyze

sys.path.insert(0, str(Path(__file__).resolve().parent))
import baseline  # noqa: E402 (next to this script)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("gaits", nargs="*", default=baseline.SHIPPED_GAITS)
    ap.add_argument("--laws", default="io,vc,vc+ff")
    ap.add_argument("--push", type=float, default=2.0)
    ap.add_argument("--no-analysis", default="", help="laws to measure without analyzing")
    args = ap.parse_args(argv)
    skip = set(filter(None, args.no_analysis.split(",")))
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at the start",
          flush=True)
    rows = []
    for path in args.gaits:
        gait = Gait.load(path)
        robot = load_robot(gait.robot)
        for law in args.laws.split(","):
            t = time.perf_counter()
            if law in skip:
                rho, note = math.nan, "not analyzed"
            else:
                try:
                    rho, note = analyze(gait, law=law, robot=robot).rho, ""
                except QuadhzdError as exc:
                    rho, note = math.nan, str(exc).split(":")[-1].strip()[:60]
            t_an = time.perf_counter() - t
            t = time.perf_counter()
            c = measure_contraction(gait, robot, law, push=args.push)
            t_me = time.perf_counter() - t
            meas = c.contraction
            diff = meas - rho if math.isfinite(meas) and math.isfinite(rho) else math.nan
            rows.append([Path(path).name, law, "-" if not math.isfinite(rho) else f"{rho:.3f}",
                         f"{meas:.3f}" if math.isfinite(meas) else (c.fell or "-"),
                         "-" if not math.isfinite(diff) else f"{diff:+.3f}",
                         f"{t_an:.0f}", f"{t_me:.0f}", note])
            print(" | ".join(rows[-1]), flush=True)
    head = ["file", "law", "rho (analysis)", "measured (MuJoCo)", "difference", "analysis [s]",
            "measure [s]", "note"]
    print("\n| " + " | ".join(head) + " |\n|" + "---|" * len(head))
    for r in rows:
        print("| " + " | ".join(r) + " |")
    print(f"\nshove {args.push:g} N s forward over 0.1 s at 3 s; load average "
          f"{os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
