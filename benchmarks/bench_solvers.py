"""Benchmark (issue 31): Ipopt with MUMPS against FATROP on the stage-wise NLP, side by side.

For each gait (the seven presets on the Vision 60, and ``--go2`` gaits on the Unitree Go2),
each solver (``SolverOptions(solver=...)``) and each start: *seed* is ``optimize(robot, gait)``
from the built-in seed; *warm* is a re-solve at the gait's speed + 0.05 m/s warm-started from
Ipopt's optimum at its speed (as ``quadhzd optimize --warm-start`` does).  Medians of
``--repeats`` runs of: iterations, wall time per iteration, the linear algebra's time (Ipopt:
its primal-dual system solves, from Ipopt's timing statistics: MUMPS's factorizations,
back solves, inertia corrections; FATROP: its search directions, the Riccati factorizations,
solves and inertia corrections), the solver's own time (wall - setup - function
evaluations), the total, and the cost against Ipopt's.  A FATROP solve that has not finished
after ``--limit`` s is ended (it can loop inside one iteration) and not repeated.

Then the floor: the flops of one Riccati factorization of the stages' sizes (FATROP's recursion,
generic ranks), to set against the ~1.2e8 flops of one MUMPS factorization of the trot's whole
KKT matrix (docs/performance.md).

    python benchmarks/bench_solvers.py [--repeats 3] [--gaits walk amble ...] [--go2 trot] [--nodes 8]
                                       [--fixed-durations] [--limit 120] [--solvers ipopt fatrop]
"""

import argparse
import contextlib
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from quadhzd.hybrid import GAITS, builtin_cycle, gait_defaults
from quadhzd.model.robot import load_robot
from quadhzd.opt import GaitProblem, ProblemOptions, SolverOptions, optimize
from quadhzd.opt.stagewise import StagewiseNLP

MUMPS_TROT_FLOPS = 1.2e8  # one MUMPS factorization of the Vision 60 trot's KKT matrix (measured)


@contextlib.contextmanager
def captured_stdout():
    """The C-level stdout (Ipopt's statistics) into a file; yields a list that receives its text."""
    sys.stdout.flush()
    saved = os.dup(1)
    text = []
    with tempfile.TemporaryFile(mode="w+") as tmp:
        os.dup2(tmp.fileno(), 1)
        try:
            yield text
        finally:
            sys.stdout.flush()
            os.dup2(saved, 1)
            os.close(saved)
            tmp.seek(0)
            text.append(tmp.read())


def run(robot, gait, options, solver, limit, warm=None):
    """One solve: its figures (the linear algebra's time from Ipopt's statistics or FATROP's)."""
    if solver == "ipopt":
        opts = SolverOptions(ipopt={"print_timing_statistics": "yes", "print_level": 3})
    else:
        opts = SolverOptions(solver="fatrop", max_time=limit)
    t0 = time.perf_counter()
    with captured_stdout() as out:
        res = optimize(robot, gait, options, opts, warm=warm)
    wall = time.perf_counter() - t0
    st = res.stats[-1]
    linear = st.t_linear
    if solver == "ipopt":
        m = re.search(r"PDSystemSolverTotal\.*:\s*[\d.]+\s*\(sys:\s*[\d.]+\s*wall:\s*([\d.]+)\)", out[0])
        linear = float(m[1]) if m else None
    return {"ok": res.success, "status": st.status, "iters": st.iterations, "wall": wall,
            "per_iter": wall / max(st.iterations, 1), "linear": linear, "solver": st.t_ipopt,
            "cost": st.cost, "gait": res.gait, "timeout": st.status == "Time_Limit_Exceeded"}


def median(runs, key):
    vals = [r[key] for r in runs if r[key] is not None]
    return statistics.median(vals) if vals else None


