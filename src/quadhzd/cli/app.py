"""The ``quadhzd`` command line.  It parses arguments and calls the public API, nothing else.

Exit codes: 0 success, 1 a computation that did not succeed (failed solve, unstable result),
2 bad input (unknown robot or gait, missing or malformed file, bad option): a one-line message
on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys

from .. import __version__
from ..errors import ComputationFailed, OptionsError, QuadhzdError, Terminated
from ..io.numbers import strict_dumps


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, like every other bad-input path
        self.exit(2, f"{self.prog}: error: {message}\n")


def number(low=None, high=None, *, above=False):
    """An argparse type: a finite number >= ``low`` (> ``low`` with ``above``) and <= ``high``;
    anything else (nan, inf, 1e300, -1, text, 401 digits) is refused by the parser with one line
    naming the flag (the rules of :func:`quadhzd.io.numbers.parse_number`)."""
    from ..io.numbers import NumberError, bounds, expectation, parse_number, shown

    expected = expectation(low, high, above=above)

    def parse(text):
        try:
            return parse_number(text, low, high, above=above)
        except NumberError as exc:
            what = expected if exc.syntax else (bounds(low, high, above=above) or "finite")
            raise argparse.ArgumentTypeError(f"must be {what}, got {shown(text)}") from None

    parse.__name__ = "number"
    return parse


def count(low, high):
    """An argparse type: an integer in ``[low, high]`` (:func:`quadhzd.io.numbers.parse_number`)."""
    from ..io.numbers import NumberError, expectation, parse_number, shown

    def parse(text):
        try:
            return parse_number(text, low, high, integer=True)
        except NumberError:
            raise argparse.ArgumentTypeError(f"must be {expectation(low, high, integer=True)}, "
                                             f"got {shown(text)}") from None

    parse.__name__ = "integer"
    return parse


# bounds of the CLI's own numeric options (the optimizer's are ProblemOptions'/SolverOptions')
MAX_SECONDS = 3600.0  # a playback or robustness run [s]
MAX_GAIN = 1e6  # PD gains, IO gains
MAX_STEPS = 10000  # half cycles of a simulation or check


def _feet_option(text):
    if text is None:
        return None
    feet = {}
    for item in text.split(","):
        leg, sep, frame = item.partition("=")
        if not sep or not frame:
            raise QuadhzdError(f"--feet: expected LEG=FRAME,... (e.g. FL=lf_foot,...), got '{item}'")
        feet[leg.strip()] = frame.strip()
    return feet


def cmd_robots(args):
    from ..model.robot import BUILTINS

    for spec in BUILTINS.values():
        print(f"{spec.name:<10} {spec.description}")
    return 0


def cmd_robot_info(args):
    from ..model.robot import load_robot

    robot = load_robot(args.robot, feet=_feet_option(args.feet))
    print(robot.info())
    return 0


def _is_file_input(text):
    """``text`` (e.g. ``--robot``'s value) as an input file, or None for a built-in name."""
    from pathlib import Path

    return text if text is not None and Path(text).is_file() else None


def check_out(args, path, option, inputs, *, explicit=True, nameable=True):
    """``path`` as an output file of this command, checked before any work
    (:func:`quadhzd.io.paths.check_output`; ``--force`` replaces an existing default file)."""
    from ..io.paths import check_output

    return check_output(path, option, inputs, explicit=explicit, nameable=nameable,
                        force=bool(getattr(args, "force", False)))


def check_dir(args, path, option, inputs, contents=(), *, explicit=True):
    """``path`` as an output folder of this command (:func:`quadhzd.io.paths.check_folder`)."""
    from ..io.paths import check_folder

    return check_folder(path, option, inputs, contents, explicit=explicit,
                        force=bool(getattr(args, "force", False)))


def _optimize_outputs(args, robot_name):
    """The files optimize may write, checked before any work: (gait, stable gait or None,
    --save-failed or None).  The default gait file is ``./<robot>_<gait>.npz`` in the current
    folder (never a shipped gait under ``gaits/``); ``robot_name`` None checks only the paths
    named on the command line (before the robot is loaded)."""
    from ..io.paths import check_distinct

    inputs = [args.cycle, _is_file_input(args.robot), args.warm_start]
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


def _warm_start(path, cycle):
    """The gait of ``--warm-start``: a stored gait of the same cycle (its domains in the same
    order), checked before any work."""
    from ..io.gaitfile import Gait

    warm = Gait.load(path)
    domains = [d.get("name") for d in warm.meta.get("domains", [])]
    if warm.gait != cycle.name or domains != [d.name for d in cycle.domains]:
        raise QuadhzdError(f"--warm-start: {path} is a {warm.gait} gait with domains {domains}; expected "
                           f"{cycle.name} with {[d.name for d in cycle.domains]}")
    return warm


def _round_line(r):
    m = ", ".join(f"{k} {v:g}" for k, v in r["margins"].items())
    line = f"round {r['round']}: margins {m}; NLP {r['nlp']}; stabilize {r['stabilize']}"
    if "rho_before" in r:
        fmt = lambda v: "nan" if v is None else f"{v:.4f}"  # noqa: E731
        eps = r.get("epsilon")
        line += (f"; rho {fmt(r['rho_before'])} -> {fmt(r['rho_after'])}; epsilon "
                 + ("nan" if eps is None else f"{eps:g}"))
    return line


def _durations_option(text):
    if text is None:
        return None
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise QuadhzdError(f"--durations: expected comma-separated seconds (e.g. 0.15,0.05), "
                           f"got '{text}'") from None
    if not all(v > 0 for v in values):
        raise QuadhzdError(f"--durations: every duration must be > 0 s, got '{text}'")
    return values


def cmd_optimize(args):
    import re

    from ..hybrid import builtin_cycle, load_cycle
    from ..model.robot import load_robot
    from ..opt import ProblemOptions, SolverOptions, Verbose, optimize, summary_lines

    args.gait = args.gait or "trot"
    cycle = load_cycle(args.cycle) if args.cycle else builtin_cycle(args.gait)
    # the default output is named after the cycle (file-name-safe)
    args.gait_name = re.sub(r"[^A-Za-z0-9_.-]", "_", cycle.name)
    durations = _durations_option(args.durations)
    if durations is not None and len(durations) != len(cycle.domains):
        raise QuadhzdError(f"--durations: cycle {cycle.name} has {len(cycle.domains)} domains, "
                           f"got {len(durations)} durations")
    # bad values fail here, before the robot loads (the options validate on construction and
    # main() names the flag of the field)
    kw = {k: getattr(args, k) for k in ("speed", "nodes", "mu", "transcription", "clearance")
          if getattr(args, k) is not None}
    if durations is not None:
        kw["durations"] = durations
    if args.fixed_durations:
        kw["duration_range"] = None
    options = ProblemOptions(**kw)
    skw = {} if args.max_iter is None else {"max_iter": args.max_iter}
    if args.direct:
        skw["open_loop_first"] = False
    if args.open_loop_first:
        skw["open_loop_first"] = True
    if args.no_compile:
        skw["compile"] = "never"
    solver = SolverOptions(**skw)
    if not args.stable:
        for flag, value in (("--target", args.target), ("--stable-rounds", args.stable_rounds)):
            if value is not None:
                raise QuadhzdError(f"{flag}: only with --stable")
    if args.stable:  # --target, --stable-rounds: checked as optimize_stable will, before any work
        from ..stability.design import _check as check_design

        check_design(options, solver, 0.9 if args.target is None else args.target, args.stable_rounds, {})
    if args.warm_start and args.open_loop_first:
        raise QuadhzdError("--warm-start: not with --open-loop-first (a warm start replaces the seed "
                           "and the open-loop stage)")
    _optimize_outputs(args, None)  # the paths named: checked before loading the robot
    warm = _warm_start(args.warm_start, cycle) if args.warm_start else None
    robot = load_robot(args.robot)
    if warm is not None and warm.robot != robot.name:
        raise QuadhzdError(f"--warm-start: {args.warm_start} is a gait of {warm.robot}, not of {robot.name}")
    out, stable_out, failed = _optimize_outputs(args, robot.name)
    # with --json, stdout carries the one JSON object only
    echo = (lambda m: print(m, file=sys.stderr)) if args.json else print
    callbacks = [] if args.quiet else [Verbose(echo)]
    if args.stable:
        from ..stability.design import optimize_stable

        target = 0.9 if args.target is None else args.target
        design = optimize_stable(robot, args.gait, options, solver, target=target,
                                 rounds=args.stable_rounds, callbacks=callbacks, cycle=cycle, warm=warm)
        result = design.result
    else:
        result = optimize(robot, args.gait, options, solver, callbacks=callbacks, cycle=cycle, warm=warm)
    check_interrupt()  # Ctrl-C inside Ipopt comes back as a failed solve: exit 130, write nothing
    if result is not None:
        for line in summary_lines(result):
            echo(line)
    if args.stable:
        for r in design.rounds:
            echo(_round_line(r))
    ok = design.success if args.stable else result.success
    written = {}
    if ok:
        result.gait.save(out)
        written["output"] = str(out)
        echo(f"wrote        {out}")
        if args.stable:
            design.stable.save(stable_out)
            written["stable_output"] = str(stable_out)
            echo(f"wrote        {stable_out} (stabilized: {design.report.status}, spectral radius "
                 f"{design.report.rho_after:.4f}, epsilon {design.report.epsilon:g})")
    elif failed is not None and result is not None:
        result.gait.save(failed)
        written["save_failed"] = str(failed)
        echo(f"wrote the last {'nominal gait (not stabilized)' if args.stable else 'iterate (marked failed)'}"
             f" to {failed}")
    if args.json:
        doc = {"success": bool(ok), "status": None if result is None else result.status, **written}
        if result is not None:  # what the progress summary prints: Ipopt iterations, times [s]
            sol = result.gait.meta["solver"]

            def _t(key):  # None where the solve did not record it
                return None if sol.get(key) is None else float(sol[key])
            doc["iterations"] = None if sol.get("iterations") is None else int(sol["iterations"])
            doc["times"] = {"total": _t("wall_time"), "setup": _t("t_setup"),
                            "function_evals": _t("t_function"), "solver": _t("t_ipopt")}
        if args.stable:
            doc["target"] = target
            doc["rounds"] = design.rounds
        print(strict_dumps(doc))
    if ok:
        return 0
    if args.stable:
        print(f"quadhzd: no design round gave a stable gait (target {target}); no gait file written",
              file=sys.stderr)
    else:
        print("quadhzd: optimization failed; no gait file written", file=sys.stderr)
    return 1


def cmd_info(args):
    from ..io.gaitfile import Gait

    print(Gait.load(args.file).summary())
    return 0


def _register_opt(sub):
    from ..hybrid import GAITS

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
    p.add_argument("--transcription", choices=["hermite_simpson", "trapezoidal"])
    p.add_argument("--max-iter", dest="max_iter", type=int, help="Ipopt iterations per stage")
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
    p = sub.add_parser("info", help="print a readable summary of a gait file")
    p.add_argument("file")
    p.set_defaults(func=cmd_info)


def cmd_cycle_show(args):

    from ..hybrid import cycle_from

    cycle = cycle_from(args.name)
    if args.json:
        print(strict_dumps(cycle.to_dict()))
    else:
        print("\n".join(cycle.describe()))
    return 0


def _register_cycle(sub):
    from ..hybrid import GAITS

    p = sub.add_parser("cycle", help="gait cycles (domains, stance feet, motors, edges)")
    csub = p.add_subparsers(dest="cycle_command", parser_class=_Parser)
    show = csub.add_parser("show", help="print a cycle: domains (stance, motors off) and edges")
    show.add_argument("name", help=f"built-in cycle ({', '.join(GAITS)}, stand), a cycle JSON file, "
                                   "or a gait file (.npz: its stored cycle)")
    show.add_argument("--json", action="store_true",
                      help="one JSON object (GaitCycle.to_dict; `optimize --cycle` reads it)")
    show.set_defaults(func=cmd_cycle_show)
    p.set_defaults(func=lambda a, p=p: _need_command(p))


def _load_gait_and_robot(path):
    from ..io.gaitfile import Gait
    from ..model.robot import load_robot

    gait = Gait.load(path)
    robot = load_robot(gait.robot)
    if gait.urdf_sha256 and robot.urdf_sha256 != gait.urdf_sha256:
        print(f"quadhzd: warning: {path} was designed on another version of the {gait.robot} URDF",
              file=sys.stderr)
    return gait, robot


def _stem(path):
    from pathlib import Path

    return Path(path).with_suffix("").name


def cmd_plot(args):
    from ..io.gaitfile import Gait
    from ..viz.plots import save_all

    out = check_dir(args, args.output or _stem(args.file) + "_plots", "-o/--output", [args.file],
                    explicit=args.output is not None)
    gait = Gait.load(args.file)
    paths = save_all(gait, out, fmt=args.format)
    for p in paths:
        print(p)
    return 0


def cmd_animate(args):
    from ..viz.animate import animate

    _positive_count("--half-cycles", args.half_cycles, 1000)
    _positive_count("--fps", args.fps, 1000)
    out = check_out(args, args.output, "-o/--output", [args.file])
    gait, robot = _load_gait_and_robot(args.file)
    print(animate(gait, robot, out, half_cycles=args.half_cycles, fps=args.fps))
    return 0


def cmd_view(args):
    from pathlib import Path

    from ..viz.viewer import page

    _positive_count("--half-cycles", args.half_cycles, 1000)
    _positive_count("--fps", args.fps, 1000)
    if args.controller is not None:
        from ..playback.run import PLAYBACK_CONTROLLERS

        if args.controller not in PLAYBACK_CONTROLLERS:
            raise QuadhzdError(f"--controller: expected one of {', '.join(PLAYBACK_CONTROLLERS)}, "
                               f"got {args.controller!r}")
    library = Path(args.file).is_dir()
    if library:  # the index and every gait file it names are inputs
        from ..library import Library

        if args.controller is not None:
            raise QuadhzdError(f"--controller: plays one gait file, not a library folder ({args.file})")
        source, robot = Library(args.file), None
        inputs, default = source.index.files(), Path(args.file).resolve().name + "_view.html"
    else:
        inputs, default = [args.file], _stem(args.file) + "_view.html"
    out = check_out(args, args.output or default, "-o/--output", inputs, explicit=args.output is not None)
    run = None
    if not library:
        source, robot = _load_gait_and_robot(args.file)
        if args.controller is not None:
            from ..playback import playback

            run = playback(source, robot, seconds=args.seconds, controller=args.controller)
    result = page(source, robot, run=run, half_cycles=args.half_cycles, fps=args.fps)
    result.save(out)
    n = len(result.entries)
    print(f"{out}: {result.title}" + (f", {n} entries to pick from" if n > 1 else "")
          + f" ({len(result.html) / 1e6:.1f} MB, opens without a server)")
    return 0


def _positive_count(flag, value, high):
    if not 1 <= value <= high:
        raise QuadhzdError(f"{flag}: must be >= 1 and <= {high}, got {value}")


def cmd_simulate(args):

    from ..stability.gait_stability import run_gait

    gait, robot = _load_gait_and_robot(args.file)
    if args.controller is None:  # what was certified is what is run
        args.controller = gait.law if gait.law in ("io", "vc", "vc+ff") else "io"
    if args.nominal and args.controller == "pd":
        raise QuadhzdError("--nominal: only with --controller io or vc (the PD law has no "
                           "stabilized form)")
    out = None
    if not args.json or args.output:
        out = check_dir(args, args.output or _stem(args.file) + "_sim", "-o/--output", [args.file],
                        ["compare_phase.png"], explicit=args.output is not None)
    try:
        run = run_gait(robot, gait, steps=args.steps, perturb=args.perturb, controller=args.controller,
                       seed=args.seed, switching=args.switching, nominal=args.nominal)
    except QuadhzdError:
        raise
    except ValueError as exc:
        raise QuadhzdError(str(exc)) from None
    for note in run.notes:
        print(f"quadhzd: note: {note}", file=sys.stderr)
    tr = run.trajectory
    paths = []
    if out is not None:
        from ..viz.plots import compare_phase_portraits, save_figure

        phys = tr.physical()
        out.mkdir(exist_ok=True)
        figs = compare_phase_portraits(gait, [(phys.x[:, :18], phys.x[:, 18:])])
        figs = figs if isinstance(figs, dict) else {"compare_phase": figs}
        paths = [str(save_figure(fig, out / f"{name}.png")) for name, fig in figs.items()]
    if args.json:
        doc = run.as_dict()
        doc["plots"] = paths
        print(strict_dumps(doc))
    else:
        print(f"controller {run.controller}"
              + (f" (epsilon {run.epsilon:g})" if run.epsilon is not None else "")
              + f"; start: {'fixed point' if run.start == 'fixed_point' else 'first state'}"
              + (f" pushed by {run.perturb:g} (seed {run.seed})" if run.perturb else ""))
        print(f"simulated {tr.t[-1] - tr.t[0]:.3f} s, {run.half_cycles} of {args.steps} half cycles: "
              f"{tr.status}" + (f" ({tr.reason})" if tr.reason else ""))
        if len(run.errors):
            print(f"distance to the fixed point (reduced): {run.errors[0]:.3e} -> {run.errors[-1]:.3e}"
                  f" after {len(run.errors) - 1} half cycles")
        for p in paths:
            print(p)
    return 0 if tr.ok else 1


def cmd_playback(args):

    from ..io.paths import check_distinct
    from ..playback import playback

    stem = _stem(args.file)
    csv_path = png_path = None
    if args.csv is not None or not args.json:  # --json: files only when asked for
        csv_path = check_out(args, args.csv or f"{stem}_playback.csv", "--csv", [args.file],
                             explicit=args.csv is not None)
    if args.png is not None or not args.json:
        png_path = check_out(args, args.png or f"{stem}_playback.png", "--png", [args.file],
                             explicit=args.png is not None)
    check_distinct([("--png", png_path), ("--csv", csv_path)])
    gait, robot = _load_gait_and_robot(args.file)
    res = playback(gait, robot, seconds=args.seconds, kp=args.kp, kd=args.kd, engine=args.engine,
                   log_csv=csv_path, plot_png=png_path, feedforward=args.feedforward,
                   controller=args.controller or gait.law or "pd", switching=args.switching,
                   rate=args.rate, io_model=args.io_model)
    if args.json:
        print(strict_dumps(res.as_json()))
    else:
        print(res.summary())
    return 0 if res.survived else 1


def _names(text):
    return [x.strip() for x in text.split(",") if x.strip()]


def cmd_robustness(args):

    from ..playback.margins import check_families, find_margins, parse_scenarios, plot_margins, write_margins_csv
    from ..playback.robustness import check_controllers, run_suite

    if not 1 <= args.workers <= 256:
        raise QuadhzdError(f"--workers: must be >= 1 and <= 256, got {args.workers}")
    if len(args.file) > 2:
        raise QuadhzdError(f"robustness: at most two gait files (e.g. nominal and stabilized), "
                           f"got {len(args.file)}")
    loaded = [_load_gait_and_robot(f) for f in args.file]
    if args.controller is None:  # what was certified is what is run
        laws = [g.law for g, _ in loaded]
        args.controller = ",".join(dict.fromkeys(laws)) if all(laws) else "pd,vc,io"
    controllers = check_controllers(_names(args.controller), option="--controller")
    families = None
    if args.margins:
        families = (None if args.scenarios is None
                    else check_families(_names(args.scenarios), option="--scenarios"))
    stem = _stem(args.file[0])
    if len(args.file) == 2 and _stem(args.file[1]) == stem:
        raise QuadhzdError(f"robustness: the two gait files have the same name {stem!r}; their "
                           f"outputs would collide (copy one under another name)")
    kind = "margins" if args.margins else "robustness"
    stems = [stem] if args.margins else [_stem(f) for f in args.file]
    names = [f"{s}_{kind}.{ext}" for s in stems for ext in ("csv", "png")]
    paths = []
    if not args.json or args.output:  # --json: files only when asked for
        out = check_dir(args, args.output or f"{stem}_robustness", "-o/--output", args.file, names,
                        explicit=args.output is not None)
        paths = [out / n for n in names]

    def progress(line):
        print(line, file=sys.stderr, flush=True)

    results = []
    for file, (gait, robot) in zip(args.file, loaded):
        if args.margins:
            res = find_margins(file, robot, controllers=controllers, families=families,
                               seconds=args.seconds, workers=args.workers, progress=progress)
        else:
            scenarios = (None if args.scenarios is None else
                         parse_scenarios(_names(args.scenarios), gait, args.seconds,
                                         option="--scenarios"))
            res = run_suite(gait, robot, controllers=controllers, scenarios=scenarios,
                            seconds=args.seconds, workers=args.workers, progress=progress)
        results.append(res)
    if paths:
        paths[0].parent.mkdir(exist_ok=True)
        if args.margins:
            write_margins_csv(results, paths[0])
            plot_margins(results, paths[1])
        else:
            for k, res in enumerate(results):
                res.write_csv(paths[2 * k])
                res.plot(paths[2 * k + 1])
    if args.json:
        docs = [res.as_dict() for res in results]
        if len(docs) == 1:
            doc = docs[0]
        else:
            doc = {"results": docs,
                   "rows": [dict(r, file=f) for d, f in zip(docs, args.file) for r in d["rows"]]}
            if args.margins:
                doc["margins"] = [dict(m, file=f) for d, f in zip(docs, args.file)
                                  for m in d["margins"]]
        doc["files"] = [str(p) for p in paths]
        print(strict_dumps(doc))
    else:
        for res in results:
            print(res.table())
        for p in paths:
            print(p)
    return 0


def _register_pictures(sub):
    p = sub.add_parser("plot", help="phase portraits, torques, contact forces, footfalls, body states")
    p.add_argument("file")
    p.add_argument("-o", "--output", help="output folder (default <gait>_plots in the current folder)")
    p.add_argument("--format", default="png", choices=["png", "pdf"])
    p.add_argument("--force", action="store_true", help="write into the default folder even if it is not empty")
    p.set_defaults(func=cmd_plot)
    p = sub.add_parser("animate", help="a 3-D stick-figure GIF of the gait")
    p.add_argument("file")
    p.add_argument("-o", "--output", required=True, help="GIF file to write")
    p.add_argument("--half-cycles", dest="half_cycles", type=int, default=4)
    p.add_argument("--fps", type=int, default=25)
    p.set_defaults(func=cmd_animate)
    p = sub.add_parser("view", help="a 3-D viewer page (MeshCat): the robot from its URDF playing the gait, "
                                    "contact forces, swing-foot paths, a time slider")
    p.add_argument("file", help="gait file, or a library folder (its solved entries, picked on the page)")
    p.add_argument("--controller", default=None,
                   help="play a MuJoCo playback run of this law (pd, vc, vc+ff, io; see playback) "
                        "instead of the designed gait")
    p.add_argument("--seconds", type=number(0, MAX_SECONDS, above=True), default=4.0,
                   help="length of the --controller run (default 4)")
    p.add_argument("--half-cycles", dest="half_cycles", type=int, default=4,
                   help="half cycles of the designed gait (default 4)")
    p.add_argument("--fps", type=int, default=30, help="animation frames per second (default 30)")
    p.add_argument("-o", "--output", help="HTML page to write (default <gait>_view.html in the current folder)")
    p.add_argument("--force", action="store_true", help="replace an existing default page")
    p.set_defaults(func=cmd_view)
    p = sub.add_parser("simulate", help="closed-loop run of the file's controller in the hybrid simulator "
                                        "from the fixed point, phase portraits vs design")
    p.add_argument("file")
    p.add_argument("--steps", type=count(1, MAX_STEPS), default=50, help="half cycles (default 50)")
    p.add_argument("--perturb", type=number(0, 10), default=0.0,
                   help="push: a shove of the base, resolved through the stance feet, of "
                        "relative size P: |d dq| = P max(|dq|, 1) (e.g. 0.01)")
    p.add_argument("--controller", default=None, choices=["io", "vc", "vc+ff", "pd"],
                   help="io: the file's IO controller (the stabilized one if stored), vc: the PD "
                        "on the file's outputs with contact switching, vc+ff: vc plus the "
                        "designed torques, pd: eq. 10 (default: the law the file is certified "
                        "for, else io)")
    p.add_argument("--nominal", action="store_true",
                   help="the Bezier IO controller even if the file stores a stabilized one")
    p.add_argument("--switching", default="state", choices=["state", "time"])
    p.add_argument("--seed", type=count(0, 2**32 - 1), default=0)
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (controller, status, reason, half_cycles, errors, ...); "
                        "plots only with -o")
    p.add_argument("-o", "--output", help="output folder (default <gait>_sim in the current folder)")
    p.add_argument("--force", action="store_true", help="write into the default folder even if it is not empty")
    p.set_defaults(func=cmd_simulate)
    p = sub.add_parser("playback", help="the gait's controller in an independent physics engine")
    p.add_argument("file")
    p.add_argument("--engine", default="mujoco", choices=["mujoco"])
    p.add_argument("--controller", default=None, choices=["pd", "vc", "vc+ff", "io"],
                   help="pd: joint PD on the Bezier outputs (eq. 10); vc: the same PD on the "
                        "file's outputs (stabilized H0 and orbit when stored); vc+ff: vc plus "
                        "the designed torques; io: the file's "
                        "IO-linearizing controller from MuJoCo's own model quantities (default: "
                        "the law the file is certified for, else pd)")
    p.add_argument("--switching", default=None, choices=["time", "contact"],
                   help="domain switching by the designed durations or by MuJoCo's contacts "
                        "(vc, io); default: time for pd (eq. 10), contact for vc and io")
    p.add_argument("--io-model", dest="io_model", default="qp", choices=["qp", "rigid", "engine"],
                   help="io: the law on MuJoCo's M, bias and stance-foot Jacobians with the "
                        "stance forces kept in their friction cones (qp, default), the same "
                        "equations solved exactly (rigid), or MuJoCo's own torque response "
                        "(engine)")
    p.add_argument("--rate", type=number(0, 1e5, above=True), default=1000.0,
                   help="control rate [Hz] of vc/io (default 1000; torque held between updates)")
    p.add_argument("--json", action="store_true", help="print one JSON object, nothing else")
    p.add_argument("--seconds", type=number(0, MAX_SECONDS, above=True), default=20.0)
    p.add_argument("--kp", type=number(0, MAX_GAIN),
                   help="joint stiffness [N m/rad] (default: one formula for all gaits)")
    p.add_argument("--kd", type=number(0, MAX_GAIN), help="joint damping [N m s/rad]")
    p.add_argument("--feedforward", action="store_true", help="add the gait's torques to the PD law")
    p.add_argument("--csv", help="log file (default <gait>_playback.csv in the current folder)")
    p.add_argument("--png", help="plot file (default <gait>_playback.png in the current folder)")
    p.add_argument("--force", action="store_true", help="replace existing default log and plot files")
    p.set_defaults(func=cmd_playback)
    p = sub.add_parser("robustness", help="MuJoCo robustness: the fixed suite (pushes, ground steps, "
                                          "payload, friction, mass mismatch, sensor noise), or with "
                                          "--margins the largest disturbance of each family survived")
    p.add_argument("file", nargs="+", help="gait file; a second one (e.g. its stabilized file) is run "
                                           "the same way and drawn beside it")
    p.add_argument("--margins", action="store_true",
                   help="bisect each family (push_forward, push_backward, push_lateral, step_up, "
                        "step_down, friction, payload, noise, mass_mismatch) to its resolution: the "
                        "largest magnitude survived for the whole run (see quadhzd.playback.margins)")
    p.add_argument("--controller", default=None,
                   help="comma-separated playback controllers (default: the law each file is "
                        "certified for, else pd,vc,io)")
    p.add_argument("--scenarios", help="comma-separated: suite scenario names or FAMILY=MAGNITUDE "
                                       "(push_forward=20, step_up=0.03, friction=0.35, a push may "
                                       "take @PHASE of the cycle: push_lateral=8@0.5); with "
                                       "--margins the families to bisect (default all)")
    p.add_argument("--seconds", type=number(0, MAX_SECONDS, above=True), default=20.0,
                   help="length of every run (default 20)")
    p.add_argument("--workers", type=int, default=1, help="parallel runs (processes, default 1)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (rows, margins, scenarios, files); files only with -o")
    p.add_argument("-o", "--output", help="folder for <gait>_robustness.csv and .png, or "
                                          "<gait>_margins.csv and .png (default <gait>_robustness)")
    p.add_argument("--force", action="store_true", help="write into the default folder even if it is not empty")
    p.set_defaults(func=cmd_robustness)


