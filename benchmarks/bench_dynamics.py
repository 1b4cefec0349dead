"""Benchmark: building the CasADi Functions and evaluating D(q), H(q, dq) against Pinocchio.

Prints a table with medians of several runs: build time for all Functions of Vision 60 (goal
<= 2 s), and time per evaluation of D and H with the CasADi SX virtual machine and with compiled
C code (when a C compiler is present), against Pinocchio's crba + nonLinearEffects (goal:
compiled within 3x of Pinocchio).  Run: python benchmarks/bench_dynamics.py
"""

import shutil
import statistics
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin

from quadhzd.model.robot import load_robot


def per_call(fn, n=2000, repeats=7):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        times.append((time.perf_counter() - t0) / n)
    return statistics.median(times)


def compiled(fun, workdir):
    src = fun.generate(f"{fun.name()}_bench.c", {"with_header": False})
    src = Path(src)
    target = Path(workdir) / src.name
    shutil.move(str(src), target)
    so = target.with_suffix(".so")
    import subprocess

    subprocess.run(["gcc", "-O2", "-fPIC", "-shared", str(target), "-o", str(so)], check=True)
    return ca.external(fun.name(), str(so))


def main():
    builds = []
    for _ in range(5):
        robot = load_robot("vision60")
        t0 = time.perf_counter()
        _ = robot.functions
        builds.append(time.perf_counter() - t0)
    robot = load_robot("vision60")
    f = robot.functions
    rng = np.random.default_rng(0)
    q = robot.q_nominal + rng.normal(0, 0.2, robot.nq)
    dq = rng.normal(0, 1, robot.nq)
    model, data = robot.model, robot.model.createData()
    rows = [("build all Functions (Vision 60)", statistics.median(builds), None)]
    t_pin = per_call(lambda: (pin.crba(model, data, q), pin.nonLinearEffects(model, data, q, dq)))
    rows.append(("Pinocchio crba + nonLinearEffects", t_pin, 1.0))
    t_vm = per_call(lambda: (f["mass_matrix"](q), f["bias"](q, dq)))
    rows.append(("CasADi SX VM  D + H (Python call)", t_vm, t_vm / t_pin))
    # the same evaluation without Python-call overhead: one Function, numeric buffers
    qs, dqs = ca.SX.sym("q", 18), ca.SX.sym("dq", 18)
    both = ca.Function("DH", [qs, dqs], [f["mass_matrix"](qs), f["bias"](qs, dqs)])
    t_both = per_call(lambda: both(q, dq))
    rows.append(("CasADi SX VM  D + H (one Function)", t_both, t_both / t_pin))
    if shutil.which("gcc"):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            ext = compiled(both, tmp)
            t_c = time.perf_counter() - t0
            t_ext = per_call(lambda: ext(q, dq))
            rows.append(("compile D + H to C (gcc -O2)", t_c, None))
            rows.append(("compiled C    D + H (one Function)", t_ext, t_ext / t_pin))
            # raw C-call time: evaluate many states in one call (map) to remove Python overhead
            k = 200
            ext_map = ext.map(k)
            qk, dqk = np.tile(q[:, None], k), np.tile(dq[:, None], k)
            t_map = per_call(lambda: ext_map(qk, dqk), n=20) / k
            rows.append((f"compiled C    D + H (map over {k}, per state)", t_map, t_map / t_pin))
    else:
        rows.append(("compiled C (no C compiler found)", float("nan"), None))
    print(f"{'what':<48} {'median time':>14} {'x Pinocchio':>12}")
    for name, t, ratio in rows:
        unit = f"{t * 1e3:10.3f} ms" if t > 1e-3 else f"{t * 1e6:10.2f} us"
        print(f"{name:<48} {unit:>14} {'' if ratio is None else f'{ratio:12.2f}'}")


if __name__ == "__main__":
    main()
