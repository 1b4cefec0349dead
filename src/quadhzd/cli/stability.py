"""``quadhzd analyze`` and ``quadhzd stabilize``: parse arguments, call
:mod:`quadhzd.stability.gait_stability`, print.  Hook with ``register(subparsers)``.

Exit codes: 0 (analysis done, stabilized, or already stable with xi = 0, and the nonlinear
check converged), 1 (the BMI iteration budget ran out, or the nonlinear closed loop did not
converge: nothing that claims stability is written), 2 (bad input, raised as
:class:`quadhzd.errors.QuadhzdError` and printed by the main CLI).
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import QuadhzdError
from ..io.numbers import strict_dumps


def _load(path):
    from ..stability.gait_stability import load_gait

    return load_gait(path)[0]


def _err(message):
    print(message, file=sys.stderr)


def cmd_analyze(args):
    from ..stability.gait_stability import analyze

    gait = _load(args.gait)
    quiet = args.quiet or args.json
    if args.measure == "mujoco":
        from ..playback.validate import require_mujoco

        require_mujoco("--measure mujoco")  # before the work
        if args.epsilon is not None or args.nominal:
            raise QuadhzdError("--measure mujoco: measures the file's own controller as playback "
                               "runs it; not with --epsilon or --nominal")
    res = analyze(gait, law=args.law, epsilon=args.epsilon, liftoff=args.liftoff, fd=args.fd,
                  nominal=args.nominal, log=None if quiet else print)
    measured = None
    if args.measure == "mujoco":
        from ..model.robot import load_robot
        from ..playback.measure import measure_contraction

        measured = measure_contraction(gait, load_robot(gait.robot), res.law,
                                       push=args.measure_push)
    if args.json:
        doc = res.as_dict()
        if measured is not None:
            doc["measured"] = measured.as_dict()
        print(strict_dumps(doc))
        return 0
    for line in res.lines():
        print(line)
    if measured is not None:
        c = measured.contraction
        if measured.fell or c != c:
            print(f"measured in MuJoCo ({res.law}, {measured.push:g} N s shove): no contraction "
                  f"factor ({'the ' + measured.fell + ' run fell' if measured.fell else 'too few half cycles'})")
        else:
            print(f"measured in MuJoCo ({res.law}, {measured.push:g} N s shove): the error shrinks "
                  f"by {c:.3f} per half cycle over {len(measured.errors)} half cycles; "
                  f"predicted |lambda_max| {res.rho:.3f} (difference {c - res.rho:+.3f})")
    if args.all:
        import numpy as np

        for e in res.eig[np.argsort(-np.abs(res.eig))]:
            print(f"  {e.real:+.6f} {e.imag:+.6f}i  |{abs(e):.6f}|")
    return 0


def cmd_stabilize(args):
    from ..io.paths import check_distinct
    from ..playback.validate import default_mode, physics_for
    from ..stability.gait_stability import default_output, stabilize
    from .app import check_dir, check_out

    inputs = [args.gait]  # every output checked before any work
    output = check_out(args, args.output or default_output(args.gait), "-o/--output", inputs,
                       explicit=args.output is not None)
    failed = None if args.save_failed is None else check_out(args, args.save_failed, "--save-failed", inputs)
    check_distinct([("--save-failed", failed), ("-o/--output", output)])
    if args.plot is not None:
        if not Path(args.plot).is_dir():
            raise QuadhzdError(f"--plot: folder {args.plot} does not exist")
        check_dir(args, args.plot, "--plot", inputs)
    if args.law != "io":
        given = [flag for flag, on in (("--epsilon", args.epsilon is not None),
                                       ("--structure", args.structure != "body+leg"),
                                       ("--liftoff", args.liftoff != "force"),
                                       ("--max-iter", args.max_iter != 20
                                        and args.law != "vc+ff")) if on]
        if given:
            raise QuadhzdError(f"--law {args.law}: {', '.join(given)} belong to the io law's gain "
                               f"scan and BMI, which --law {args.law} does not run")
    g = _load(args.gait)  # bad file -> exit 2 before any computation
    rep = stabilize(args.gait, target=args.target, max_iter=args.max_iter, epsilon=args.epsilon,
                    output=output, record=args.plot is not None, liftoff=args.liftoff,
                    structure=args.structure, log=_err if args.json else print,
                    check_steps=args.check_steps, region=not args.no_region,
                    region_directions=args.region_directions, save_failed=failed,
                    workers=args.workers,
                    physics=physics_for(args.validate or default_mode(), args.validate_seconds),
                    allow_worse=args.allow_worse, law=args.law)
    if args.plot is not None and rep.checks:
        from ..viz.plots import convergence_plots

        rep.plots = convergence_plots(g, rep.checks, args.plot, args.check_steps)
    if args.json:
        print(strict_dumps(rep.as_dict()))
    if rep.status == "failed":
        _err(f"quadhzd: stabilization failed: best spectral radius {rep.rho_after:.5f} "
             f"(target {args.target}); no stable gait file written")
    elif rep.status == "not_converged":
        _err(f"quadhzd: spectral radius {rep.rho_after:.5f} < {args.target}, but the nonlinear "
             f"closed loop did not converge from every push; no stable gait file written")
    elif rep.status == "not_physical":
        _err(f"quadhzd: the {args.law} law's orbit in the rigid model is not physical (its "
             f"stance feet pull on the ground or slip); no stable gait file written")
    elif rep.status == "worse_in_physics":
        a, b = rep.physics.score()
        _err(f"quadhzd: the stabilized controller measures less robust in MuJoCo than its input "
             f"({'scenarios survived' if rep.physics.mode == 'quick' else 'families worse/better'}"
             f" {a} vs {b}); no stable gait file written (--allow-worse writes it)")
    for p in rep.plots:
        (_err if args.json else print)(f"wrote {p}")
    return rep.exit_code


def _positive_int(text):
    import argparse

    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if not 1 <= v <= MAX_COUNT:
        raise argparse.ArgumentTypeError(f"expected a positive integer <= {MAX_COUNT}, got {text!r}")
    return v


MAX_COUNT = 10000  # half cycles, directions, workers: far above any real use


def register(subparsers):
    from .app import MAX_GAIN, count, number

    p = subparsers.add_parser("analyze", help="Poincare fixed point and spectrum of a gait's "
                                              "closed loop")
    p.add_argument("gait", help="gait file (.npz)")
    p.add_argument("--measure", choices=["mujoco"], default=None,
                   help="also measure the contraction per half cycle in MuJoCo after a small shove "
                        "(two runs under the same law, compared half cycle by half cycle; see "
                        "quadhzd.playback.measure) and print it beside the spectral radius")
    p.add_argument("--measure-push", dest="measure_push", type=number(0, 100, above=True),
                   default=2.0, help="the shove of --measure [N s] (default 2)")
    p.add_argument("--law", choices=["io", "vc", "vc+ff", "pd"], default=None,
                   help="feedback law: io (IO linearization), vc (PD on the file's outputs, "
                        "contact switching), vc+ff (vc plus the designed torques) or pd (eq. 10 "
                        "on the joints, time switching), as "
                        "playback runs them (default: the file's meta law, else io)")
    p.add_argument("--epsilon", type=number(0, MAX_GAIN, above=True),
                   help="IO controller gain (default: the gait's; io only)")
    p.add_argument("--liftoff", choices=["force", "time"], default=None,
                   help="lift-off guard of io: the lifting foot's normal force reaching 0 "
                        "(default, the hybrid model's guard) or the designed duration "
                        "(time-triggered)")
    p.add_argument("--nominal", action="store_true",
                   help="analyze the Bezier outputs even if the file stores stabilized ones")
    p.add_argument("--fd", action="store_true",
                   help="also compute the Jacobian by central finite differences")
    p.add_argument("--all", action="store_true", help="print every eigenvalue")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (law, rho, eigenvalues, controller, liftoff, ...)")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_analyze)
    p = subparsers.add_parser("stabilize", help="iterative BMI stabilization of a gait, checked "
                                                "in the nonlinear closed loop")
    p.add_argument("gait", help="gait file (.npz)")
    p.add_argument("--target", type=number(0, 1, above=True), default=0.9,
                   help="spectral radius to reach (default 0.9)")
    p.add_argument("--max-iter", dest="max_iter", type=count(0, 1000), default=20,
                   help="BMI iterations (default 20)")
    p.add_argument("--epsilon", type=number(0, MAX_GAIN, above=True),
                   help="IO controller gain (default: of 10, 20, 40, 70, 100 and the gait's "
                        "own, tried from the largest down until one misses the target after "
                        "one met it, the smallest that meets it, else the most stable)")
    p.add_argument("--liftoff", choices=["force", "time"], default="force",
                   help="lift-off guard (default force; see analyze --help)")
    p.add_argument("--structure", choices=["body+leg", "body"], default="body+leg",
                   help="H0(xi) structure: outputs mix in pitch, roll (+ the other joints of "
                        "the leg)")
    p.add_argument("-o", "--output", help="output gait file (default <name>_stable.npz in the current "
                                          "folder; an existing one only with --force)")
    p.add_argument("--force", action="store_true", help="replace the default output if it exists")
    p.add_argument("--save-failed", dest="save_failed", metavar="FILE",
                   help="if the check fails, write the controller here anyway (its metadata "
                        "says it did not converge)")
    p.add_argument("--check-steps", dest="check_steps", type=_positive_int, default=20,
                   help="half cycles of the nonlinear check from 0.1%% and 1%% pushes "
                        "(default 20)")
    p.add_argument("--no-region", dest="no_region", action="store_true",
                   help="skip the region-of-attraction estimate")
    p.add_argument("--region-directions", dest="region_directions", type=_positive_int,
                   default=3, help="random push directions of the region estimate (default 3)")
    p.add_argument("--workers", type=_positive_int, default=None,
                   help="processes for the check runs and the region's directions (default: one "
                        "per usable core, at most one per run; 1: none)")
    p.add_argument("--plot", metavar="DIR",
                   help="save phase portraits of the check runs and the convergence plot (PNG) "
                        "in DIR")
    p.add_argument("--law", choices=["io", "vc", "vc+ff", "pd"], default="io",
                   help="the law to certify: io (gain scan and BMI, default), or vc / vc+ff (the "
                        "PD on the outputs that playback runs, without or with the designed "
                        "torques, with its contact switching: its own fixed point, spectrum and "
                        "check runs; vc+ff runs a BMI on pitch and roll in its outputs when it "
                        "misses the target, vc has none); the file records it and "
                        "simulate, playback and robustness then run it")
    p.add_argument("--validate", choices=["quick", "margins", "none"], default=None,
                   help="play the input and the result side by side in MuJoCo under the result's "
                        "law before writing: quick (default when MuJoCo is installed) a fixed "
                        "set of 7 scenarios, margins the full bisection of robustness --margins, "
                        "none nothing (and no robustness claimed)")
    p.add_argument("--validate-seconds", dest="validate_seconds",
                   type=number(0, 3600, above=True), default=None,
                   help="length of every validation run (default 10)")
    p.add_argument("--allow-worse", dest="allow_worse", action="store_true",
                   help="write the result even if it measures less robust in MuJoCo than its input")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (status, rho, epsilon, checks, region, physics, output)")
    p.set_defaults(func=cmd_stabilize)