def _register_stability(sub):
    from .stability import register

    register(sub)


def _register_export(sub):
    from .export import register

    register(sub)


def _register_library(sub):
    from .library import register

    register(sub)


COMMANDS = {"opt": _register_opt, "cycle": _register_cycle, "pictures": _register_pictures,
            "stability": _register_stability, "export": _register_export, "library": _register_library}


def build_parser():
    parser = _Parser(prog="quadhzd", description="Hybrid zero dynamics gaits for quadruped robots")
    parser.add_argument("--version", action="version", version=f"quadhzd {__version__}")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)

    p = sub.add_parser("robots", help="list the built-in robots")
    p.set_defaults(func=cmd_robots)

    p = sub.add_parser("robot", help="robot model commands")
    rsub = p.add_subparsers(dest="robot_command", parser_class=_Parser)
    info = rsub.add_parser("info", help="DOF, mass, standing height, joints with limits, feet")
    info.add_argument("robot", help="built-in name (see `quadhzd robots`) or path to a URDF")
    info.add_argument("--feet", help="foot frames for a URDF: FL=frame,FR=frame,RL=frame,RR=frame")
    info.set_defaults(func=cmd_robot_info)
    p.set_defaults(func=lambda a, p=p: _need_command(p))

    for register in COMMANDS.values():
        register(sub)
    return parser


