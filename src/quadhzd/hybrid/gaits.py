"""The built-in gait cycles (half cycles closed by the left/right relabeling); a cycle named on the
command line (a preset, a JSON file or a gait file) is read by :func:`quadhzd.io.cycles.cycle_from`."""

from __future__ import annotations

from ..model.robot import LEGS
from .cycle import Domain, Edge, GaitCycle


def walk() -> GaitCycle:
    """Walk 2x2: triple support only; swing FL, then RR (lateral sequence), then mirror."""
    return GaitCycle("walk", (Domain("D1", ("FR", "RL", "RR")), Domain("D2", ("FL", "FR", "RL"))),
                     (Edge("D1", "D2", strike=("FL",), lift=("RR",)),
                      Edge("D2", "D1", strike=("RR",), lift=("FR",), relabel=True)))


def amble() -> GaitCycle:
    """Amble 2x2: a lateral pair then a diagonal pair (duty factor 0.5), then mirror."""
    return GaitCycle("amble", (Domain("D1", ("FL", "RL")), Domain("D2", ("FL", "RR"))),
                     (Edge("D1", "D2", strike=("RR",), lift=("RL",)),
                      Edge("D2", "D1", strike=("FR",), lift=("FL",), relabel=True)))


def trot() -> GaitCycle:
    """Trot 4x2: {FL,RR} -> FR strikes -> FL lifts -> RL strikes -> RR lifts (mirrored start)."""
    return GaitCycle("trot", (Domain("D1", ("FL", "RR")), Domain("D2", ("FL", "FR", "RR")),
                              Domain("D3", ("FR", "RR")), Domain("D4", ("FR", "RL", "RR"))),
                     (Edge("D1", "D2", strike=("FR",)), Edge("D2", "D3", lift=("FL",)),
                      Edge("D3", "D4", strike=("RL",)), Edge("D4", "D1", lift=("RR",), relabel=True)))


def pace() -> GaitCycle:
    """Pace 1x2: the left pair (FL, RL) stands while the right pair swings; both pairs exchange
    at once (two strikes, two lift-offs), then mirror."""
    return GaitCycle("pace", (Domain("D1", ("FL", "RL")),),
                     (Edge("D1", "D1", strike=("FR", "RR"), lift=("FL", "RL"), relabel=True),))


def bound() -> GaitCycle:
    """Bound 2x2: the front pair, then the rear pair, each exchange at once; the second half
    cycle is the mirror image (the relabeling leaves both pairs as they are)."""
    return GaitCycle("bound", (Domain("D1", ("FL", "FR")), Domain("D2", ("RL", "RR"))),
                     (Edge("D1", "D2", strike=("RL", "RR"), lift=("FL", "FR")),
                      Edge("D2", "D1", strike=("FL", "FR"), lift=("RL", "RR"), relabel=True)))


def gallop() -> GaitCycle:
    """Transverse gallop 5x2 with a flight phase: the rear feet strike one after the other (RL,
    then RR), then the front feet (FL, then FR), each exchanging with the previous foot at once
    (single support throughout), then FR lifts into a flight domain with no stance feet, which
    ends when the first rear foot strikes.

    The relabeling at the flight's end makes the next stride the mirror image (RR, RL, FR, FL):
    a transverse gallop is not left/right symmetric within one stride, so the half cycle here is
    one whole stride, and the lead changes every stride (as the bound's half cycle is one
    stride, mirrored).  Single support leaves every motor on (default_motors), underactuation 3.
    """
    return GaitCycle("gallop", (Domain("D1", ("RL",)), Domain("D2", ("RR",)), Domain("D3", ("FL",)),
                                Domain("D4", ("FR",)), Domain("F1", ())),
                     (Edge("D1", "D2", strike=("RR",), lift=("RL",)),
                      Edge("D2", "D3", strike=("FL",), lift=("RR",)),
                      Edge("D3", "D4", strike=("FR",), lift=("FL",)),
                      Edge("D4", "F1", lift=("FR",)),
                      Edge("F1", "D1", strike=("RR",), relabel=True)),
                     allow_flight=True)


def pronk() -> GaitCycle:
    """Pronk 2x2: all four feet stand, lift at once into a flight domain with no stance feet,
    and strike at once; then mirror (the relabeling keeps the stance, so the mirror is a mirror
    image of the motion only, as in the bound).

    Four feet leave 6 degrees of freedom, so 6 motors act in the stance (with all 12 on, the
    outputs over-determine it: ``GaitProblem`` rejects that): every hip roll is off and, as in
    the bound's pairs, the right leg's hip pitch of the front and of the rear pair (FR, RR).
    """
    stance_motors = (False, True, True, False, False, True, False, True, True, False, False, True)
    return GaitCycle("pronk", (Domain("D1", LEGS, stance_motors), Domain("F1", ())),
                     (Edge("D1", "F1", lift=LEGS), Edge("F1", "D1", strike=LEGS, relabel=True)),
                     allow_flight=True)


def standing() -> GaitCycle:
    """Four feet on the ground, one domain, no transition but the relabeling (for tests)."""
    return GaitCycle("stand", (Domain("D1", LEGS),), (Edge("D1", "D1", relabel=True),))


GAITS = {"walk": walk, "amble": amble, "trot": trot, "pace": pace, "bound": bound, "gallop": gallop,
         "pronk": pronk}

# each preset's nominal durations per domain [s] and mean forward speed [m/s]: the defaults of
# its NLP (quadhzd.opt.ProblemOptions' durations and speed)
DEFAULTS = {
    "walk": ((0.30, 0.30), 0.20),
    "amble": ((0.20, 0.20), 0.30),
    "trot": ((0.15, 0.05, 0.15, 0.05), 0.40),
    "pace": ((0.20,), 0.30),
    "bound": ((0.15, 0.15), 0.40),
    "gallop": ((0.10, 0.10, 0.10, 0.10, 0.05), 1.00),  # RL, RR, FL, FR single support, flight
    "pronk": ((0.20, 0.15), 0.40),  # four feet, flight
}
OTHER_DURATION, OTHER_SPEED = 0.2, 0.3  # any other cycle: 0.2 s per domain at 0.3 m/s


def gait_defaults(cycle) -> tuple:
    """(durations per domain, speed) of a cycle: its preset's (by name, if it has as many
    domains), else :data:`OTHER_DURATION` per domain at :data:`OTHER_SPEED`."""
    durations, speed = DEFAULTS.get(cycle.name, ((OTHER_DURATION,) * len(cycle.domains), OTHER_SPEED))
    if len(durations) != len(cycle.domains):
        durations = (OTHER_DURATION,) * len(cycle.domains)
    return tuple(durations), speed


def builtin_cycle(name) -> GaitCycle:
    if name not in GAITS:
        raise ValueError(f"gait: unknown gait '{name}' (expected one of {', '.join(GAITS)})")
    return GAITS[name]()
