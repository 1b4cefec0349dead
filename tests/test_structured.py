"""Per-point assembled derivatives (opt/structured.py) against CasADi's automatic derivatives.

The assembled Jacobian and Lagrangian Hessian must equal, entry by entry, what CasADi derives
from the whole (expanded) NLP, for every form of the problem, and a solve with either must reach
the same optimum.
"""

import casadi as ca
import numpy as np
import pytest

from quadhzd.hybrid import builtin_cycle
from quadhzd.model.robot import load_robot
from quadhzd.opt import ProblemOptions, SolverOptions, optimize
from quadhzd.opt.problem import GaitProblem
from quadhzd.opt.structured import block_derivative_functions, check_derivatives


@pytest.fixture(scope="module")
def robot():
    return load_robot("vision60")


@pytest.mark.parametrize("kw", [
    {},  # the HZD problem: actuated joints = Bezier outputs, durations free
    {"duration_range": None},  # fixed durations (the duration enters as a constant)
    {"closed_loop": False},  # the open-loop stage
    {"output_form": "dynamics"},  # the paper's literal output dynamics
], ids=["exact", "fixed-T", "open-loop", "output-dynamics"])
def test_assembled_derivatives_equal_casadi_automatic(robot, kw):
    problem = GaitProblem(robot, builtin_cycle("amble"), ProblemOptions(nodes=2, **kw))
    dj, dh, sj, sh = check_derivatives(problem, seed=1)
    assert dj <= 1e-11 * max(sj, 1.0), (dj, sj)
    assert dh <= 1e-11 * max(sh, 1.0), (dh, sh)


def test_chain_rule_hessian_equals_the_direct_one():
    """A lift with curvature (a division by a duration T, products of coefficients and bases)
    into a nonlinear inner function: the chain-rule Hessian equals CasADi's of the composition."""
    w, c = ca.SX.sym("w", 4), ca.SX.sym("c", 2)
    lift = ca.Function("lift", [w, c], [ca.vertcat(w[0] * c[0] + w[1] * c[1], (w[0] - w[1]) / w[3], w[2])])
    z = ca.SX.sym("z", 3)
    inner = ca.Function("inner", [z], [ca.vertcat(ca.sin(z[0]) * z[1] ** 2, z[2] * ca.exp(z[0] * z[1]))])
    fun = ca.Function("f_test", [w, c], [inner(lift(w, c))])
    _, direct = block_derivative_functions(fun)
    _, chained = block_derivative_functions(fun, (lift, inner))
    rng = np.random.default_rng(3)
    for _ in range(5):
        args = rng.uniform(0.3, 1.2, 4), rng.uniform(-1, 1, 2), rng.standard_normal(2)
        d, h = np.array(ca.densify(direct(*args))), np.array(ca.densify(chained(*args)))
        assert np.abs(d).max() > 0.1  # the test point has curvature
        np.testing.assert_allclose(h, d, rtol=0, atol=1e-12 * np.abs(d).max())
    assert chained.name() == direct.name() == "f_test_hess"


def test_trot_blocks_shared_variables_are_summed(robot):
    """The trot has four domains, impacts and a relabeling: shared alpha/T entries get sums."""
    problem = GaitProblem(robot, builtin_cycle("trot"), ProblemOptions(nodes=2))
    sd = problem.structured()
    kinds = sorted(b.name.rsplit("/", 1)[-1].split("_")[0] for b in sd.blocks)
    assert kinds == ["apex"] * 2 + ["clearance"] * 6 + ["dynamics"] * 4 + ["impact"] * 2, kinds
    dj, dh, sj, sh = check_derivatives(problem, seed=2)
    assert dj <= 1e-11 * sj and dh <= 1e-11 * sh, (dj, dh)


def test_structured_and_automatic_solves_reach_the_same_optimum(robot):
    opts = ProblemOptions(nodes=3, duration_range=None)
    a = optimize(robot, "amble", opts, SolverOptions(derivatives="structured"))
    b = optimize(robot, "amble", opts, SolverOptions(derivatives="automatic"))
    assert a.success and b.success
    assert a.stats[-1].cost == pytest.approx(b.stats[-1].cost, rel=1e-5)
    np.testing.assert_allclose(a.gait.q, b.gait.q, atol=1e-4)


def test_unknown_derivatives_option_is_one_clear_error(robot):
    with pytest.raises(ValueError, match="derivatives: expected one of 'structured', 'automatic'"):
        SolverOptions(derivatives="fast")


def test_threads_option_is_validated():
    assert SolverOptions(threads=None).threads is None
    assert SolverOptions(threads=2).threads == 2
    with pytest.raises(ValueError, match="threads: expected an integer >= 1 and <= 1024 or None"):
        SolverOptions(threads=0)
    with pytest.raises(ValueError, match="threads: expected an integer >= 1 and <= 1024 or None"):
        SolverOptions(threads=10**6)
