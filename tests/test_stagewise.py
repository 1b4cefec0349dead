"""The stage-wise form of the gait NLP (quadhzd.opt.stagewise) and FATROP on it (issue 31).

The oracle of the stage-wise NLP is the original NLP: at a point lifted from the original's,
every original row must have the same value in the stage-wise NLP, every gap-closing row must
vanish and the cost must be the same; the structure FATROP needs (rows within a stage, gap rows
with an identity on the next states, a Hessian block diagonal by stage) is checked on the
assembled derivatives, which are checked against CasADi's automatic ones.  FATROP's optimum is
checked against Ipopt's on the same problem and with the independent Pinocchio re-check.
"""

import casadi as ca
import numpy as np
import pytest

from quadhzd.errors import OptionsError
from quadhzd.hybrid import builtin_cycle
from quadhzd.model.robot import load_robot
from quadhzd.opt import GaitProblem, GaitSolver, ProblemOptions, SolverOptions, optimize
from quadhzd.opt.fatrop import stage_functions
from quadhzd.opt.stagewise import StagewiseNLP
from quadhzd.opt.verify import check_gait


@pytest.fixture(scope="module")
def robot():
    return load_robot("vision60")


# single domain (pace: the periodic edge is the impact of the domain with itself), a flight
# domain (gallop), four domains with lift-offs and strikes (trot), a two-domain walk with the
# fixed-duration, trapezoidal, open-loop and output-dynamics variants of the problem
CASES = [("pace", {}), ("gallop", {}), ("trot", {}), ("walk", {"duration_range": None}),
         ("walk", {"transcription": "trapezoidal"}), ("walk", {"closed_loop": False}),
         ("walk", {"output_form": "dynamics"})]


@pytest.mark.parametrize("gait, extra", CASES, ids=[f"{g}-{'-'.join(e) or 'default'}" for g, e in CASES])
def test_every_row_of_the_stagewise_nlp_is_the_original_row_at_a_lifted_point(robot, gait, extra):
    p = GaitProblem(robot, builtin_cycle(gait), ProblemOptions(nodes=3, **extra))
    s = StagewiseNLP(p)
    x0, *_ = p.bounds()
    x = x0 + 1e-2 * np.random.default_rng(1).standard_normal(x0.shape)
    g_orig, f_orig = (np.array(v).ravel() for v in ca.Function("o", [p.x], [p.g, p.f])(x))
    z = s.lift(x)
    g, f = (np.array(v).ravel() for v in ca.Function("s", [s.z], [s.g, s.f])(z))
    scale = 1.0 + np.abs(g_orig)
    np.testing.assert_allclose(s.original_g(g), g_orig, rtol=0, atol=1e-12 * scale.max())
    np.testing.assert_allclose(g[s.orig_row < 0], 0.0, atol=1e-12)  # the copies and the carry agree
    np.testing.assert_allclose(f, f_orig, rtol=1e-12)
    np.testing.assert_array_equal(s.original(z), x)
    assert s.ng == g_orig.size + sum(s.nx[1:])  # the original rows and one gap row per next state
    # the bounds: every original variable's on its home copy, the rows' their original ones
    _, lbz, ubz, lbg, ubg = s.bounds()
    _, lbx, ubx, lbo, ubo = p.bounds()
    np.testing.assert_array_equal(lbz[s.home], lbx)
    np.testing.assert_array_equal(ubz[s.home], ubx)
    np.testing.assert_array_equal(s.original_g(lbg), lbo)
    np.testing.assert_array_equal(s.original_g(ubg), ubo)


