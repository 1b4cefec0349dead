"""Benchmark: how far Ipopt's iteration count from the built-in seed moves under rounding-level changes.

A change that only reorders floating-point operations (a Hessian by the chain rule instead of
as a whole, rows assembled in another order) moves Ipopt's path: the Vision 60 trot from the
seed took 49 iterations at one commit and 78 at the next, which changed nothing but the
rounding of the clearance rows' derivatives.  One run from the seed is one sample of that
spread, so it cannot tell a faster version from a luckier one.  This script solves each gait
from the seed as it is and from ``--samples`` copies of it perturbed by a relative ``--scale``
(default 1e-9: far below any tolerance) and prints, per gait, the iteration counts, their
median and range, the optima reached and the median wall time (compiled derivatives, warm
cache: every library is built before the timed runs).

``--baseline REV`` runs this same script on the package of revision REV (a git worktree, on
``PYTHONPATH``), in the same run: both versions are sampled alike.  Without ``PYTHONPATH`` the
script measures the package of its own checkout (``../src``), whatever else is installed.

    python benchmarks/bench_seed_spread.py [--gaits walk amble trot] [--samples 8] [--scale 1e-9]
"""

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

if __name__ == "__main__" and "PYTHONPATH" not in os.environ:  # this checkout's package, not another install
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "src"))
import quadhzd  # noqa: E402
from quadhzd.hybrid import builtin_cycle  # noqa: E402
from quadhzd.model.robot import load_robot  # noqa: E402
from quadhzd.opt import ProblemOptions, SolverOptions  # noqa: E402
from quadhzd.opt.problem import GaitProblem  # noqa: E402
from quadhzd.opt.solve import solve_problem  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import baseline  # noqa: E402 (next to this script)


def perturbed(guess, scale, seed):
    """The per-domain seed with every array entry multiplied by (1 + scale * N(0, 1))."""
    rng = np.random.default_rng(seed)
    out = []
    for domain in guess:
        out.append({k: (np.asarray(v) * (1.0 + scale * rng.standard_normal(np.shape(v)))
                        if isinstance(v, np.ndarray) and v.dtype.kind == "f" else v)
                    for k, v in domain.items()})
    return out


def solve(robot, gait, nodes, guess):
    t0 = time.perf_counter()
    problem = GaitProblem(robot, builtin_cycle(gait), ProblemOptions(nodes=nodes), warm=guess)
    _, _, st = solve_problem(problem, SolverOptions(compile="auto"), "closed-loop")
    return {"ok": st.success, "iters": st.iterations, "cost": st.cost, "wall": time.perf_counter() - t0}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gaits", nargs="+", default=["walk", "amble", "trot"])
    ap.add_argument("--samples", type=int, default=8)
    ap.add_argument("--scale", type=float, default=1e-9)
    ap.add_argument("--nodes", type=int, default=8)
    baseline.add_argument(ap)
    args = ap.parse_args()
    load0 = os.getloadavg()
    cache = tempfile.mkdtemp(prefix="quadhzd-bench-cache-")
    os.environ["QUADHZD_CACHE"] = cache
    os.environ["QUADHZD_COMPILE"] = "1"
    robot = load_robot("vision60")
    print(f"package: {Path(quadhzd.__file__).resolve().parent}", flush=True)
    rows = []
    for gait in args.gaits:
        base = GaitProblem(robot, builtin_cycle(gait), ProblemOptions(nodes=args.nodes))
        # the built-in seed it starts from (versions before 0751c76 have no seed_guess)
        seed = base.seed_guess(base.speed) if hasattr(base, "seed_guess") else base._seed
        solve(robot, gait, args.nodes, seed)  # builds and caches the libraries (not counted)
        runs = [solve(robot, gait, args.nodes, seed)]  # the seed as it is: sample 0
        runs += [solve(robot, gait, args.nodes, perturbed(seed, args.scale, k)) for k in range(1, args.samples + 1)]
        rows.append((gait, runs))
        print(f"  done {gait}", flush=True)
    print()
    print(f"{'gait':<6} {'ok':>5} {'seed it':>8} {'median it':>10} {'min-max it':>11} {'median wall [s]':>16}  "
          "optima (cost: runs)  iterations of every sample")
    for gait, runs in rows:
        its = [r["iters"] for r in runs]
        optima = {}
        for r in runs:
            optima[round(r["cost"], 2)] = optima.get(round(r["cost"], 2), 0) + 1
        opt_s = ", ".join(f"{c:g}: {n}" for c, n in sorted(optima.items()))
        print(f"{gait:<6} {sum(r['ok'] for r in runs):>2}/{len(runs):<2} {its[0]:8d} {statistics.median(its):10.1f} "
              f"{min(its):>5}-{max(its):<5} {statistics.median(r['wall'] for r in runs):16.2f}  {opt_s}  {its}")
    print(f"\nsample 0 is the seed as it is, samples 1-{args.samples} are copies perturbed by a relative "
          f"{args.scale:g}; {args.nodes} Hermite-Simpson intervals per domain, compiled derivatives (warm "
          "cache), direct from the seed; wall = building the NLP and solving it.")
    print(f"load average {load0[0]:.2f} before, {os.getloadavg()[0]:.2f} after ({os.cpu_count()} cores)")
    shutil.rmtree(cache, ignore_errors=True)
    argv = ["--gaits", *args.gaits, "--samples", args.samples, "--scale", args.scale, "--nodes", args.nodes]
    baseline.report(args, "bench_seed_spread.py", argv, this_script=True)


if __name__ == "__main__":
    main()
