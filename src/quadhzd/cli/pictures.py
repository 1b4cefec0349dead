"""``quadhzd plot``, ``quadhzd animate`` and ``quadhzd view``: a gait's figures
(:func:`quadhzd.plot`), a stick-figure GIF (:func:`quadhzd.viz.animate.animate`) and a 3-D
viewer page (:func:`quadhzd.viz.viewer.page`).  Hook with ``register(subparsers)``."""

from __future__ import annotations

from pathlib import Path

from ..errors import QuadhzdError
from ..viz.viewer import page
from .common import MAX_SECONDS, OK, check_dir, check_out, gait_and_robot, in_range, number, stem


def cmd_plot(args):
    from .. import api  # the public API: loaded by the commands that call it (fast --help)

    out = check_dir(args, args.output or stem(args.file) + "_plots", "-o/--output", [args.file],
                    explicit=args.output is not None)
    res = api.plot(args.file, options=api.PlotOptions(output=out, format=args.format))
    for p in res.paths:
        print(p)
    return OK


def cmd_animate(args):
    from ..viz.animate import animate  # matplotlib: only when a picture is drawn

    in_range("--half-cycles", args.half_cycles, 1, 1000)
    in_range("--fps", args.fps, 1, 1000)
    out = check_out(args, args.output, "-o/--output", [args.file])
    gait, robot = gait_and_robot(args.file, warn=True)
    print(animate(gait, robot, out, half_cycles=args.half_cycles, fps=args.fps))
    return OK


def view_source(args):
    """``(what view shows, its robot or None, its input files, the default page)``: a gait
    file, or a library folder (its index and every gait file it names are inputs)."""
    if not Path(args.file).is_dir():
        return None, None, [args.file], stem(args.file) + "_view.html"
    from ..library import Library  # the library (CasADi, Pinocchio): only for a library folder

    if args.controller is not None:
        raise QuadhzdError(f"--controller: plays one gait file, not a library folder ({args.file})")
    source = Library(args.file)
    return source, None, source.index.files(), Path(args.file).resolve().name + "_view.html"


def cmd_view(args):
    from .. import api  # the public API: loaded by the commands that call it (fast --help)

    in_range("--half-cycles", args.half_cycles, 1, 1000)
    in_range("--fps", args.fps, 1, 1000)
    if args.controller is not None:
        from ..playback.run import PLAYBACK_CONTROLLERS  # the playback package (CasADi, Pinocchio, SciPy)

        if args.controller not in PLAYBACK_CONTROLLERS:
            raise QuadhzdError(f"--controller: expected one of {', '.join(PLAYBACK_CONTROLLERS)}, "
                               f"got {args.controller!r}")
    source, robot, inputs, default = view_source(args)
    out = check_out(args, args.output or default, "-o/--output", inputs, explicit=args.output is not None)
    run = None
    if source is None:
        source, robot = gait_and_robot(args.file, warn=True)
        if args.controller is not None:
            options = api.PlaybackOptions(seconds=args.seconds, controller=args.controller)
            run = api.playback(source, robot, options=options).run  # warned above: no callback
    result = page(source, robot, run=run, half_cycles=args.half_cycles, fps=args.fps)
    result.save(out)
    n = len(result.entries)
    print(f"{out}: {result.title}" + (f", {n} entries to pick from" if n > 1 else "")
          + f" ({len(result.html) / 1e6:.1f} MB, opens without a server)")
    return OK


def register(sub):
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
