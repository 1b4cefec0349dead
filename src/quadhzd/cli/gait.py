"""``quadhzd optimize``, ``quadhzd info`` and ``quadhzd cycle show``: design a gait
(:func:`quadhzd.optimize`, or with ``--stable`` :func:`quadhzd.optimize_stable`), summarize a
gait file, print a gait cycle.  Hook with ``register(subparsers)``.

Exit codes of optimize: 0 a gait written, 1 the solve (or, with ``--stable``, every design
round) failed: no gait file written (``--save-failed`` writes the last iterate), 2 bad input.
"""

from __future__ import annotations

import re
import sys

from .. import Gait
from ..errors import QuadhzdError
from ..io.paths import check_distinct
from .common import FAILED, OK, check_out, err, group, is_file_input, number, print_json, progress
from .runtime import check_interrupt

STABLE_TARGET = 0.9  # --stable's default --target


# ------------------------------------------------------------------------------ optimize
def durations_option(text, cycle):
    """``--durations T1,T2,...``: one duration [s] per domain of ``cycle`` (None when not given)."""
    if text is None:
        return None
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise QuadhzdError(f"--durations: expected comma-separated seconds (e.g. 0.15,0.05), "
                           f"got '{text}'") from None
    if not all(v > 0 for v in values):
        raise QuadhzdError(f"--durations: every duration must be > 0 s, got '{text}'")
    if len(values) != len(cycle.domains):
        raise QuadhzdError(f"--durations: cycle {cycle.name} has {len(cycle.domains)} domains, "
                           f"got {len(values)} durations")
    return values


def problem_options(args, cycle):
    """``(ProblemOptions, SolverOptions)`` of the flags; bad values fail here, before the robot
    loads (the options validate on construction and main() names the flag of the field)."""
    from .. import ProblemOptions, SolverOptions  # the optimizer (CasADi): only when optimize runs

    kw = {k: getattr(args, k) for k in ("speed", "nodes", "mu", "transcription", "clearance",
                                        "max_tilt", "min_normal_force", "strike_speed")
          if getattr(args, k) is not None}
    durations = durations_option(args.durations, cycle)
    if durations is not None:
        kw["durations"] = durations
    if args.fixed_durations:
        kw["duration_range"] = None
    skw = {} if args.max_iter is None else {"max_iter": args.max_iter}
    if args.direct:
        skw["open_loop_first"] = False
    if args.open_loop_first:
        skw["open_loop_first"] = True
    if args.no_compile:
        skw["compile"] = "never"
    if args.solver is not None:
        skw["solver"] = args.solver
    return ProblemOptions(**kw), SolverOptions(**skw)


def check_stable_flags(args):
    """``--target`` and ``--stable-rounds`` belong to ``--stable``; the rounds are checked as
    :func:`quadhzd.optimize_stable` will, before any work."""
    if not args.stable:
        for flag, value in (("--target", args.target), ("--stable-rounds", args.stable_rounds)):
            if value is not None:
                raise QuadhzdError(f"{flag}: only with --stable")
        return
    from ..stability.design import MARGIN_SCHEDULE  # the stability layer (cvxpy): only with --stable

    n = len(MARGIN_SCHEDULE)
    if args.stable_rounds is not None and not 0 <= args.stable_rounds <= n:
        raise QuadhzdError(f"--stable-rounds: expected an integer from 0 to {n} (re-solves with the "
                           f"margins of MARGIN_SCHEDULE), got {args.stable_rounds!r}")


def optimize_outputs(args, robot_name):
    """The files optimize may write, checked before any work: (gait, stable gait or None,
    --save-failed or None).  The default gait file is ``./<robot>_<gait>.npz`` in the current
    folder (never a shipped gait under ``gaits/``); ``robot_name`` None checks only the paths
    named on the command line (before the robot is loaded)."""
    inputs = [args.cycle, is_file_input(args.robot), args.warm_start]
    explicit = args.output is not None
    if not explicit and robot_name is None:
        out = None
    else:
        out = check_out(args, args.output or f"{robot_name}_{args.gait_name}.npz", "-o/--output",
                        inputs, explicit=explicit)
    stable = None
    if args.stable and out is not None:
        stable = check_out(args, out.with_name(out.stem + "_stable.npz"), "-o/--output (its _stable.npz)",
                           inputs, explicit=False, nameable=False)
    failed = None
    if args.save_failed:
        failed = check_out(args, args.save_failed, "--save-failed", inputs)
    check_distinct([("--save-failed", failed), ("-o/--output", out), ("the stable gait file", stable)])
    return out, stable, failed


