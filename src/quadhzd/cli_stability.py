"""``quadhzd analyze`` and ``quadhzd stabilize``: parse arguments, call
:mod:`quadhzd.stability.gait_stability`, print.  Hook with ``register(subparsers)``.

Exit codes: 0 (analysis done, stabilized, or already stable), 1 (the BMI iteration budget ran
out: the best spectral radius is printed and nothing is written), 2 (bad input, raised as
:class:`quadhzd.errors.QuadhzdError` and printed by the main CLI).
"""

from __future__ import annotations

import sys


def _load(path):
    from .stability.gait_stability import load_gait

    return load_gait(path)[0]


def cmd_analyze(args):
    from .stability.gait_stability import analyze

    gait = _load(args.gait)
    res = analyze(gait, epsilon=args.epsilon, liftoff=args.liftoff, fd=args.fd,
                  log=None if args.quiet else print)
    for line in res.lines():
        print(line)
    if args.all:
        import numpy as np

        for e in res.eig[np.argsort(-np.abs(res.eig))]:
            print(f"  {e.real:+.6f} {e.imag:+.6f}i  |{abs(e):.6f}|")
    return 0


def cmd_stabilize(args):
    from .stability.gait_stability import stabilize

    if args.epsilon is not None and not args.epsilon > 0:
        from .errors import QuadhzdError

        raise QuadhzdError(f"--epsilon: must be > 0, got {args.epsilon}")
    _load(args.gait)  # bad file -> exit 2 before any computation
    rep = stabilize(args.gait, target=args.target, max_iter=args.max_iter, epsilon=args.epsilon,
                    output=args.output, plot_dir=args.plot, liftoff=args.liftoff,
                    structure=args.structure, log=print, engine=args.plot_engine)
    if rep.status == "failed":
        print(f"quadhzd: stabilization failed: best spectral radius {rep.rho_after:.5f} "
              f"(target {args.target}); no gait file written", file=sys.stderr)
    for p in rep.plots:
        print(f"wrote {p}")
    return rep.exit_code


def register(subparsers):
    p = subparsers.add_parser("analyze", help="Poincare fixed point and spectrum of a gait")
    p.add_argument("gait", help="gait file (.npz)")
    p.add_argument("--epsilon", type=float, help="IO controller gain (default: the gait's)")
    p.add_argument("--liftoff", choices=["force", "time", "sim"], default="sim",
                   help="lift-off guard: the simulator's rule min(force, duration) (default), "
                        "normal force reaching 0, or nominal duration")
    p.add_argument("--fd", action="store_true",
                   help="also compute the Jacobian by central finite differences")
    p.add_argument("--all", action="store_true", help="print every eigenvalue")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_analyze)
    p = subparsers.add_parser("stabilize", help="iterative BMI stabilization of a gait")
    p.add_argument("gait", help="gait file (.npz)")
    p.add_argument("--target", type=float, default=0.9,
                   help="spectral radius to reach (default 0.9)")
    p.add_argument("--max-iter", dest="max_iter", type=int, default=20,
                   help="BMI iterations (default 20)")
    p.add_argument("--epsilon", type=float, help="IO controller gain (default: the gait's)")
    p.add_argument("--liftoff", choices=["force", "time", "sim"], default="sim",
                   help="lift-off guard (default sim; see analyze --help)")
    p.add_argument("--structure", choices=["body+leg", "body"], default="body+leg",
                   help="H0(xi) structure: outputs mix in pitch, roll (+ the other joints of "
                        "the leg)")
    p.add_argument("-o", "--output", help="output gait file (default <name>_stable.npz)")
    p.add_argument("--plot", metavar="DIR",
                   help="simulate 50 half cycles from a 1%% perturbation and save phase "
                        "portraits (PNG) in DIR")
    p.add_argument("--plot-engine", dest="plot_engine", choices=["auto", "map", "sim"], default="auto",
                   help="convergence runs: quadhzd.sim.simulate or the analysed hybrid map "
                        "(auto: the simulator with --liftoff sim, else the map)")
    p.set_defaults(func=cmd_stabilize)
