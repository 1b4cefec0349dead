"""``quadhzd robots`` and ``quadhzd robot info``: the built-in robots and a robot model's summary
(:func:`quadhzd.load_robot`).  Hook with ``register(subparsers)``."""

from __future__ import annotations

from ..errors import QuadhzdError
from .common import OK, group


def feet_option(text):
    """``--feet FL=frame,FR=frame,...`` as a dict (None when not given)."""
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
    from ..model.robot import BUILTINS  # Pinocchio: only when the robots are listed

    for spec in BUILTINS.values():
        print(f"{spec.name:<10} {spec.description}")
    return OK


def cmd_robot_info(args):
    from .. import load_robot  # Pinocchio: only when a robot is loaded

    print(load_robot(args.robot, feet=feet_option(args.feet)).info())
    return OK


def register(sub):
    p = sub.add_parser("robots", help="list the built-in robots")
    p.set_defaults(func=cmd_robots)
    rsub = group(sub, "robot", "robot model commands", "robot_command")
    info = rsub.add_parser("info", help="DOF, mass, standing height, joints with limits, feet")
    info.add_argument("robot", help="built-in name (see `quadhzd robots`) or path to a URDF")
    info.add_argument("--feet", help="foot frames for a URDF: FL=frame,FR=frame,RL=frame,RR=frame")
    info.set_defaults(func=cmd_robot_info)
