"""``quadhzd library build | info | plot | interpolate``: parse arguments, call
:mod:`quadhzd.library`, print.  Hook with ``register(subparsers)``.

Exit codes: 0 (built, every entry solved; or reported), 1 (some entries failed or were lost),
2 (bad input: a one-line message on stderr, before any cluster is started).
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import QuadhzdError
from .common import (
    FAILED,
    OK,
    check_dir,
    check_out,
    group,
    is_file_input,
    names,
    number,
    positive_int,
    print_json,
)


def progress_printer():
    """The progress of a build on stderr: one line rewritten in place on a terminal."""
    tty = sys.stderr.isatty()

    def show(p):
        if tty:
            end = "\n" if p.done == p.total else ""
            print("\r" + p.line(), end=end, file=sys.stderr, flush=True)
        else:
            print(p.line(), file=sys.stderr, flush=True)
    return show


def cmd_build(args):
    # the library and the optimizer (CasADi, Pinocchio): only in the command that uses them
    from ..library import build, parse_speeds
    from ..library.build import check_scheduler  # the same
    from ..opt import ProblemOptions, SolverOptions  # the same
    from ..opt.options import MAX  # the same

    speeds = parse_speeds(args.speeds)  # bad ranges: exit 2 before any work
    if args.scheduler is not None:
        check_scheduler(args.scheduler)
    if max(speeds) > MAX["speed"]:
        raise QuadhzdError(f"--speeds: at most {MAX['speed']:g} m/s, got {max(speeds):g}")
    kw = {} if args.nodes is None else {"nodes": args.nodes}
    options = ProblemOptions(**kw)
    solver = SolverOptions(**({} if args.max_iter is None else {"max_iter": args.max_iter}))
    if args.target is not None and not args.stabilize:
        raise QuadhzdError("--target: only with --stabilize")
    stabilize = None
    if args.stabilize:
        stabilize = {} if args.target is None else {"target": args.target}
    # a library folder is resumed, not replaced: its entries are kept and its index extended
    out = check_dir(args, args.directory, "-o/--output", [is_file_input(r) for r in names(args.robots)])
    rep = build(out, robots=names(args.robots), gaits=names(args.gaits), speeds=speeds, options=options,
                solver=solver, start=args.start, stabilize=stabilize, scheduler=args.scheduler,
                workers=args.workers, retry_failed=args.retry_failed, continuation=not args.cold,
                progress=None if args.quiet else progress_printer())
    if args.json:
        print_json(rep.as_dict())
    else:
        for line in rep.lines():
            print(line)
    return OK if rep.failed == 0 and rep.lost == 0 and not rep.errors else FAILED


def cmd_info(args):
    from ..library import Library  # the library (CasADi, Pinocchio): only in the command that uses it

    lib = Library(args.directory)
    if args.json:
        print_json(lib.summary())
    else:
        for line in lib.lines():
            print(line)
    return OK


def library_inputs(directory, lib=None):
    """The files of a library folder and, given its :class:`Library`, every file its index
    names (in subfolders too): inputs no output may replace."""
    folder = Path(directory)
    files = sorted(folder.iterdir()) if folder.is_dir() else []
    return files + (lib.index.files() if lib is not None else [])


def cmd_plot(args):
    from ..library import Library  # the library (CasADi, Pinocchio): only in the command that uses it
    from ..viz.library import save_library_figure  # matplotlib: only when a picture is drawn

    lib = Library(args.directory)  # a bad folder is named as such first
    path = Path(args.output) if args.output else lib.directory / f"library.{args.format}"
    inputs = [p for p in library_inputs(args.directory, lib) if p.suffix in (".csv", ".npz")]
    path = check_out(args, path, "-o/--output", inputs, explicit=args.output is not None)
    save_library_figure(lib.rows, path, fmt=args.format, title=str(lib.directory))
    if args.json:
        print_json({"files": [str(path)]})
    else:
        print(path)
    return OK


def cmd_interpolate(args):
    from ..library import Library  # the library (CasADi, Pinocchio): only in the command that uses it

    if args.output is not None:
        check_out(args, args.output, "-o/--output", library_inputs(args.directory))
    lib = Library(args.directory)  # its index names only files inside the folder
    if args.output is not None:  # nor any of them, wherever in the folder (before any work)
        check_out(args, args.output, "-o/--output", library_inputs(args.directory, lib))
    rep = lib.feasibility(args.gait, args.speed, robot=args.robot, direct=not args.no_direct)
    doc = rep.as_dict()
    if args.output is not None:
        lib.gait_at(args.gait, args.speed, robot=args.robot).save(args.output)
        doc["output"] = str(args.output)
    if args.json:
        print_json(doc)
    else:
        for line in rep.lines():
            print(line)
        if args.output is not None:
            print(f"wrote        {args.output}")
    return OK


def register(subparsers):
    from ..opt.options import MAX  # the optimizer (CasADi, Pinocchio): once the parser is built, not on import

    lsub = group(subparsers, "library", "gait libraries: speed sweeps on Dask, info, plots, "
                                        "interpolation", "library_command")
    b = lsub.add_parser("build", help="solve robots x gaits x speeds into a library folder (Dask; "
                                      "continuation in speed; resumable)")
    b.add_argument("--robot", dest="robots", default="vision60",
                   help="comma-separated built-in robots or URDF paths (default vision60)")
    b.add_argument("--gaits", default="trot", help="comma-separated gaits (default trot)")
    b.add_argument("--speeds", required=True, metavar="START:STOP:STEP",
                   help="target speeds [m/s]: START:STOP:STEP (both ends included) or S1,S2,...")
    b.add_argument("--start", type=number(0, MAX["speed"]),
                   help="speed each gait's chain starts from, solved from the seed (default: the "
                        "gait preset's speed, rounded to the sweep)")
    b.add_argument("--nodes", type=int, help="collocation intervals per domain (default 8)")
    b.add_argument("--max-iter", dest="max_iter", type=int, help="Ipopt iterations per solve")
    b.add_argument("--stabilize", action="store_true",
                   help="stabilize every solved entry (quadhzd stabilize; minutes per entry) and "
                        "record rho")
    b.add_argument("--target", type=number(0, 1, above=True),
                   help="with --stabilize: spectral radius to reach (default 0.9)")
    b.add_argument("-o", "--output", dest="directory", default="library",
                   help="library folder (default ./library); a re-run skips what is there")
    where = b.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="an existing Dask scheduler (tcp://host:port), e.g. of a dask-jobqueue "
                            "cluster; default: a local cluster")
    where.add_argument("--workers", type=positive_int,
                       help="worker processes of the local cluster (default: one per core)")
    b.add_argument("--retry-failed", dest="retry_failed", action="store_true",
                   help="solve again the entries that failed in an earlier build")
    b.add_argument("--cold", action="store_true",
                   help="no continuation: every speed from the built-in seed, each its own task")
    b.add_argument("--json", action="store_true",
                   help="print one JSON object (counts, time, failures); progress on stderr")
    b.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    b.set_defaults(func=cmd_build)
    i = lsub.add_parser("info", help="entries, failures, cheapest gait per speed")
    i.add_argument("directory", help="library folder")
    i.add_argument("--json", action="store_true", help="print one JSON object")
    i.set_defaults(func=cmd_info)
    pl = lsub.add_parser("plot", help="cost of transport, solve time and rho against speed per gait")
    pl.add_argument("directory", help="library folder")
    pl.add_argument("-o", "--output", help="picture file (default DIR/library.png; an existing one only "
                                           "with --force)")
    pl.add_argument("--force", action="store_true", help="replace the default picture if it exists")
    pl.add_argument("--format", default="png", choices=["png", "pdf"])
    pl.add_argument("--json", action="store_true", help="print one JSON object (files)")
    pl.set_defaults(func=cmd_plot)
    it = lsub.add_parser("interpolate", help="the gait at a speed blended from its two neighbouring "
                                             "entries, and how far from feasible it is")
    it.add_argument("directory", help="library folder")
    it.add_argument("--gait", required=True)
    it.add_argument("--speed", type=number(0, MAX["speed"]), required=True, help="m/s, between two entries")
    it.add_argument("--robot", help="robot name (when the library has several)")
    it.add_argument("--no-direct", dest="no_direct", action="store_true",
                    help="skip the direct solve at that speed (only the blend's residuals)")
    it.add_argument("-o", "--output", help="write the blended gait file here")
    it.add_argument("--json", action="store_true", help="print one JSON object")
    it.set_defaults(func=cmd_interpolate)
