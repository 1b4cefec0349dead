"""``quadhzd analyze`` and ``quadhzd stabilize``: parse arguments, call :func:`quadhzd.analyze`
and :func:`quadhzd.stabilize`, print.  Hook with ``register(subparsers)``.

Exit codes: 0 (analysis done, stabilized, or already stable with xi = 0, and the nonlinear
check converged), 1 (the BMI iteration budget ran out, or the nonlinear closed loop did not
converge: nothing that claims stability is written), 2 (bad input, raised as
:class:`quadhzd.errors.QuadhzdError` and printed by the main CLI).
"""

from __future__ import annotations

from ..errors import QuadhzdError
from ..io.paths import check_distinct
from .common import (
    MAX_GAIN,
    OK,
    check_out,
    count,
    err,
    gait_and_robot,
    number,
    positive_int,
    print_json,
    progress,
)

LAWS = ["io", "vc", "vc+ff", "pd"]


# ------------------------------------------------------------------------------ analyze
def measured_line(res):
    """The MuJoCo measurement of ``analyze --measure`` beside the predicted spectral radius."""
    m = res.measured
    c = m.contraction
    head = f"measured in MuJoCo ({res.law}, {m.push:g} N s shove): "
    if m.fell or c != c:
        return head + ("no contraction factor (" + (f"the {m.fell} run fell" if m.fell else
                                                     "too few half cycles") + ")")
    return head + (f"the error shrinks by {c:.3f} per half cycle over {len(m.errors)} half cycles; "
                   f"predicted |lambda_max| {res.rho:.3f} (difference {c - res.rho:+.3f})")


def cmd_analyze(args):
    from .. import api  # the public API: loaded by the commands that call it (fast --help)

    if args.measure is not None and (args.epsilon is not None or args.nominal):
        raise QuadhzdError("--measure mujoco: measures the file's own controller as playback "
                           "runs it; not with --epsilon or --nominal")
    options = api.AnalyzeOptions(law=args.law, epsilon=args.epsilon, liftoff=args.liftoff,
                                 nominal=args.nominal, fd=args.fd, measure=args.measure,
                                 measure_push=args.measure_push)
    gait, robot = gait_and_robot(args.gait)
    res = api.analyze(gait, robot, options=options,
                      callbacks=progress(quiet=args.quiet or args.json))
    if args.json:
        doc = res.analysis.as_dict()
        if res.measured is not None:
            doc["measured"] = res.measured.as_dict()
        print_json(doc)
        return OK
    for line in res.analysis.lines():
        print(line)
    if res.measured is not None:
        print(measured_line(res))
    if args.all:
        for e in res.eigenvalues:  # largest modulus first
            print(f"  {e.real:+.6f} {e.imag:+.6f}i  |{abs(e):.6f}|")
    return OK


# ------------------------------------------------------------------------------ stabilize
def check_law_flags(args):
    """The io law's search options belong to it (``--max-iter`` to vc+ff's BMI too)."""
    if args.law == "io":
        return
    given = [flag for flag, on in (("--epsilon", args.epsilon is not None),
                                   ("--structure", args.structure != "body+leg"),
                                   ("--liftoff", args.liftoff != "force"),
                                   ("--max-iter", args.max_iter != 20 and args.law != "vc+ff")) if on]
    if given:
        raise QuadhzdError(f"--law {args.law}: {', '.join(given)} belong to the io law's gain "
                           f"scan and BMI, which --law {args.law} does not run")


def stabilize_options(args):
    """The :class:`quadhzd.StabilizeOptions` of the flags, every output checked before any work
    (the default output: ``<stem>_stable.npz`` in the current folder)."""
    from .. import api  # the public API: loaded by the commands that call it (fast --help)
    from ..playback.validate import default_mode  # the playback package (CasADi, Pinocchio, SciPy)
    from ..stability.gait_stability import default_output  # the stability layer (cvxpy)

    inputs = [args.gait]
    output = check_out(args, args.output or default_output(args.gait), "-o/--output", inputs,
                       explicit=args.output is not None)
    failed = None if args.save_failed is None else check_out(args, args.save_failed, "--save-failed", inputs)
    check_distinct([("--save-failed", failed), ("-o/--output", output)])
    check_law_flags(args)
    return api.StabilizeOptions(
        target=args.target, max_iter=args.max_iter, law=args.law, epsilon=args.epsilon,
        liftoff=args.liftoff, structure=args.structure, check_steps=args.check_steps,
        region=not args.no_region, region_directions=args.region_directions, workers=args.workers,
        plot_dir=args.plot, validate=args.validate or default_mode(),
        validate_seconds=args.validate_seconds, allow_worse=args.allow_worse, output=output,
        save_failed=failed, robust=robust_families(args))


