"""The robust vc+ff stabilizer (``stabilize --law vc+ff --robust``) against the nominal file, in
our model and in MuJoCo: the spectral radius and the l2 gain bound before and after, then every
MuJoCo margin of both files under vc+ff.

    python benchmarks/bench_robust.py [GAIT.npz] [--disturbances push,ground] [--iterations 2]
        [--seconds 10] [--workers 1]

Default: the shipped walk (certified under vc+ff without a BMI, so the robust descent starts at
once).  Prints the load average at the start and the end (the machine is shared: wall times are
only comparable within one run).  Writes the robust file into a temporary folder only.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import quadhzd

sys.path.insert(0, str(Path(__file__).resolve().parent))
import baseline  # noqa: E402 (next to this script)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("gait", nargs="?", default=str(baseline.HERE.parent / "gaits" / "vision60_walk.npz"))
    ap.add_argument("--disturbances", default="push,ground")
    ap.add_argument("--iterations", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args(argv)
    print(f"load average at start: {os.getloadavg()}")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "robust.npz"
        t = time.perf_counter()
        res = quadhzd.stabilize(args.gait, options=quadhzd.StabilizeOptions(
            law="vc+ff", robust=tuple(args.disturbances.split(",")), robust_iter=args.iterations,
            region=False, workers=1, output=out))
        wall = time.perf_counter() - t
        r = res.robust or {}
        print(f"stabilize --robust: {res.status}, {wall:.0f} s; spectral radius "
              f"{res.rho_before:.4f} -> {res.rho_after:.4f}; l2 gain bound {r.get('gain_before')}"
              f" -> {r.get('gain_after')} at rate {r.get('rate')} from {r.get('inputs')}")
        if not res.ok:
            return 1
        rows = []
        for name, path in (("nominal", args.gait), ("robust", out)):
            t = time.perf_counter()
            m = quadhzd.robustness(path, options=quadhzd.RobustnessOptions(
                margins=True, controllers=("vc+ff",), seconds=args.seconds,
                workers=args.workers))
            rows.append((name, m, time.perf_counter() - t))
        fams = [mm.family for mm in rows[0][1].margins]
        print("| file | " + " | ".join(fams) + " | wall [s] |")
        print("|---|" + "---|" * (len(fams) + 1))
        for name, m, w in rows:
            vals = {mm.family: mm for mm in m.margins}
            print(f"| {name} | " + " | ".join(
                "-" if vals[f].value is None else
                f"{('<=' if f == 'friction' else '>=') if vals[f].bound == 'range' else ''}"
                f"{vals[f].value:g}"
                for f in fams) + f" | {w:.0f} |")
    print(f"load average at end: {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