def warm_start(path, cycle):
    """The gait of ``--warm-start``: a stored gait of the same cycle (its domains in the same
    order), checked before any work."""
    warm = Gait.load(path)
    domains = [d.name for d in warm.cycle.domains]
    if warm.gait != cycle.name or domains != [d.name for d in cycle.domains]:
        raise QuadhzdError(f"--warm-start: {path} is a {warm.gait} gait with domains {domains}; expected "
                           f"{cycle.name} with {[d.name for d in cycle.domains]}")
    return warm


def round_line(r):
    """One design round of ``--stable`` (a dict of :attr:`quadhzd.stability.design.StableDesign.rounds`)."""
    m = ", ".join(f"{k} {v:g}" for k, v in r["margins"].items())
    line = f"round {r['round']}: margins {m}; NLP {r['nlp']}; stabilize {r['stabilize']}"
    if "rho_before" in r:
        fmt = lambda v: "nan" if v is None else f"{v:.4f}"  # noqa: E731
        eps = r.get("epsilon")
        line += (f"; rho {fmt(r['rho_before'])} -> {fmt(r['rho_after'])}; epsilon "
                 + ("nan" if eps is None else f"{eps:g}"))
    return line


def solve(args, robot, cycle, options, solver, warm, echo):
    """``(design or None, result, success)``: :func:`quadhzd.optimize`, or with ``--stable``
    :func:`quadhzd.optimize_stable` (``design``: its :class:`~quadhzd.stability.design.StableDesign`).
    Progress with ``echo``; the stages' summaries are printed once, at the end."""
    from .. import api  # the public API: loaded by the commands that call it (fast --help)
    from ..opt.callbacks import StageDone, Verbose  # the optimizer (CasADi): only when optimize runs

    if args.stable:  # the design rounds keep optimize_stable's own signature and events
        from ..stability import design as stable_design  # its function as it is at call time

        target = STABLE_TARGET if args.target is None else args.target
        design = stable_design.optimize_stable(robot, args.gait, options, solver, target=target,
                                               rounds=args.stable_rounds,
                                               callbacks=[] if args.quiet else [Verbose(echo)],
                                               cycle=cycle, warm=warm)
        return design, design.result, design.success
    callbacks = None
    if not args.quiet:
        text = progress(echo)

        def callbacks(p):
            if not isinstance(p.event, StageDone):  # summary_lines prints them after the solve
                text(p)
    result = api.optimize(cycle, robot, options=options, solver=solver, warm=warm,
                          callbacks=callbacks)
    return None, result, result.success


def write_outputs(args, design, result, ok, paths, echo):
    """The files of a finished optimize: the gait (and its stabilized one) on success, else
    the ``--save-failed`` file; returns {key of --json: path}."""
    out, stable_out, failed = paths
    written = {}
    if ok:
        result.gait.save(out)
        written["output"] = str(out)
        echo(f"wrote        {out}")
        if design is not None:
            design.stable.save(stable_out)
            written["stable_output"] = str(stable_out)
            echo(f"wrote        {stable_out} (stabilized: {design.report.status}, spectral radius "
                 f"{design.report.rho_after:.4f}, epsilon {design.report.epsilon:g})")
    elif failed is not None and result is not None:
        result.gait.save(failed)
        written["save_failed"] = str(failed)
        echo(f"wrote the last {'nominal gait (not stabilized)' if design is not None else 'iterate (marked failed)'}"
             f" to {failed}")
    return written


def optimize_json(args, design, result, ok, written):
    """The one object of ``optimize --json``: success, status, files written, the Ipopt
    iterations and the time split the summary prints (None where the solve did not record
    them), and with ``--stable`` the design rounds."""
    doc = {"success": bool(ok), "status": None if result is None else result.status, **written}
    if result is not None:
        sol = result.gait.solve
        doc["iterations"] = sol.iterations
        doc["times"] = {"total": sol.wall_time, "setup": sol.times.get("t_setup"),
                        "function_evals": sol.times.get("t_function"), "solver": sol.times.get("t_ipopt")}
    if design is not None:
        doc["target"] = STABLE_TARGET if args.target is None else args.target
        doc["rounds"] = design.rounds
    return doc


