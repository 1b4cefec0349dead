"""One guard definition (quadhzd.hybrid.Guard), its transversality in designed gaits, and the
convergence rule of the nonlinear checks."""

from pathlib import Path

import numpy as np
import pytest

from quadhzd.hybrid import amble, edge_guard, standing, trot, walk
from quadhzd.io.gaitfile import Gait
from quadhzd.model.robot import load_robot
from quadhzd.opt.verify import guard_transversality

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def robot():
    return load_robot("vision60")


def test_edge_guards_of_the_builtin_cycles():
    assert [(g.kind, g.foot) for g in map(edge_guard, trot().edges)] == [
        ("strike", "FR"), ("liftoff", "FL"), ("strike", "RL"), ("liftoff", "RR")]
    # an edge that strikes and lifts at once is a strike guard: the lifting foot leaves at the impact
    assert [(g.kind, g.foot) for g in map(edge_guard, walk().edges)] == [("strike", "FL"), ("strike", "RR")]
    assert all(g.kind == "strike" for g in map(edge_guard, amble().edges))
    with pytest.raises(ValueError, match="no guard"):
        edge_guard(standing().edges[0])


def test_guard_transversality_with_pinocchio_numerics(robot):
    g = Gait.load(DATA / "vision60_trot_n5.npz")
    rows = guard_transversality(robot, g)
    assert [r["kind"] for r in rows] == ["strike", "liftoff", "strike", "liftoff"]
    mg = robot.mass * 9.81
    for r in rows:
        assert r["rate"] < 0, r
        if r["kind"] == "strike":  # at the ground, moving down
            assert abs(r["value"]) < 1e-6 and r["rate"] < -0.05
        else:  # force zero, falling steeply (the force is recomputed from q, dq, u)
            assert abs(r["value"]) < 1e-3 * mg and r["rate"] < -2 * mg


def test_liftoff_rate_rows_in_the_nlp(robot):
    from quadhzd.hybrid import trot as trot_cycle
    from quadhzd.opt import ProblemOptions
    from quadhzd.opt.problem import GaitProblem

    p = GaitProblem(robot, trot_cycle(), ProblemOptions(nodes=3, liftoff_rate=3.0, strike_speed=0.2))
    names = {name: (a, z) for name, a, z in p.b.gblocks}
    for dom in ("D2", "D4"):
        a, z = names[f"trot/{dom}/liftoff_rate"]
        assert z - a == 1
        assert np.concatenate(p.b.ubg)[a] == -3.0
    a, z = names["trot/D1/guard"]
    assert np.concatenate(p.b.ubg)[z - 1] == -0.2  # vertical touchdown speed
    with pytest.raises(ValueError, match="liftoff_rate"):
        ProblemOptions(liftoff_rate=float("nan"))


def test_convergence_rule():
    from quadhzd.stability.verification import converged

    falling = list(0.1 * 0.8 ** np.arange(21))
    assert converged(falling, 20)
    assert not converged(falling[:15], 20)  # the run stopped early
    assert not converged([0.1] * 21, 20)  # not falling
    # drifting back up after an early dip is not convergence
    assert not converged([0.1, 0.01] + [0.02] * 19, 20)
    # at the integration floor: noise around 1e-8 after a fast fall counts
    floor = [0.1, 1e-4, 1e-6] + list(3e-8 + 1e-9 * np.sin(np.arange(18)))
    assert converged(floor, 20)
    assert not converged([0.1] * 20 + [float("nan")], 20)
