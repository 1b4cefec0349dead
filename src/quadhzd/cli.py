"""The ``quadhzd`` command line.  It parses arguments and calls the public API, nothing else.

Exit codes: 0 success, 1 a computation that did not succeed (failed solve, unstable result),
2 bad input (unknown robot or gait, missing or malformed file, bad option): a one-line message
on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import sys

from . import __version__
from .errors import QuadhzdError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, like every other bad-input path
        self.exit(2, f"{self.prog}: error: {message}\n")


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
    from .robot import BUILTINS

    for spec in BUILTINS.values():
        print(f"{spec.name:<10} {spec.description}")
    return 0


def cmd_robot_info(args):
    from .robot import load_robot

    robot = load_robot(args.robot, feet=_feet_option(args.feet))
    print(robot.info())
    return 0


COMMANDS = {}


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
    p.set_defaults(func=lambda a: (p.print_help(), 2)[1])

    for register in COMMANDS.values():
        register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except QuadhzdError as exc:
        print(f"quadhzd: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("quadhzd: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