def cmd_optimize(args):
    # the robot (Pinocchio), the hybrid layer and the optimizer (CasADi): only when optimize runs
    from .. import load_robot
    from ..hybrid import builtin_cycle  # the same
    from ..io.cycles import load_cycle  # the same
    from ..opt import summary_lines  # the same

    args.gait = args.gait or "trot"
    cycle = load_cycle(args.cycle) if args.cycle else builtin_cycle(args.gait)
    args.gait_name = re.sub(r"[^A-Za-z0-9_.-]", "_", cycle.name)  # the default output's name
    options, solver = problem_options(args, cycle)
    check_stable_flags(args)
    if args.warm_start and args.open_loop_first:
        raise QuadhzdError("--warm-start: not with --open-loop-first (a warm start replaces the seed "
                           "and the open-loop stage)")
    optimize_outputs(args, None)  # the paths named: checked before loading the robot
    warm = warm_start(args.warm_start, cycle) if args.warm_start else None
    robot = load_robot(args.robot)
    if warm is not None and warm.robot != robot.name:
        raise QuadhzdError(f"--warm-start: {args.warm_start} is a gait of {warm.robot}, not of {robot.name}")
    paths = optimize_outputs(args, robot.name)
    echo = err if args.json else print  # with --json, stdout carries the one JSON object only
    design, result, ok = solve(args, robot, cycle, options, solver, warm, echo)
    check_interrupt()  # Ctrl-C inside Ipopt comes back as a failed solve: exit 130, write nothing
    for line in summary_lines(result) if result is not None else ():
        echo(line)
    for r in design.rounds if design is not None else ():
        echo(round_line(r))
    written = write_outputs(args, design, result, ok, paths, echo)
    if args.json:
        print_json(optimize_json(args, design, result, ok, written))
    if ok:
        return OK
    if design is not None:
        target = STABLE_TARGET if args.target is None else args.target
        print(f"quadhzd: no design round gave a stable gait (target {target}); no gait file written",
              file=sys.stderr)
    else:
        print("quadhzd: optimization failed; no gait file written", file=sys.stderr)
    return FAILED


# ------------------------------------------------------------------------------ info, cycle
def cmd_info(args):
    print(Gait.load(args.file).summary())
    return OK


def cmd_cycle_show(args):
    from ..io.cycles import cycle_from  # the hybrid layer (CasADi, Pinocchio): only when a cycle is shown

    cycle = cycle_from(args.name)
    if args.json:
        print_json(cycle.to_dict())
    else:
        print("\n".join(cycle.describe()))
    return OK


