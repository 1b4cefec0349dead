"""Benchmark of the stability layer on a Vision 60 trot (issue 5).

Times (at the gait's own IO gain, no gain scan; ``bench_stable_gaits.py`` runs the whole
``stabilize`` per gait): closed-loop field evaluation (numeric IFT path vs the CasADi MX ``ca.solve``
Function), the fixed point (Newton), one Jacobian by the variational equations and by
central finite differences (with their agreement), one sensitivity dA/dxi, each LMI step of
the BMI loop and the whole stabilization.

    python benchmarks/bench_stabilize.py [GAIT.npz] [--max-iter N] [--target R] [--no-bmi]

Default gait: ``gaits/vision60_trot.npz`` if it exists, else ``tests/data/vision60_trot_n5.npz``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from quadhzd.stability.analysis import analyze, format_spectrum
from quadhzd.stability.core import hybrid_flow as hf
from quadhzd.stability.gait_stability import stabilize
from quadhzd.stability.poincare import casadi_field

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None):
    ap = argparse.ArgumentParser()
    default = ROOT / "gaits" / "vision60_trot.npz"
    if not default.exists():
        default = ROOT / "tests" / "data" / "vision60_trot_n5.npz"
    ap.add_argument("gait", nargs="?", default=str(default))
    ap.add_argument("--max-iter", type=int, default=20)
    ap.add_argument("--target", type=float, default=0.9)
    ap.add_argument("--no-bmi", action="store_true")
    ap.add_argument("--plot", help="folder for the convergence figures")
    args = ap.parse_args(argv)
    rows = []

    def row(name, seconds, note=""):
        rows.append((name, seconds, note))
        print(f"{name:<42} {seconds:9.3f} s  {note}")

    t0 = time.perf_counter()
    an = analyze(args.gait)
    rp = an.model
    print("\n".join(an.lines()))
    row("fixed point (Newton, rtol 1e-12)", an.times["fixed_point"],
        f"{an.residual_before:.2e} -> {an.residual_after:.2e}, {an.newton_iterations} it")
    row("Jacobian, variational (rtol 1e-10)", an.times["jacobian_variational"],
        f"rho {an.rho:.5f}")
    t = time.perf_counter()
    A_fd = rp.reduce(hf.jacobian_fd(rp.phases(None), an.x_star, h=1e-5, rtol=1e-12, atol=1e-12))
    t_fd = time.perf_counter() - t
    rho_fd = float(np.max(np.abs(np.linalg.eigvals(A_fd))))
    err = float(np.linalg.norm(an.A - A_fd) / np.linalg.norm(A_fd))
    row("Jacobian, central FD (72 flows, rtol 1e-12)", t_fd,
        f"rho {rho_fd:.5f}, |A_var - A_fd|/|A_fd| = {err:.2e}")

    # field evaluation speed
    x = an.x_star
    ev = rp._evaluator(0, None)
    des = rp._bezier_desired(0)
    H0 = rp.field.default_H0(0)
    n_ev = 300
    t = time.perf_counter()
    for i in range(n_ev):
        b, bd, bdd = des(1e-4 * i)
        rp.field.eval(0, x, H0, b, bd, bdd, jac=True)
    row("field f + df/dx, numeric IFT (per call)", (time.perf_counter() - t) / n_ev)
    mx = casadi_field(rp.robot, rp.cycle, 0, rp.eps)
    t = time.perf_counter()
    for i in range(n_ev // 3):
        mx(x, H0, *des(1e-4 * i))
    row("field f + df/dx, CasADi MX ca.solve (per call)", (time.perf_counter() - t) / (n_ev // 3))
    del ev

    t = time.perf_counter()
    rp.set_orbit(an.x_star)
    row("orbit recording", time.perf_counter() - t)
    p = rp.xi_structure.size
    t = time.perf_counter()
    rp.eval_xi(an.x_star, np.zeros(p), sensitivities=True)
    row(f"A and dA/dxi (p = {p}), one sensitivity", time.perf_counter() - t)
    t = time.perf_counter()
    rp.eval_xi(an.x_star, np.zeros(p), sensitivities=False)
    row("A only at a trial xi", time.perf_counter() - t)
    if not args.no_bmi:
        out = Path("/tmp") / (Path(args.gait).stem + "_bench_stable.npz")
        rep = stabilize(args.gait, target=args.target, max_iter=args.max_iter, analysis=an,
                        output=out, record=args.plot is not None, log=print, epsilons=(), region=False)
        if args.plot is not None and rep.checks:
            from quadhzd.io.gaitfile import Gait
            from quadhzd.viz.plots import convergence_plots

            convergence_plots(Gait.load(args.gait), rep.checks, args.plot, 20)
        for e in (rep.bmi.log if rep.bmi is not None else []):
            row(f"BMI iteration {e['iter']} (LMI/SDP solves {e['n_lmi']})", e["wall_time"],
                f"LMI {e['solve_time']:.2f} s, rho {e['rho']:.4f} -> {e['rho_true']:.4f} "
                f"({'acc' if e['accepted'] else 'rej'})")
        row("nonlinear check (2 runs x 20 half cycles)", rep.times.get("check", 0.0),
            "; ".join(f"{100 * r.push:g} %: {r.errors[0]:.1e} -> {r.errors[-1]:.1e}"
                      for r in rep.checks))
        row("whole stabilization (BMI loop)", rep.times.get("bmi", 0.0),
            f"{rep.status}: rho {rep.rho_before:.4f} -> {rep.rho_after:.4f} in "
            f"{rep.iterations} it; {format_spectrum(rep.eig_after, 5)}")
    row("total", time.perf_counter() - t0)
    print("\n| piece | time [s] | note |\n|---|---|---|")
    for name, s, note in rows:
        print(f"| {name} | {s:.3f} | {note} |")


if __name__ == "__main__":
    main()
