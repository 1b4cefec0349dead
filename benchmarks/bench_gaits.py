"""Benchmark: solve the Vision 60 gaits (walk, amble, trot; pace, bound, gallop, pronk) from the seeds.

Prints, per gait, strategy and derivative mode, the median over ``--repeats`` runs of: wall
time, Ipopt iterations, and the split between setup (until the first iterate: building the
solver and its derivatives), function evaluations inside Ipopt, and Ipopt's own linear algebra
and line search; against the paper's times (FROST + Mathematica, 2016 laptop): walk 262.13 s,
amble 42.69 s, trot 116.05 s.

Derivative modes: ``compiled`` (per-point derivatives in C, compiled first: the cache is a fresh
temporary directory, so the first run of each row compiles and waits: its wall time is the
*cold* column), ``background`` (the default since the libraries compile in the background: the
cold column is a first run into an empty cache of its own, on the virtual machine while a
background process compiles; the timed runs start after it finished) and ``vm`` (CasADi's
virtual machine).  ``--baseline REV`` (default ``benchmarks/BASELINE``) runs that version's copy
of this benchmark with the same arguments afterwards, in the same run.  ``automatic`` (CasADi's
derivatives of the whole NLP, the method
before per-point assembly) is available as a same-run baseline.

    python benchmarks/bench_gaits.py [--repeats 3] [--gaits walk amble trot pace bound gallop pronk] [--nodes 8]
                                     [--strategies heuristic direct] [--modes compiled vm]
"""

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import baseline  # noqa: E402 (next to this script)

from quadhzd.model.robot import load_robot
from quadhzd.opt import ProblemOptions, SolverOptions, optimize

PAPER = {"walk": 262.13, "amble": 42.69, "trot": 116.05}
MODES = {"compiled": dict(compile="auto"), "background": dict(compile="background"),
         "vm": dict(compile="never"), "automatic": dict(derivatives="automatic", compile="never")}


def _wait_for_background(timeout=900):
    """Until no point-function library is being compiled in the background (or the timeout)."""
    from quadhzd.opt import compiled

    deadline = time.monotonic() + timeout
    while list(compiled.cache_dir().glob("*.claim")) and time.monotonic() < deadline:
        time.sleep(1.0)


def run(robot, gait, nodes, direct, mode):
    t0 = time.perf_counter()
    res = optimize(robot, gait, ProblemOptions(nodes=nodes),
                   SolverOptions(open_loop_first=not direct, **MODES[mode]))
    wall = time.perf_counter() - t0
    st = res.stats
    return {"ok": res.success, "wall": wall, "iters": sum(s.iterations for s in st),
            "setup": sum(s.t_setup for s in st), "fun": sum(s.t_function for s in st),
            "ipopt": sum(s.t_ipopt for s in st), "cost": st[-1].cost, "nvar": st[-1].n_variables}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--gaits", nargs="+", default=["walk", "amble", "trot"])
    ap.add_argument("--nodes", type=int, default=8)
    ap.add_argument("--strategies", nargs="+", default=["heuristic", "direct"])
    ap.add_argument("--modes", nargs="+", default=["compiled", "vm"], choices=sorted(MODES))
    baseline.add_argument(ap)
    args = ap.parse_args()
    load0 = os.getloadavg()
    os.environ["QUADHZD_COMPILE"] = "1"
    caches = [tempfile.mkdtemp(prefix="quadhzd-bench-cache-")]  # removed at the end
    os.environ["QUADHZD_CACHE"] = caches[0]
    robot = load_robot("vision60")
    rows = []
    for gait in args.gaits:
        for strategy in args.strategies:
            for mode in args.modes:
                cold = None
                if mode == "background":  # the default: a first run into an empty cache of its own
                    caches.append(tempfile.mkdtemp(prefix="quadhzd-bench-cache-"))
                    os.environ["QUADHZD_CACHE"] = caches[-1]
                if mode in ("compiled", "background"):
                    cold = run(robot, gait, args.nodes, strategy == "direct", mode)["wall"]
                    _wait_for_background()  # the timed runs use the libraries
                runs = [run(robot, gait, args.nodes, strategy == "direct", mode) for _ in range(args.repeats)]
                med = {k: statistics.median(r[k] for r in runs)
                       for k in ("wall", "iters", "setup", "fun", "ipopt", "cost")}
                rows.append((gait, strategy, mode, all(r["ok"] for r in runs), runs[0]["nvar"], cold, med))
                print(f"  done {gait} {strategy} {mode}: {med['wall']:.1f} s", flush=True)
    print()
    print(f"{'gait':<6} {'strategy':<10} {'derivs':<9} {'ok':<4} {'vars':>5} {'cold [s]':>8} {'wall [s]':>9} "
          f"{'iters':>6} {'setup':>7} {'f-eval':>7} {'ipopt':>7} {'cost':>8} {'paper [s]':>10} {'speed-up':>9}")
    for gait, strategy, mode, ok, nvar, cold, m in rows:
        cold_s = f"{cold:8.1f}" if cold is not None else f"{'':>8}"
        print(f"{gait:<6} {strategy:<10} {mode:<9} {'yes' if ok else 'NO':<4} {nvar:>5} {cold_s} {m['wall']:9.1f} "
              f"{m['iters']:6.0f} {m['setup']:7.1f} {m['fun']:7.1f} {m['ipopt']:7.1f} {m['cost']:8.1f} "
              + (f"{PAPER[gait]:10.2f} {PAPER[gait] / m['wall']:8.1f}x" if gait in PAPER
                 else f"{'-':>10} {'-':>9}"))  # pace, bound, gallop, pronk: no figure in the paper
    print(f"\nmedians of {args.repeats} runs, {args.nodes} Hermite-Simpson intervals per domain; cold = the first "
          "run into an empty cache (compiled: compiling first; background: on the VM while compiling); "
          "setup = until the first iterate (building the solver and its derivatives); f-eval = function "
          "evaluations inside Ipopt; ipopt = the rest (its linear "
          "algebra and line search).")
    print(f"load average {load0[0]:.2f} before, {os.getloadavg()[0]:.2f} after ({os.cpu_count()} cores)")
    for path in caches:
        shutil.rmtree(path, ignore_errors=True)
    argv = ["--repeats", args.repeats, "--gaits", *args.gaits, "--nodes", args.nodes,
            "--strategies", *args.strategies, "--modes", *args.modes]
    baseline.report(args, "bench_gaits.py", argv, _modes_it_has)


def _modes_it_has(text, argv):
    """``argv`` without the modes an older copy of this script (source ``text``) lacks."""
    return [a for a in argv if a not in MODES or f'"{a}":' in text]


if __name__ == "__main__":
    main()