def test_a_lifted_point_that_is_not_consistent_violates_the_gap_rows(robot):
    """The gap rows are the link between copies: a copy moved alone must show in them."""
    p = GaitProblem(robot, builtin_cycle("walk"), ProblemOptions(nodes=3))
    s = StagewiseNLP(p)
    z = s.lift(p.bounds()[0])
    copies = np.flatnonzero((s.source >= 0) & (np.arange(s.nz) != s.home[np.maximum(s.source, 0)]))
    z[copies[len(copies) // 2]] += 0.1
    g = np.array(ca.Function("s", [s.z], [s.g])(z)).ravel()
    assert np.abs(g[s.orig_row < 0]).max() == pytest.approx(0.1)


def test_the_assembled_derivatives_have_the_stage_structure_and_match_casadis(robot):
    p = GaitProblem(robot, builtin_cycle("amble"), ProblemOptions(nodes=2))
    s = StagewiseNLP(p)
    grad_f, jac, hess, _, _ = stage_functions(s)  # raises unless the structure is FATROP's
    rng = np.random.default_rng(2)
    z = s.lift(p.bounds()[0] + 1e-2 * rng.standard_normal(p.x.shape[0]))
    lam = rng.standard_normal(s.ng)
    J = np.array(ca.densify(jac(z, [])[1]))
    grad_l, H = (np.array(ca.densify(v)) for v in hess(z, [], 0.7, lam))
    nlp = ca.Function("nlp", [s.z], [s.f, s.g]).expand()
    zs = ca.SX.sym("z", s.nz)
    fs, gs = nlp(zs)
    lag = 0.7 * fs + ca.dot(ca.DM(lam), gs)
    auto = ca.Function("auto", [zs], [ca.jacobian(gs, zs), ca.gradient(lag, zs), ca.hessian(lag, zs)[0],
                                      ca.gradient(fs, zs)])
    J_a, g_a, H_a, gf_a = (np.array(ca.densify(v)) for v in auto(z))
    np.testing.assert_allclose(J, J_a, atol=1e-9 * np.abs(J_a).max())
    np.testing.assert_allclose(grad_l.ravel(), g_a.ravel(), atol=1e-9 * np.abs(g_a).max())
    np.testing.assert_allclose(H, H_a, atol=1e-9 * np.abs(H_a).max())
    np.testing.assert_allclose(np.array(grad_f(z, [])).ravel(), gf_a.ravel(), atol=1e-12)
    # the gap rows read the next stage's states with coefficient 1
    gap = np.flatnonzero(s.orig_row < 0)
    nxt = [s.offsets[k + 1] + i for k in range(len(s.stages) - 1) for i in range(s.nx[k + 1])]
    np.testing.assert_array_equal(J[gap, nxt], 1.0)


def test_the_structure_check_refuses_a_hessian_that_couples_stages(robot):
    p = GaitProblem(robot, builtin_cycle("amble"), ProblemOptions(nodes=2))
    s = StagewiseNLP(p)
    _, jac, hess, _, _ = stage_functions(s)
    with pytest.raises(AssertionError, match="couple two stages"):
        s.check_structure(jac.sparsity_out(1), ca.Sparsity.dense(s.nz, s.nz))
    with pytest.raises(AssertionError, match="outside their stage"):
        s.check_structure(ca.Sparsity.dense(s.ng, s.nz), hess.sparsity_out(1))


def test_an_unknown_solver_is_refused_naming_the_field():
    with pytest.raises(OptionsError) as info:
        SolverOptions(solver="snopt")
    assert info.value.field == "solver" and str(info.value).startswith("solver: expected one of 'ipopt', 'fatrop'")
    for name, value in (("fatrop", [1]), ("max_time", -1.0), ("max_time", 1e9)):
        with pytest.raises(OptionsError) as info:
            SolverOptions(**{name: value})
        assert info.value.field == name


def test_fatrop_reaches_ipopts_optimum_with_fixed_durations(robot):
    """One of the small problems FATROP converges on (docs/results.md): a pace at 2 intervals
    per domain with fixed durations (the amble and the walk too, in 17 s each).  Its solution is
    Ipopt's optimum to FATROP's tolerances: Ipopt started from it ends at Ipopt's own optimum in
    a few iterations, and it passes the independent Pinocchio re-check within the tolerance
    FATROP was given (1e-6 on rows scaled by 1 / (m g / 10))."""
    options = ProblemOptions(nodes=2, duration_range=None)
    ref = optimize(robot, "pace", options, SolverOptions())
    res = optimize(robot, "pace", options, SolverOptions(solver="fatrop", max_time=300))
    assert ref.success and res.success, (res.status, res.worst)
    st = res.stats[-1]
    assert st.solver == "fatrop" and st.t_linear is not None and 0 < st.t_linear < st.wall_time
    assert res.gait.meta["provenance"]["solver"] == "fatrop"
    assert res.gait.meta["provenance"]["fatrop_options"]["linsol_lu_fact_tol"] == 1e-3
    assert st.cost == pytest.approx(ref.stats[-1].cost, rel=2e-5)
    np.testing.assert_allclose(res.gait.q, ref.gait.q, atol=5e-3)
    polished = GaitSolver(robot, "pace", options, SolverOptions()).solve(None, res.gait)
    assert polished.success and polished.stats[-1].iterations <= 15
    assert polished.stats[-1].cost == pytest.approx(ref.stats[-1].cost, rel=1e-7)
    np.testing.assert_allclose(polished.gait.q, ref.gait.q, atol=1e-4)
    tol = 3 * 1e-6 * robot.mass * 9.81 / 10  # N m and m/s^2: FATROP's constr_viol_tol, unscaled
    chk = check_gait(robot, res.gait)
    assert chk["dynamics"] < tol and chk["contact_acc"] < tol
    assert chk["impact"] < tol and chk["periodic"] < 1e-5
    assert chk["friction"] < 1e-5 and chk["unilateral"] < 1e-6 and chk["torque"] < 1e-6


def test_a_fatrop_solve_that_does_not_finish_in_time_is_a_failed_solve(robot):
    """FATROP can loop inside one iteration on these NLPs: the solve runs in a child process
    that is ended at max_time, and the result is a failure naming the limit, not a hang."""
    res = optimize(robot, "amble", ProblemOptions(nodes=2), SolverOptions(solver="fatrop", max_time=0.5))
    assert not res.success and res.status == "Time_Limit_Exceeded"
    assert res.stats[-1].wall_time < 30


def test_the_solver_flag_of_optimize(tmp_path, monkeypatch):
    """``--solver`` reaches SolverOptions; an unknown one is one line naming the flag, exit 2."""
    from clicontract import assert_one_line_error, run

    code, _, err = run(["optimize", "--gait", "walk", "--solver", "snopt", "-q"], tmp_path)
    line = assert_one_line_error(code, err, "--solver", "snopt")
    assert "ipopt" in line and "fatrop" in line
    seen = []

    def stub(cycle, robot, *, options=None, solver=None, warm=None, callbacks=None):
        seen.append(solver)
        raise KeyboardInterrupt  # stop here: the flag has arrived

    monkeypatch.setattr("quadhzd.api.optimize", stub)
    code, _, err = run(["optimize", "--gait", "walk", "--solver", "fatrop", "-q", "-o", "w.npz"], tmp_path)
    assert code == 130 and seen and seen[0].solver == "fatrop", err
    assert list(tmp_path.iterdir()) == []  # nothing written