# ------------------------------------------------------------------------------ parsers
def register_optimize(sub):
    from ..hybrid import GAITS  # the hybrid layer (CasADi, Pinocchio): once the parser is built, not on import

    p = sub.add_parser("optimize", help="optimize a periodic HZD gait (walk, amble, trot, pace, bound, "
                                        "gallop, pronk, or a cycle from a JSON file)")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--gait", choices=sorted(GAITS), help="built-in gait (default trot)")
    which.add_argument("--cycle", metavar="FILE.json",
                       help="a gait cycle from a JSON file (the object of `quadhzd cycle show NAME "
                            "--json`, e.g. a built-in one edited): any valid cycle; the seed is "
                            "sketched from its own contact sequence; default durations and speed are "
                            "the built-in gait's when the cycle has a built-in name and as many "
                            "domains, else 0.2 s per domain at 0.3 m/s (set --durations, --speed); "
                            "the gait is named after the cycle")
    p.add_argument("--durations", metavar="T1,T2,...",
                   help="nominal duration [s] of each domain (default per gait)")
    p.add_argument("--robot", default="vision60", help="built-in robot or URDF path (default vision60)")
    p.add_argument("--speed", type=float, help="target mean forward speed [m/s] (default per gait)")
    p.add_argument("--nodes", type=int, help="collocation intervals per domain (default 8)")
    p.add_argument("--mu", type=float, help="friction coefficient (default 0.6)")
    p.add_argument("--clearance", type=float, help="swing-foot apex height [m] (default 0.05)")
    p.add_argument("--max-tilt", dest="max_tilt", type=float,
                   help="bound on the body's |roll|, |pitch|, |yaw| [rad] (default 0.35; a Go2 trot "
                        "presses its pitch against 0.35 and falls in MuJoCo, with 0.1 or 0.2 it walks)")
    p.add_argument("--min-normal-force", dest="min_normal_force", type=float,
                   help="stance normal force floor, a fraction of the weight (default 0.02; a lift-off "
                        "foot's floor ramps to 0)")
    p.add_argument("--strike-speed", dest="strike_speed", type=float,
                   help="the striking foot moves down at least this fast [m/s] (default 0.1)")
    p.add_argument("--transcription", choices=["hermite_simpson", "trapezoidal"])
    p.add_argument("--max-iter", dest="max_iter", type=int, help="solver iterations per stage")
    p.add_argument("--solver", choices=["ipopt", "fatrop"],
                   help="ipopt (the default: Ipopt with MUMPS) or fatrop (FATROP's Riccati recursion on the "
                        "NLP ordered by stages; measured slower and it converges on the smallest grids only, "
                        "docs/results.md)")
    p.add_argument("--fixed-durations", action="store_true", help="keep the domain durations fixed")
    strategy = p.add_mutually_exclusive_group()
    strategy.add_argument("--direct", action="store_true",
                          help="solve the closed-loop problem directly from the built-in seed (the default)")
    p.add_argument("--warm-start", dest="warm_start", metavar="FILE.npz",
                   help="start from a stored gait of the same robot and gait (e.g. a solve at a nearby speed or "
                        "with other nodes: interpolated onto this grid) instead of the built-in seed")
    strategy.add_argument("--open-loop-first", dest="open_loop_first", action="store_true",
                          help="the paper's heuristic: an open-loop solve warm starts the closed-loop one")
    p.add_argument("--no-compile", dest="no_compile", action="store_true",
                   help="keep the derivatives on CasADi's virtual machine (default: compile them to C where a "
                        "compiler is present, once per machine, cached)")
    p.add_argument("-o", "--output", help="gait file to write (default ./<robot>_<gait or cycle "
                                          "name>.npz in the current folder; an existing file there "
                                          "only with --force)")
    p.add_argument("--force", action="store_true",
                   help="replace the default output (or the derived _stable.npz) if it exists")
    p.add_argument("--save-failed", metavar="FILE",
                   help="on failure, write the last iterate here (marked failed); with --stable the last "
                        "solved nominal gait (not stabilized)")
    p.add_argument("--stable", action="store_true",
                   help="then stabilize the gait (quadhzd stabilize) and, if that fails, re-solve with "
                        "stronger margins, warm-started; writes the gait and <stem>_stable.npz next to it")
    p.add_argument("--target", type=number(0, 1, above=True),
                   help="with --stable: spectral radius to reach (default 0.9)")
    p.add_argument("--stable-rounds", dest="stable_rounds", type=int, metavar="K",
                   help="with --stable: re-solves with stronger margins after a failed stabilization "
                        "(0-2, default 2)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (success, status, files written; with --stable the rounds); "
                        "progress on stderr")
    p.add_argument("-q", "--quiet", action="store_true", help="no per-iteration progress")
    p.set_defaults(func=cmd_optimize)


def register(sub):
    from ..hybrid import GAITS  # the hybrid layer (CasADi, Pinocchio): once the parser is built, not on import

    register_optimize(sub)
    p = sub.add_parser("info", help="print a readable summary of a gait file")
    p.add_argument("file")
    p.set_defaults(func=cmd_info)
    csub = group(sub, "cycle", "gait cycles (domains, stance feet, motors, edges)", "cycle_command")
    show = csub.add_parser("show", help="print a cycle: domains (stance, motors off) and edges")
    show.add_argument("name", help=f"built-in cycle ({', '.join(GAITS)}, stand), a cycle JSON file, "
                                   "or a gait file (.npz: its stored cycle)")
    show.add_argument("--json", action="store_true",
                      help="one JSON object (GaitCycle.to_dict; `optimize --cycle` reads it)")
    show.set_defaults(func=cmd_cycle_show)