def riccati_flops(nlp, problem):
    """Flops of one factorization by FATROP's generalized Riccati recursion on these stages
    (the BLAS-3 terms of its recursion, every rank generic): (total, the share of the states
    that are constant over their domain: the Bezier coefficients, durations and the carry)."""
    _, lbz, ubz, lbg, ubg = nlp.bounds()
    K = len(nlp.stages)
    eq, ineq, pos = [], [], 0
    for k in range(K):
        pos += nlp.nx[k + 1] if k + 1 < K else 0
        rows = slice(pos, pos + nlp.ng_stage[k])
        pos += nlp.ng_stage[k]
        e = lbg[rows] == ubg[rows]
        cols = slice(nlp.offsets[k], nlp.offsets[k] + nlp.nx[k] + nlp.nu[k])
        fixed = int((lbz[cols] == ubz[cols]).sum())
        eq.append(int(e.sum()) + fixed)
        bounded = np.isfinite(lbz[cols]) | np.isfinite(ubz[cols])
        ineq.append(int((~e & (np.isfinite(lbg[rows]) | np.isfinite(ubg[rows]))).sum()) + int(bounded.sum()) - fixed)

    def total(nx_of):
        flops, carried = 0.0, 0
        for k in reversed(range(K)):
            nx, nu = nx_of[k], nlp.nu[k]
            nxp = nx_of[k + 1] if k + 1 < K else 0
            n = nx + nu
            gamma = eq[k] + carried
            r = min(gamma, nu)
            carried = min(gamma - r, nx)
            flops += 2 * (n + 1) * nxp**2 + (n + 1) * n * nxp  # [B A]' P [B A]
            flops += (n + 1) * n * ineq[k]  # the inequalities' barrier terms
            flops += 2 * (n + 1) * carried * nxp  # the equalities carried from the next stage
            flops += 2 * gamma * r * n  # LU of the equality block
            flops += 2 * (nu - r + nx + 1) * n * r + (nu - r + nx + 1) * (n - r) * r  # eliminate them
            m = nu - r
            flops += m**3 / 3 + (nx + 1) * m**2 + (nx + 1) * nx * m  # Cholesky, the next P
        return flops

    full = total(nlp.nx)
    constant = []
    for st in nlp.stages:
        n_const = sum(1 for e in st.states if e < 0 or e in _shared(problem))
        constant.append(len(st.states) - n_const)
    return full, 1.0 - total(constant) / full


