"""MuJoCo robustness margins of gait files: one table row per (file, controller), one column per
disturbance family (quadhzd.playback.margins), with the runs and wall time of each row.

    python benchmarks/bench_margins.py [GAIT.npz ...] [--controllers pd,vc,io] [--seconds 20]
        [--families push_forward,...] [--workers 2] [--json OUT.json]

Default: the shipped ``gaits/vision60_{walk,amble,trot}.npz`` and their ``_stable`` files.  The
margin of a family is the largest magnitude of its grid survived for the whole run (friction:
the lowest mu); ``>=`` survived the whole range tried, ``-`` fell undisturbed.  Prints the load
average at the start and the end (the machine is shared: wall times are only comparable within
one run).  Writes nothing but ``--json``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from quadhzd.io.gaitfile import Gait
from quadhzd.model.robot import load_robot
from quadhzd.playback.margins import FAMILIES, check_families, find_margins
from quadhzd.playback.robustness import check_controllers

sys.path.insert(0, str(Path(__file__).resolve().parent))
import baseline  # noqa: E402 (next to this script)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("gaits", nargs="*", default=baseline.SHIPPED_GAITS)
    ap.add_argument("--controllers", default="pd,vc,io")
    ap.add_argument("--families", default=None)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", default=None, help="also write every margin to this JSON file")
    args = ap.parse_args(argv)
    controllers = check_controllers(args.controllers.split(","))
    families = check_families(None if args.families is None else args.families.split(","))
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at the start; "
          f"{args.seconds:g} s runs, {args.workers} worker(s)", flush=True)
    docs, lines = [], []
    for path in args.gaits:
        gait = Gait.load(path)
        robot = load_robot(gait.robot)
        for c in controllers:
            t = time.perf_counter()
            res = find_margins(path, robot, controllers=(c,), families=families,
                               seconds=args.seconds, workers=args.workers)
            wall = time.perf_counter() - t
            cells = [res.margin(c, f).text().replace("falls undisturbed", "-") for f in families]
            lines.append(f"| {Path(path).name} | {c} | " + " | ".join(cells)
                         + f" | {len(res.rows)} | {wall:.0f} |")
            print(lines[-1], flush=True)
            docs.append(res.as_dict())
    units = [f"{f} [{FAMILIES[f].unit}]" if FAMILIES[f].unit else f for f in families]
    head = ["file", "law", *units, "runs", "wall [s]"]
    print("\n| " + " | ".join(head) + " |\n|" + "---|" * len(head))
    print("\n".join(lines))
    res_line = ", ".join(f"{f} {FAMILIES[f].resolution:g}" for f in families)
    print(f"\nresolution: {res_line}; load average {os.getloadavg()[0]:.2f} at the end")
    if args.json:
        Path(args.json).write_text(json.dumps(docs))


if __name__ == "__main__":
    main()
