"""``quadhzd simulate``, ``quadhzd playback`` and ``quadhzd robustness``: a gait's controller run
in the hybrid simulator (:func:`quadhzd.simulate`) and in MuJoCo (:func:`quadhzd.playback`,
:func:`quadhzd.robustness`).  Hook with ``register(subparsers)``.

Exit codes: 0 the run completed (playback: survived), 1 it did not, 2 bad input.
"""

from __future__ import annotations

from ..errors import QuadhzdError
from ..io.paths import check_distinct
from .common import (
    FAILED,
    MAX_GAIN,
    MAX_SECONDS,
    MAX_STEPS,
    OK,
    check_dir,
    check_out,
    count,
    err,
    gait_and_robot,
    in_range,
    names,
    note,
    number,
    print_json,
    progress,
    stem,
)


# ------------------------------------------------------------------------------ simulate
def simulate_lines(res):
    """What ``quadhzd simulate`` prints of a :class:`quadhzd.SimulateResult`."""
    lines = [f"controller {res.outputs}"
             + (f" (epsilon {res.epsilon:g})" if res.epsilon is not None else "")
             + f"; start: {'fixed point' if res.start == 'fixed_point' else 'first state'}"
             + (f" pushed by {res.perturb:g} (seed {res.seed})" if res.perturb else ""),
             f"simulated {res.duration:.3f} s, {res.half_cycles} of {res.steps} half cycles: "
             f"{res.status}" + (f" ({res.reason})" if res.reason else "")]
    if len(res.errors):
        lines.append(f"distance to the fixed point (reduced): {res.errors[0]:.3e} -> "
                     f"{res.errors[-1]:.3e} after {len(res.errors) - 1} half cycles")
    return lines


def cmd_simulate(args):
    from .. import api  # the public API: loaded by the commands that call it (fast --help)

    options = api.SimulateOptions(steps=args.steps, perturb=args.perturb, controller=args.controller,
                                  nominal=args.nominal, switching=args.switching, seed=args.seed)
    out = None
    if not args.json or args.output:  # --json: the picture only when asked for
        out = check_dir(args, args.output or stem(args.file) + "_sim", "-o/--output", [args.file],
                        ["compare_phase.png"], explicit=args.output is not None)
    gait, robot = gait_and_robot(args.file)
    res = api.simulate(gait, robot, options=options, callbacks=progress(note))  # the run's notes
    paths = []
    if out is not None:
        out.mkdir(exist_ok=True)
        res.plot(out / "compare_phase.png")
        paths = [str(out / "compare_phase.png")]
    if args.json:
        print_json(dict(res.run.as_dict(), plots=paths))
    else:
        for line in simulate_lines(res) + paths:
            print(line)
    return OK if res.ok else FAILED


# ------------------------------------------------------------------------------ playback
def cmd_playback(args):
    from .. import api  # the public API: loaded by the commands that call it (fast --help)

    name = stem(args.file)
    csv_path = png_path = None
    if args.csv is not None or not args.json:  # --json: files only when asked for
        csv_path = check_out(args, args.csv or f"{name}_playback.csv", "--csv", [args.file],
                             explicit=args.csv is not None)
    if args.png is not None or not args.json:
        png_path = check_out(args, args.png or f"{name}_playback.png", "--png", [args.file],
                             explicit=args.png is not None)
    check_distinct([("--png", png_path), ("--csv", csv_path)])
    options = api.PlaybackOptions(seconds=args.seconds, controller=args.controller,
                                  switching=args.switching, kp=args.kp, kd=args.kd,
                                  feedforward=args.feedforward, rate=args.rate,
                                  io_model=args.io_model, engine=args.engine, csv=csv_path,
                                  png=png_path)
    gait, robot = gait_and_robot(args.file)
    res = api.playback(gait, robot, options=options, callbacks=progress(quiet=True))
    if args.json:
        print_json(res.run.as_json())
    else:
        print(res.summary())
    return OK if res.survived else FAILED


