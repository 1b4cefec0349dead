"""Flight domains (no stance feet) in the NLP's seed and structure: fast checks, no solve."""

import numpy as np
import pytest

from quadhzd.hybrid import Domain, Edge, GaitCycle, builtin_cycle, gallop
from quadhzd.model.robot import LEGS, load_robot
from quadhzd.opt import ProblemOptions
from quadhzd.opt.problem import GaitProblem
from quadhzd.opt.seed import body_height_offset, seed_trajectory


@pytest.fixture(scope="module")
def robot():
    return load_robot("vision60")


def test_sketch_body_is_ballistic_in_flight_and_periodic():
    """The sketch's body height: -g in the flight domain, a constant upward acceleration in the
    supported ones, periodic over the half cycle with zero mean (the pronk failed from a seed
    that held the body at the nominal height through its flight)."""
    cycle, durations = gallop(), np.array([0.1, 0.1, 0.1, 0.1, 0.05])
    period = durations.sum()
    z = lambda t: body_height_offset(cycle, durations, t)  # noqa: E731
    h = 1e-4
    acc = lambda t: (z(t + h) - 2 * z(t) + z(t - h)) / h**2  # noqa: E731
    assert acc(0.425) == pytest.approx(-9.81, rel=1e-6)  # in flight
    assert acc(0.2) == pytest.approx(9.81 * 0.05 / 0.4, rel=1e-6)  # supported
    assert z(0.0) == pytest.approx(z(period), abs=1e-12)
    vel = lambda t: (z(t + h) - z(t - h)) / (2 * h)  # noqa: E731
    assert vel(h) == pytest.approx(vel(period - h), abs=1e-2)  # continuous through the period
    ts = np.linspace(0.0, period, 20001)
    assert abs(np.trapezoid([z(t) for t in ts], ts) / period) < 1e-8


@pytest.mark.parametrize("name", ["walk", "amble", "trot", "pace", "bound"])
def test_sketch_of_a_gait_without_flight_keeps_the_nominal_height(robot, name):
    cycle = builtin_cycle(name)
    assert body_height_offset(cycle, [0.2] * len(cycle.domains), 0.13) == 0.0
    taus = [np.linspace(0.0, 1.0, 3)] * len(cycle.domains)
    seed = seed_trajectory(robot, cycle, [0.2] * len(cycle.domains), 0.3, 0.05, taus)
    assert all(np.allclose(s["q"][:, 2], robot.q_nominal[2]) for s in seed)


def test_closed_loop_rejects_more_outputs_than_the_stance_leaves(robot):
    """Four feet leave 6 degrees of freedom: 12 acting motors over-determine the closed loop
    (the pronk with every motor on stalled near 1e-6 violation, never converging); open loop
    has no outputs and is fine."""
    hop = lambda motors: GaitCycle("hop", (Domain("D1", LEGS, motors), Domain("F1", ())),  # noqa: E731
                                   (Edge("D1", "F1", lift=LEGS), Edge("F1", "D1", strike=LEGS, relabel=True)),
                                   allow_flight=True)
    with pytest.raises(ValueError, match="domain D1: 12 motors act but its 4 stance feet leave 6 "
                                         "degrees of freedom.*at least 6 motors off"):
        GaitProblem(robot, hop(None), ProblemOptions(nodes=2))
    GaitProblem(robot, hop(None), ProblemOptions(nodes=2, closed_loop=False))
    six = (False, True, True) * 2 + (False, False, True) * 2
    p = GaitProblem(robot, hop(six), ProblemOptions(nodes=2))
    assert "hop/F1/dynamics" in {name for name, _, _ in p.b.gblocks}
