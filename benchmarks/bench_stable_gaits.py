"""Stabilize gaits end to end and prove it nonlinearly: one table row per gait.

For each gait file: the spectral radius of the file's own (nominal) controller, the IO gain
chosen, the radius with xi = 0 at that gain, the radius after the BMI and its iterations, the
stabilizer's wall and CPU time (this process and its workers) and the wall time split (gain
scan, BMI, nonlinear check, region estimate), then 50 half cycles of the *stored* controller
in quadhzd.sim.simulate from 0.1 %, 1 % and 3 % pushes (quadhzd.sim.runs.push_state, seed 0)
with the section error first -> last, and the region estimate of ``stabilize``.

    python benchmarks/bench_stable_gaits.py [GAIT.npz ...] [--steps 50] [--directions 3]
        [--workers N] [--baseline REV]

Default: the shipped ``gaits/vision60_{walk,amble,trot}.npz``.  Writes nothing to ``gaits/``.
``--baseline REV`` (default ``benchmarks/BASELINE``) then runs that version's copy of this
benchmark with the same arguments, in the same run (``benchmarks/baseline.py``).  The paper's
figure: about 3 hours for the stabilization of the Vision 60 trot (MATLAB, one BMI design).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from quadhzd.model.robot import load_robot
from quadhzd.stability.analysis import load_gait
from quadhzd.stability.gait_stability import stabilize
from quadhzd.stability.verification import run_stored

sys.path.insert(0, str(Path(__file__).resolve().parent))
import baseline  # noqa: E402 (next to this script)

ROOT = Path(__file__).resolve().parents[1]
PAPER_HOURS = 3.0  # the paper's stabilization of the trot, about 3 h


def _cpu():
    """CPU seconds of this process and of its ended children (the worker processes of the
    check and region runs): a figure that another tenant's load on a shared machine inflates
    less than the wall time."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("gaits", nargs="*",
                    default=[str(ROOT / "gaits" / f"vision60_{g}.npz") for g in ("walk", "amble", "trot")])
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--directions", type=int, default=3)
    ap.add_argument("--pushes", default="0.001,0.01,0.03")
    ap.add_argument("--workers", type=int, default=None,
                    help="processes of stabilize's check and region runs (default: one per core)")
    baseline.add_argument(ap)
    args = ap.parse_args(argv)
    pushes = [float(p) for p in args.pushes.split(",")]
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at the start")
    rows = []
    for path in args.gaits:
        g, _ = load_gait(path)
        robot = load_robot(g.robot)
        t, c = time.perf_counter(), _cpu()
        kw = {} if args.workers is None else dict(workers=args.workers)
        rep = stabilize(g, log=print, save=False, region_directions=args.directions, robot=robot,
                        **kw)
        wall, cpu = time.perf_counter() - t, _cpu() - c
        runs = []
        if rep.gait is not None and rep.status != "failed":
            for p in pushes:
                r = run_stored(rep.gait, rep.analysis.x_star, p, steps=args.steps, robot=robot)
                runs.append(f"{'ok' if r.converged else 'NO'} {r.errors[0]:.1e}->{r.errors[-1]:.1e}"
                            + ("" if r.status == "completed" else f" ({r.status} at {len(r.errors) - 1})"))
        tm = rep.times
        split = " / ".join(f"{tm.get(k, 0.0):.0f}" for k in ("fixed_point", "epsilon_scan", "bmi", "check", "region"))
        region = rep.region.get("estimate") if rep.region else None
        rows.append((g.gait, f"{rep.rho_before:.3f} (eps {g.epsilon:g})", f"{rep.epsilon:g}",
                     f"{rep.rho_xi0:.3f}", f"{rep.rho_after:.3f}", str(rep.iterations), rep.status,
                     *runs, "-" if region is None else f"{100 * region:g} %", f"{wall:.0f}",
                     f"{cpu:.0f}", split))
        print(f"{g.gait}: {rep.status} in {wall:.0f} s", flush=True)
    head = ["gait", "rho nominal", "eps", "rho xi=0", "rho stabilized", "BMI it", "status",
            *[f"{args.steps} half cycles from {100 * p:g} %" for p in pushes], "region",
            "wall [s]", "CPU [s]", "fixed pt / eps scan / BMI / check / region [s]"]
    print("\n| " + " | ".join(head) + " |\n|" + "---|" * len(head))
    for r in rows:
        print("| " + " | ".join(r) + " |")
    print(f"\nload average {os.getloadavg()[0]:.2f} at the end; the paper: about {PAPER_HOURS:g} h "
          "for the trot's stabilization")
    old = ["--steps", args.steps, "--directions", args.directions, "--pushes", args.pushes,
           *args.gaits]
    baseline.report(args, "bench_stable_gaits.py", old)


if __name__ == "__main__":
    main()