# library field -> argparse dest, where the flag is named otherwise
FIELD_DESTS = {"rounds": "stable_rounds", "plot_dir": "plot"}


def _flag_message(parser, args, exc):
    """``exc``'s message with its leading field name replaced by the flag (or argument) of the
    command that ran, e.g. ``nodes: ...`` -> ``--nodes: ...``."""
    import argparse

    dest = FIELD_DESTS.get(exc.field, exc.field)
    names, stack = {}, [parser]
    while stack:
        p = stack.pop()
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                chosen = getattr(args, action.dest, None)
                if chosen in action.choices:
                    stack.append(action.choices[chosen])
            elif action.option_strings:
                names[action.dest] = "/".join(action.option_strings)
            else:
                names[action.dest] = action.dest.upper()
    message = str(exc)
    if dest in names and message.startswith(f"{exc.field}:"):
        return names[dest] + message[len(exc.field):]
    return message


class _PipeSafeStdout:
    """sys.stdout for a command: when the reader goes away (``quadhzd ... | head -1``), the
    rest of the output is discarded (file descriptor 1 onto os.devnull, the recipe of the Python
    docs' "Note on SIGPIPE") and the command goes on: its files are still written.  ``closed``
    records that it happened; main() then exits with 141 (128 + SIGPIPE, what a shell reports
    for a command killed by the closed pipe)."""

    def __init__(self, stream):
        self._stream, self.closed_pipe = stream, False

    def _discard(self):
        self.closed_pipe = True
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self._stream.fileno())
            os.close(devnull)
        except (OSError, ValueError, AttributeError):
            pass
        self._stream = open(os.devnull, "w")  # noqa: SIM115 (lives as long as the command)

    def write(self, text):
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            self._discard()
            return len(text)

    def flush(self):
        try:
            self._stream.flush()
        except BrokenPipeError:
            self._discard()

    def __getattr__(self, name):
        return getattr(self._stream, name)