def _shared(problem):
    if not hasattr(problem, "_bench_shared"):
        out = set()
        for name, (_, pos) in problem.b.raw.items():
            if name.endswith(("/alpha", "/T")):
                out.update(int(p) for p in pos.ravel())
        problem._bench_shared = out
    return problem._bench_shared


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--gaits", nargs="+", default=list(GAITS))
    ap.add_argument("--go2", nargs="*", default=["trot"], help="gaits on the Unitree Go2")
    ap.add_argument("--nodes", type=int, default=8)
    ap.add_argument("--fixed-durations", action="store_true")
    ap.add_argument("--limit", type=float, default=120.0, help="FATROP's time limit per solve [s]")
    ap.add_argument("--solvers", nargs="+", default=["ipopt", "fatrop"], choices=["ipopt", "fatrop"])
    args = ap.parse_args()
    uptime0 = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    rows, floors = [], []
    cases = [("vision60", g) for g in args.gaits] + [("go2", g) for g in args.go2]
    robots = {}
    for robot_name, gait in cases:
        robot = robots.setdefault(robot_name, load_robot(robot_name))
        extra = {"duration_range": None} if args.fixed_durations else {}
        speed = gait_defaults(builtin_cycle(gait))[1]
        seed_opts = ProblemOptions(nodes=args.nodes, **extra)
        warm_opts = ProblemOptions(nodes=args.nodes, speed=speed + 0.05, **extra)
        # untimed: compile the point functions, and Ipopt's optimum (the warm start, the reference)
        ref = optimize(robot, gait, seed_opts, SolverOptions(compile="auto"))
        problem = GaitProblem(robot, builtin_cycle(gait), seed_opts)
        nlp = StagewiseNLP(problem)
        flops, share = riccati_flops(nlp, problem)
        floors.append((robot_name, gait, len(nlp.stages), max(nlp.nx), max(nlp.nu), flops, share))
        ref_costs = {}
        for start in ("seed", "warm"):
            for solver in args.solvers:
                runs = []
                for _ in range(args.repeats):
                    opts = seed_opts if start == "seed" else warm_opts
                    runs.append(run(robot, gait, opts, solver, args.limit, None if start == "seed" else ref.gait))
                    if runs[-1]["timeout"]:
                        break  # it loops: once is the measurement
                med = {k: median(runs, k) for k in ("iters", "wall", "per_iter", "linear", "solver", "cost")}
                if solver == "ipopt":
                    ref_costs[start] = med["cost"]
                rows.append((robot_name, gait, start, solver, runs, med, ref_costs.get(start)))
                print(f"  done {robot_name} {gait} {start} {solver}: {med['wall']:.1f} s", flush=True)
    uptime1 = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    print()
    print(f"{'robot':<8} {'gait':<6} {'start':<5} {'solver':<6} {'ok':<7} {'n':>2} {'iters':>6} {'s/iter':>7} "
          f"{'linalg [s]':>10} {'solver [s]':>10} {'total [s]':>9} {'cost':>9} {'vs ipopt':>9}  status")
    for robot_name, gait, start, solver, runs, m, ref_cost in rows:
        ok = sum(r["ok"] for r in runs)
        status = "yes" if ok == len(runs) else ("timeout" if runs[-1]["timeout"] else f"{ok}/{len(runs)}")
        def f(v, fmt):
            return format(v, fmt) if v is not None else "-"
        rel = (f"{(m['cost'] - ref_cost) / ref_cost:+.1e}" if ref_cost and solver != "ipopt" and not runs[-1]["timeout"]
               else "")
        print(f"{robot_name:<8} {gait:<6} {start:<5} {solver:<6} {status:<7} {len(runs):>2} {m['iters']:6.0f} "
              f"{f(m['per_iter'], '7.3f')} {f(m['linear'], '10.3f')} {f(m['solver'], '10.2f')} {m['wall']:9.2f} "
              f"{f(m['cost'], '9.2f')} {rel:>9}  {runs[-1]['status']}")
    print(f"\nmedians of up to {args.repeats} runs (n: the runs; a FATROP run ended at the {args.limit:g} s limit "
          f"is not repeated), {args.nodes} intervals per domain{', fixed durations' if args.fixed_durations else ''}; "
          "warm: at the speed + 0.05 m/s from Ipopt's optimum; linalg: the KKT solves (Ipopt: PDSystemSolverTotal, "
          "MUMPS; FATROP: its search directions, Riccati); solver: wall - setup - function evaluations; status: "
          "the last run's")
    print(f"\n{'robot':<8} {'gait':<6} {'stages':>6} {'max nx':>6} {'max nu':>6} {'Riccati flops':>13} "
          f"{'constant states':>15}")
    for robot_name, gait, n, nx, nu, flops, share in floors:
        print(f"{robot_name:<8} {gait:<6} {n:>6} {nx:>6} {nu:>6} {flops:13.2e} {share:14.0%}")
    print(f"\nRiccati flops: one factorization by FATROP's recursion on these stages (generic ranks); constant "
          f"states: the share of those flops due to the Bezier coefficients, durations and the periodicity's "
          f"carry, which are states of every stage.  One MUMPS factorization of the trot's KKT matrix: "
          f"{MUMPS_TROT_FLOPS:.1e} flops.")
    print(f"load: before {uptime0}\n      after  {uptime1}  ({os.cpu_count()} cores)")


if __name__ == "__main__":
    main()
