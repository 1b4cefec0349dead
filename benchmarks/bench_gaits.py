"""Benchmark: solve walk, amble and trot for Vision 60 from the built-in seeds.

Prints, per gait and strategy, the median over ``--repeats`` runs of: wall time, Ipopt
iterations, and the split between building the solver (CasADi derivative generation), function
evaluations inside Ipopt, and Ipopt's own linear algebra and line search; against the paper's
times (FROST + Mathematica, 2016 laptop): walk 262.13 s, amble 42.69 s, trot 116.05 s.

    python benchmarks/bench_gaits.py [--repeats 3] [--gaits walk amble trot] [--nodes 8]
"""

import argparse
import statistics
import time

from quadhzd.opt import OptOptions, optimize
from quadhzd.robot import load_robot

PAPER = {"walk": 262.13, "amble": 42.69, "trot": 116.05}


def run(robot, gait, nodes, direct):
    t0 = time.perf_counter()
    res = optimize(robot, gait, OptOptions(nodes=nodes, open_loop_first=not direct), printer=None)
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
    args = ap.parse_args()
    robot = load_robot("vision60")
    rows = []
    for gait in args.gaits:
        for strategy in args.strategies:
            runs = [run(robot, gait, args.nodes, strategy == "direct") for _ in range(args.repeats)]
            med = {k: statistics.median(r[k] for r in runs) for k in ("wall", "iters", "setup", "fun", "ipopt", "cost")}
            rows.append((gait, strategy, all(r["ok"] for r in runs), runs[0]["nvar"], med))
            print(f"  done {gait} {strategy}: {med['wall']:.1f} s", flush=True)
    print()
    print(f"{'gait':<6} {'strategy':<10} {'ok':<4} {'vars':>5} {'wall [s]':>9} {'iters':>6} {'setup':>7} "
          f"{'f-eval':>7} {'ipopt':>7} {'cost':>8} {'paper [s]':>10} {'speed-up':>9}")
    for gait, strategy, ok, nvar, m in rows:
        print(f"{gait:<6} {strategy:<10} {'yes' if ok else 'NO':<4} {nvar:>5} {m['wall']:9.1f} {m['iters']:6.0f} "
              f"{m['setup']:7.1f} {m['fun']:7.1f} {m['ipopt']:7.1f} {m['cost']:8.1f} {PAPER[gait]:10.2f} "
              f"{PAPER[gait] / m['wall']:8.1f}x")
    print(f"\nmedians of {args.repeats} runs, {args.nodes} Hermite-Simpson intervals per domain; "
          "setup = until the first iterate (building the solver and its derivatives); f-eval = function "
          "evaluations inside Ipopt; ipopt = the rest (its linear algebra and line search).")


if __name__ == "__main__":
    main()