def robust_families(args):
    """``--robust [--disturbances push,ground]``: the input families of the robust BMI."""
    if not args.robust:
        if args.disturbances is not None:
            raise QuadhzdError("--disturbances: only with --robust")
        return ()
    if args.law != "vc+ff":
        raise QuadhzdError(f"--robust: the robust BMI is built for --law vc+ff, not --law {args.law}")
    names = tuple(n.strip() for n in (args.disturbances or "push,ground").split(",") if n.strip())
    bad = [n for n in names if n not in ("push", "ground")]
    if bad or not names:
        raise QuadhzdError(f"--disturbances: expected a comma-separated list of push, ground, "
                           f"got {args.disturbances!r}")
    return names


def failure_line(args, res):
    """Why nothing that claims stability was written (None: it was)."""
    rep = res.report
    if rep.status == "failed":
        return (f"quadhzd: stabilization failed: best spectral radius {rep.rho_after:.5f} "
                f"(target {args.target}); no stable gait file written")
    if rep.status == "not_converged":
        return (f"quadhzd: spectral radius {rep.rho_after:.5f} < {args.target}, but the nonlinear "
                f"closed loop did not converge from every push; no stable gait file written")
    if rep.status == "not_physical":
        return (f"quadhzd: the {args.law} law's orbit in the rigid model is not physical (its "
                f"stance feet pull on the ground or slip); no stable gait file written")
    if rep.status == "worse_in_physics":
        a, b = rep.physics.score()
        return (f"quadhzd: the stabilized controller measures less robust in MuJoCo than its input "
                f"({'scenarios survived' if rep.physics.mode == 'quick' else 'families worse/better'}"
                f" {a} vs {b}); no stable gait file written (--allow-worse writes it)")
    return None


def cmd_stabilize(args):
    from .. import api  # the public API: loaded by the commands that call it (fast --help)

    options = stabilize_options(args)
    gait, robot = gait_and_robot(args.gait)  # bad file -> exit 2 before any computation
    say = err if args.json else print  # with --json, stdout carries the one JSON object only
    res = api.stabilize(gait, robot, options=options, callbacks=progress(say))
    if args.json:
        print_json(res.report.as_dict())
    line = failure_line(args, res)
    if line is not None:
        err(line)
    for p in res.plots:
        say(f"wrote {p}")
    return res.report.exit_code


# ------------------------------------------------------------------------------ parsers
def register_analyze(subparsers):
    p = subparsers.add_parser("analyze", help="Poincare fixed point and spectrum of a gait's "
                                              "closed loop")
    p.add_argument("gait", help="gait file (.npz)")
    p.add_argument("--measure", choices=["mujoco"], default=None,
                   help="also measure the contraction per half cycle in MuJoCo after a small shove "
                        "(two runs under the same law, compared half cycle by half cycle; see "
                        "quadhzd.playback.measure) and print it beside the spectral radius")
    p.add_argument("--measure-push", dest="measure_push", type=number(0, 100, above=True),
                   default=2.0, help="the shove of --measure [N s] (default 2)")
    p.add_argument("--law", choices=LAWS, default=None,
                   help="feedback law: io (IO linearization), vc (PD on the file's outputs, "
                        "contact switching), vc+ff (vc plus the designed torques) or pd (eq. 9 "
                        "on the joints, time switching), as "
                        "playback runs them (default: the law of the file's controller, else io)")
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


def register_stabilize(subparsers):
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
    p.add_argument("--check-steps", dest="check_steps", type=positive_int, default=20,
                   help="half cycles of the nonlinear check from 0.1%% and 1%% pushes "
                        "(default 20)")
    p.add_argument("--no-region", dest="no_region", action="store_true",
                   help="skip the region-of-attraction estimate")
    p.add_argument("--region-directions", dest="region_directions", type=positive_int,
                   default=3, help="random push directions of the region estimate (default 3)")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="processes for the check runs and the region's directions (default: one "
                        "per usable core, at most one per run; 1: none)")
    p.add_argument("--plot", metavar="DIR",
                   help="save phase portraits of the check runs and the convergence plot (PNG) "
                        "in DIR")
    p.add_argument("--law", choices=LAWS, default="io",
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
    p.add_argument("--robust", action="store_true",
                   help="vc+ff: once the rate is below the target, lower the l2 gain bound from "
                        "the disturbances to the section state at that rate (the report and the "
                        "file hold the bound before and after)")
    p.add_argument("--disturbances", default=None, metavar="LIST",
                   help="with --robust: the disturbance inputs, a comma-separated list of push "
                        "(a 10 N s base impulse, forward and lateral) and ground (1 cm higher "
                        "ground at each touchdown); default push,ground")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (status, rho, epsilon, checks, region, physics, output)")
    p.set_defaults(func=cmd_stabilize)


def register(subparsers):
    register_analyze(subparsers)
    register_stabilize(subparsers)