class _Interrupts:
    """Records a Ctrl-C (SIGINT) even where a library swallows the KeyboardInterrupt: CasADi
    turns one inside Ipopt into a failed solve ("User_Requested_Stop").  Commands call
    :func:`check_interrupt` after such calls; main() exits 130 either way.

    SIGTERM and SIGHUP raise :class:`~quadhzd.errors.Terminated` (a KeyboardInterrupt) the same
    way, once, so that every ``with``/``finally`` runs (pools end their workers, temporary files
    and locks are removed; a second signal while that runs is ignored); main() exits 143 for
    either (the line names SIGHUP).  A worker process forked from this one inherits the handlers:
    there they restore the default and die of the signal, as a plain process would."""

    seen = False
    terminated = None  # the number of the SIGTERM/SIGHUP received, if one was
    TERMINATING = ("SIGTERM", "SIGHUP")

    def __enter__(self):
        import os
        import signal
        import threading

        self.installed, self.restore = False, {}
        _Interrupts.seen, _Interrupts.terminated = False, None
        if threading.current_thread() is not threading.main_thread():
            return self
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            def handler(signum, frame):
                _Interrupts.seen = True
                raise KeyboardInterrupt
            signal.signal(signal.SIGINT, handler)
            self.installed = True
        owner = os.getpid()

        def terminate(signum, frame):
            if os.getpid() != owner:  # a forked worker: die of the signal
                signal.signal(signum, signal.SIG_DFL)
                os.kill(os.getpid(), signum)
                return
            if _Interrupts.terminated is not None:
                return  # already ending: let the cleanup run
            _Interrupts.seen, _Interrupts.terminated = True, signum
            raise Terminated(signum)

        for name in self.TERMINATING:
            sig = getattr(signal, name, None)
            if sig is not None and signal.getsignal(sig) == signal.SIG_DFL:
                self.restore[sig] = signal.signal(sig, terminate)
        return self

    def __exit__(self, *exc):
        import signal

        if self.installed:
            signal.signal(signal.SIGINT, signal.default_int_handler)
        for sig, before in self.restore.items():
            signal.signal(sig, before)
        return False