# ------------------------------------------------------------------------------ robustness
def robustness_inputs(args):
    """The gait files of ``robustness`` loaded, and its flags checked against them before any
    work: ``(loaded, controllers, scenario names or None)``."""
    # the playback package (CasADi, Pinocchio, SciPy): only when robustness runs
    from ..playback.margins import check_families, parse_scenarios
    from ..playback.robustness import check_controllers  # the same

    in_range("--workers", args.workers, 1, 256)
    if len(args.file) > 2:
        raise QuadhzdError(f"robustness: at most two gait files (e.g. nominal and stabilized), "
                           f"got {len(args.file)}")
    loaded = [gait_and_robot(f) for f in args.file]
    if args.controller is None:  # what was certified is what is run
        laws = [g.law for g, _ in loaded]
        args.controller = ",".join(dict.fromkeys(laws)) if all(laws) else "pd,vc,io"
    controllers = check_controllers(names(args.controller), option="--controller")
    scenarios = None if args.scenarios is None else tuple(names(args.scenarios))
    if scenarios is not None and args.margins:
        check_families(list(scenarios), option="--scenarios")
    elif scenarios is not None:
        for gait, _ in loaded:
            parse_scenarios(list(scenarios), gait, args.seconds, option="--scenarios")
    return loaded, controllers, scenarios


def robustness_paths(args):
    """The files ``robustness`` writes (none with ``--json`` unless ``-o``), checked before any
    work: CSV and picture per gait file (``--margins``: one pair for both)."""
    first = stem(args.file[0])
    if len(args.file) == 2 and stem(args.file[1]) == first:
        raise QuadhzdError(f"robustness: the two gait files have the same name {first!r}; their "
                           f"outputs would collide (copy one under another name)")
    kind = "margins" if args.margins else "robustness"
    stems = [first] if args.margins else [stem(f) for f in args.file]
    files = [f"{s}_{kind}.{ext}" for s in stems for ext in ("csv", "png")]
    if args.json and not args.output:  # --json: files only when asked for
        return []
    out = check_dir(args, args.output or f"{first}_robustness", "-o/--output", args.file, files,
                    explicit=args.output is not None)
    return [out / f for f in files]


def write_robustness(args, results, paths):
    """The CSV and picture of every result (``--margins``: of all of them together)."""
    from ..playback.margins import plot_margins, write_margins_csv  # the playback package (CasADi, SciPy)

    paths[0].parent.mkdir(exist_ok=True)
    runs = [res.result for res in results]
    if args.margins:
        write_margins_csv(runs, paths[0])
        plot_margins(runs, paths[1])
        return
    for k, run in enumerate(runs):
        run.write_csv(paths[2 * k])
        run.plot(paths[2 * k + 1])


def robustness_json(args, results, paths):
    """The one object of ``robustness --json``: a gait's own, or of two the results, their rows
    (and margins) with the file of each, and the files written."""
    docs = [res.result.as_dict() for res in results]
    if len(docs) == 1:
        doc = docs[0]
    else:
        doc = {"results": docs,
               "rows": [dict(r, file=f) for d, f in zip(docs, args.file) for r in d["rows"]]}
        if args.margins:
            doc["margins"] = [dict(m, file=f) for d, f in zip(docs, args.file) for m in d["margins"]]
    doc["files"] = [str(p) for p in paths]
    return doc


def cmd_robustness(args):
    from .. import api  # the public API: loaded by the commands that call it (fast --help)

    loaded, controllers, scenarios = robustness_inputs(args)
    paths = robustness_paths(args)
    options = api.RobustnessOptions(margins=args.margins, controllers=controllers,
                                    scenarios=scenarios, seconds=args.seconds, workers=args.workers)
    results = [api.robustness(file, robot, options=options, callbacks=progress(err))
               for file, (_, robot) in zip(args.file, loaded)]
    if paths:
        write_robustness(args, results, paths)
    if args.json:
        print_json(robustness_json(args, results, paths))
        return OK
    for res in results:
        print(res.table())
    for p in paths:
        print(p)
    return OK


# ------------------------------------------------------------------------------ parsers
def register_simulate(sub):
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
                        "designed torques, pd: eq. 9 (default: the law the file is certified "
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


def register_playback(sub):
    p = sub.add_parser("playback", help="the gait's controller in an independent physics engine")
    p.add_argument("file")
    p.add_argument("--engine", default="mujoco", choices=["mujoco"])
    p.add_argument("--controller", default=None, choices=["pd", "vc", "vc+ff", "io"],
                   help="pd: joint PD on the Bezier outputs (eq. 9); vc: the same PD on the "
                        "file's outputs (stabilized H0 and orbit when stored); vc+ff: vc plus "
                        "the designed torques; io: the file's "
                        "IO-linearizing controller from MuJoCo's own model quantities (default: "
                        "the law the file is certified for, else pd)")
    p.add_argument("--switching", default=None, choices=["time", "contact"],
                   help="domain switching by the designed durations or by MuJoCo's contacts "
                        "(vc, io); default: time for pd (eq. 9), contact for vc and io")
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


def register_robustness(sub):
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


def register(sub):
    register_simulate(sub)
    register_playback(sub)
    register_robustness(sub)