class _QuietAfterInterrupt:
    """sys.stderr for a command: once Ctrl-C was pressed, what the libraries still print (CasADi:
    ``WARNING("KeyboardInterruptException")``) is dropped, so the one line is main()'s."""

    def __init__(self, stream):
        self._stream = stream

    def write(self, text):
        if _Interrupts.seen:
            return len(text)
        return self._stream.write(text)

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _signal_name(signum):
    import signal

    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def check_interrupt():
    """Raise KeyboardInterrupt if Ctrl-C was pressed during the command (even if swallowed),
    :class:`~quadhzd.errors.Terminated` if SIGTERM or SIGHUP was received."""
    if _Interrupts.terminated is not None:
        raise Terminated(_Interrupts.terminated)
    if _Interrupts.seen:
        raise KeyboardInterrupt


def _need_command(parser):
    """A command group run without its command: usage on stderr (one line), exit 2."""
    choices = next((a.choices for a in parser._actions if isinstance(a, argparse._SubParsersAction)), {})
    print(f"{parser.prog}: error: a command is required; usage: {parser.prog} "
          f"{{{','.join(choices)}}} ... (--help explains each)", file=sys.stderr)
    return 2


def _one_line(exc):
    """The message of ``exc`` on one line: a line break in a name it quotes (a file name, an
    index cell) is shown as its escape."""
    return str(exc).translate(_LINE_BREAKS)


# what str.splitlines() breaks at, each as its escape
_LINE_BREAKS = {ord(c): c.encode("unicode_escape").decode("ascii")
                for c in "\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029"}


def main(argv=None) -> int:
    """Run one command; returns its exit code: 0 ok, 1 a computation that did not succeed (or an
    output that could not be written: a full disk, one line naming the file), 2 bad
    input (one line on stderr), 130 interrupted (Ctrl-C), 143 terminated (SIGTERM or SIGHUP:
    one line, workers ended, temporary files and locks removed), 141 stdout
    closed early (the command still finished and wrote its files)."""
    from ..io.files import ProtectedInput, WriteFailed, protect

    parser = build_parser()
    if argv is None:
        argv = sys.argv[1:]
    if not argv:  # usage on stderr, one line like any other bad invocation
        return _need_command(parser)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # a bad flag (one line on stderr, 2), --help or --version (0)
        return exc.code if isinstance(exc.code, int) else 2
    if not getattr(args, "func", None):
        return _need_command(parser)
    saved, out = sys.stdout, _PipeSafeStdout(sys.stdout)
    saved_err = sys.stderr
    sys.stdout, sys.stderr = out, _QuietAfterInterrupt(saved_err)
    try:
        with _Interrupts(), protect():
            code = int(args.func(args) or 0)
            check_interrupt()
    except ComputationFailed as exc:  # valid input, a computation that did not succeed
        print(f"quadhzd: {exc}", file=sys.stderr)
        code = 1
    except OptionsError as exc:  # a library field: name it by this command's flag
        print(f"quadhzd: error: {_flag_message(parser, args, exc)}", file=sys.stderr)
        code = 2
    except (QuadhzdError, ProtectedInput) as exc:
        print(f"quadhzd: error: {_one_line(exc)}", file=sys.stderr)
        code = 2
    except WriteFailed as exc:  # a full or failing disk: not bad input, so not 2
        print(f"quadhzd: error: {_one_line(exc)}", file=sys.stderr)
        code = 1
    except KeyboardInterrupt:  # Ctrl-C, or SIGTERM/SIGHUP (Terminated, or swallowed and re-raised)
        if _Interrupts.terminated is not None:
            print("quadhzd: terminated" if _signal_name(_Interrupts.terminated) == "SIGTERM" else
                  f"quadhzd: terminated ({_signal_name(_Interrupts.terminated)})", file=saved_err)
            code = 143  # SIGHUP too: one code for "terminated" (issue 30)
        else:
            print("quadhzd: interrupted", file=saved_err)
            code = 130
    finally:
        try:
            out.flush()
        finally:
            sys.stdout, sys.stderr = saved, saved_err
    if out.closed_pipe:
        return 141 if code in (0, 141) else code
    return code


if __name__ == "__main__":
    sys.exit(main())
