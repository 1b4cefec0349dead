"""Gait optimization (issue 4), fast settings: a Vision 60 amble at few collocation points.

The solution is re-checked with Pinocchio's numerics (not the CasADi code that the NLP uses),
re-simulated with the IO controller, solved again with the trapezoidal transcription, and
round-tripped through the gait file.
"""

import json
import subprocess
import sys

import numpy as np
import pytest

from quadhzd.hybrid import builtin_cycle
from quadhzd.io.gaitfile import Gait
from quadhzd.model.bezier import bezier
from quadhzd.model.robot import load_robot
from quadhzd.opt import ProblemOptions, SolverOptions, optimize
from quadhzd.opt.problem import GaitProblem, swing_phases
from quadhzd.opt.verify import check_gait
from quadhzd.sim.control import BezierOutputs, IOController
from quadhzd.sim.simulate import simulate

NODES = 4


@pytest.fixture(scope="module")
def robot():
    return load_robot("vision60")


@pytest.fixture(scope="module")
def amble(robot):
    res = optimize(robot, "amble", ProblemOptions(nodes=NODES, duration_range=None),
                   SolverOptions(open_loop_first=True))
    assert res.success, (res.status, res.worst)
    return res


def test_reduced_amble_converges_from_the_builtin_seed(amble):
    labels = [s.label for s in amble.stats]
    assert labels == ["open-loop", "closed-loop"]  # the paper's heuristic
    assert all(s.status == "Solve_Succeeded" for s in amble.stats)
    g = amble.gait
    assert g.success and g.meta["solver"]["iterations"] > 0
    assert abs(g.meta["mean_speed"] - 0.3) < 1e-6


def test_solution_satisfies_the_physics_in_pinocchio_numerics(robot, amble):
    res = check_gait(robot, amble.gait)
    assert res["dynamics"] < 1e-4  # N m, Ipopt's tolerance on scaled rows
    assert res["contact_acc"] < 1e-5
    assert res["stance_height"] < 2e-3 and res["stance_velocity"] < 2e-2  # discretization drift
    assert res["friction"] < 1e-5 and res["unilateral"] < 1e-6 and res["torque"] < 1e-6
    assert res["swing_height"] < 2e-3  # only at lift-off points, which carry the stance drift
    assert res["impact"] < 1e-6 and res["periodic"] < 1e-6


def test_actuated_joints_follow_the_bezier_outputs_exactly(robot, amble):
    g = amble.gait
    for v, d in enumerate(g.meta["domains"]):
        rows = np.flatnonzero(g.domain == v)
        mask = np.array(d["actuated"])
        tau = (g.t[rows] - d["t0"]) / d["duration"]
        for k, tk in zip(rows, tau):
            np.testing.assert_allclose(bezier(g.alpha[v], tk)[mask], g.q[k, 6:][mask], atol=1e-9)


def test_resimulation_with_the_io_controller_reproduces_the_gait(robot, amble):
    g = amble.gait
    cycle = builtin_cycle("amble")
    ctl = IOController(robot, cycle, BezierOutputs(g.alpha, [d["duration"] for d in g.meta["domains"]]), g.epsilon)
    tr = simulate(robot, cycle, ctl, np.concatenate([g.q[0], g.dq[0]]), steps=1, switching="time")
    assert tr.ok, tr.reason
    designed = np.concatenate([g.q, g.dq], axis=1)
    err = max(np.abs(np.interp(g.t, tr.t, tr.x[:, k]) - designed[:, k]).max() for k in range(18))
    assert err < 1e-2  # rad / m: the collocation error at 4 intervals per domain


def test_hermite_simpson_and_trapezoidal_agree_within_discretization_error(robot, amble):
    trap = optimize(robot, "amble", ProblemOptions(nodes=2 * NODES, transcription="trapezoidal",
                                                   duration_range=None), warm=amble.gait)
    assert trap.success, trap.worst
    a, b = amble.gait, trap.gait
    assert b.meta["transcription"] == "trapezoidal"
    # same objective within a few percent (second- vs fourth-order quadrature and dynamics)
    assert abs(a.meta["solver"]["cost"] - b.meta["solver"]["cost"]) < 0.05 * a.meta["solver"]["cost"]
    diff = np.array([np.interp(a.t, b.t, b.q[:, k]) - a.q[:, k] for k in range(18)])
    assert np.abs(diff[2]).max() < 0.01  # body height [m]
    assert np.abs(diff[4:6]).max() < 0.1  # body pitch and roll [rad] (4 HS vs 8 trapezoidal intervals)
    # the light swing legs are weakly determined by the torque cost: compare them on average
    assert np.sqrt((diff[6:] ** 2).mean()) < 0.15


def test_gait_file_round_trips(amble, tmp_path):
    path = tmp_path / "amble.npz"
    amble.gait.save(path)
    back = Gait.load(path)
    for key in ("t", "q", "dq", "ddq", "u", "lam", "alpha", "domain"):
        np.testing.assert_array_equal(getattr(back, key), getattr(amble.gait, key))
    assert back.meta == amble.gait.meta and back.gait == "amble" and back.robot == "vision60"
    assert len(back.urdf_sha256) == 64


def test_named_blocks_and_swing_windows(robot):
    p = GaitProblem(robot, builtin_cycle("trot"), ProblemOptions(nodes=3))
    names = {name for name, _, _ in p.b.gblocks}
    for block in ("trot/D1/dynamics", "trot/D2/friction", "trot/D1/guard", "trot/D2/apex_RL",
                  "trot/D1->D2/impact", "trot/D4->D1/periodic", "trot/D3/clearance_FL"):
        assert block in names
    phases = swing_phases(builtin_cycle("trot"), [0.15, 0.05, 0.15, 0.05], p.taus)
    # FR swings from the FL lift-off mirrored (D3, D4) into D1 and strikes at the end of D1
    assert phases[(0, len(p.taus[0]) - 1, "FR")][0] == pytest.approx(1.0)
    assert phases[(2, 0, "FL")][0] == pytest.approx(0.0)
    assert phases[(0, 0, "FR")][1] == phases[(2, 0, "FL")][1]  # one window up to the mirror


def test_the_solution_carries_ipopts_own_cost_and_constraint_values(robot):
    """The solver skips CasADi's recomputation of f, g and the multipliers after the solve
    (``no_nlp_grad``): what it returns must still be the NLP's values at the returned x."""
    import casadi as ca

    from quadhzd.opt.solve import _Ipopt, emitter

    p = GaitProblem(robot, builtin_cycle("amble"), ProblemOptions(nodes=3))
    solver = _Ipopt(p, SolverOptions(max_iter=4, compile="never"), "t", emitter(None))
    x0, lbx, ubx, lbg, ubg = p.bounds()
    sol = solver.nlpsol(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    x = np.array(sol["x"]).ravel()
    assert np.abs(x - x0).max() > 1e-6  # it moved
    f_g = ca.Function("fg", [p.x], [p.f, p.g])
    f, g = (np.array(v).ravel() for v in f_g(x))
    np.testing.assert_allclose(np.array(sol["g"]).ravel(), g, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(float(sol["f"]), f[0], rtol=1e-12)
    lam_x = np.array(sol["lam_x"]).ravel()  # Ipopt's bound multipliers: zero on free variables
    assert np.all(lam_x[np.isinf(lbx) & np.isinf(ubx)] == 0.0) and np.abs(lam_x).max() > 0.0


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "quadhzd.cli", *args], capture_output=True, text=True)


def test_failed_solve_exits_1_names_blocks_and_writes_no_success_file(tmp_path):
    out, failed = tmp_path / "g.npz", tmp_path / "failed.npz"
    res = run_cli("optimize", "--gait", "amble", "--nodes", "3", "--max-iter", "3", "-q", "-o", str(out),
                  "--save-failed", str(failed))
    assert res.returncode == 1, res.stdout + res.stderr
    assert "largest constraint violations" in res.stdout and "amble/D" in res.stdout
    assert not out.exists()
    g = Gait.load(failed)
    assert g.meta["solver"]["success"] is False and not g.success


@pytest.mark.parametrize("args, message", [
    (["--gait", "canter"], "invalid choice: 'canter'"),
    (["--speed", "-1"], "--speed: expected a number >= 0"),
    (["--mu", "0"], "--mu: expected a number > 0"),
    (["--robot", "nosuchrobot"], "unknown robot 'nosuchrobot'"),
    (["--nodes", "1"], "--nodes: expected an integer >= 2"),
])
def test_bad_options_exit_2_with_one_line(args, message):
    res = run_cli("optimize", *args)
    assert res.returncode == 2 and message in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_info_prints_summary_and_rejects_bad_files(amble, tmp_path):
    path = tmp_path / "a.npz"
    amble.gait.save(path)
    res = run_cli("info", str(path))
    assert res.returncode == 0 and "amble" in res.stdout and "max |u|" in res.stdout
    bad = tmp_path / "bad.npz"
    bad.write_text("not a gait")
    res = run_cli("info", str(bad))
    assert res.returncode == 2 and str(bad) in res.stderr and "Traceback" not in res.stderr


def test_gait_solver_reuses_its_nlp_across_speeds_and_matches_a_fresh_solve(robot, amble):
    """A speed sweep builds the NLP and Ipopt once (the speed is a fixed variable): a solve by the
    reused solver equals a solver built for that speed alone, the retargeted initial point is the
    builder's, and a retarget may not change any option but the speed."""
    from dataclasses import replace

    from quadhzd.opt import GaitSolver
    from quadhzd.opt.solve import warm_start_from_gait

    options = ProblemOptions(nodes=NODES, duration_range=None)
    sweep = GaitSolver(robot, "amble", options)
    first = sweep.solve(0.32, amble.gait)
    second = sweep.solve(0.34, first.gait)
    assert first.success and second.success
    assert len(sweep._ipopt) == 1 and sweep._ipopt[True].runs == 2  # built once, run twice
    assert second.stats[0].t_setup < 0.5 * first.stats[0].t_setup  # the second paid no build
    assert abs(second.gait.meta["mean_speed"] - 0.34) < 1e-6
    assert second.gait.meta["options"]["speed"] == 0.34
    fresh = optimize(robot, "amble", replace(options, speed=0.34), warm=first.gait)
    assert fresh.stats[0].iterations == second.stats[0].iterations
    np.testing.assert_allclose(second.gait.q, fresh.gait.q, atol=1e-9)
    np.testing.assert_allclose(second.gait.u, fresh.gait.u, atol=1e-7)
    # the initial point of a retarget is built by the same code as the builder's
    base = sweep._problem
    guess = warm_start_from_gait(first.gait, base.cycle, base.taus)
    moved = base.retarget(replace(options, speed=0.34), guess)
    x0_fresh = GaitProblem(robot, base.cycle, replace(options, speed=0.34), warm=guess).bounds()
    for a, b in zip(moved.bounds(), x0_fresh):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="speed only"):
        base.retarget(replace(options, mu=0.5), guess)


def test_ctrl_c_during_a_solve_raises_keyboard_interrupt_in_python():
    """CasADi catches a Ctrl-C inside Ipopt and ends the solve as failed; a Python caller gets the
    KeyboardInterrupt back, not a failed OptimizationResult."""
    code = (
        "import os, signal, threading\n"
        # as in a terminal (a background job starts with SIGINT ignored, and Python keeps that)
        "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
        "from quadhzd.model.robot import load_robot\n"
        "from quadhzd.opt import ProblemOptions, optimize\n"
        "r = load_robot('vision60')\n"
        "threading.Timer(4.0, lambda: os.kill(os.getpid(), signal.SIGINT)).start()\n"
        "try:\n"
        "    res = optimize(r, 'trot', ProblemOptions(nodes=8))\n"
        "    print('returned', res.status)\n"
        "except KeyboardInterrupt:\n"
        "    print('KeyboardInterrupt')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.stdout.strip().splitlines()[-1] == "KeyboardInterrupt", (out.stdout, out.stderr[-500:])


def test_warm_start_flag_starts_from_a_stored_gait_and_refuses_another_cycle(tmp_path, monkeypatch, capsys):
    from quadhzd.cli.app import main

    monkeypatch.chdir(tmp_path)
    assert main(["optimize", "--gait", "walk", "--nodes", "3", "-q", "-o", "w1.npz"]) == 0
    capsys.readouterr()
    assert main(["optimize", "--gait", "walk", "--nodes", "3", "--speed", "0.25", "--warm-start", "w1.npz",
                 "-q", "-o", "w2.npz", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    cold, warm = Gait.load(tmp_path / "w1.npz"), Gait.load(tmp_path / "w2.npz")
    # --json carries what the progress summary prints: the iterations and the time split
    assert doc["iterations"] == warm.meta["solver"]["iterations"]
    t = doc["times"]
    assert set(t) == {"total", "setup", "function_evals", "solver"} and t["total"] > 0
    assert t["setup"] + t["function_evals"] + t["solver"] <= t["total"] * 1.05
    assert abs(warm.meta["mean_speed"] - 0.25) < 1e-6
    assert warm.meta["solver"]["iterations"] < cold.meta["solver"]["iterations"]
    before = (tmp_path / "w1.npz").read_bytes()
    for argv, words in ((["--gait", "trot", "--warm-start", "w1.npz"], "expected trot"),
                        (["--gait", "walk", "--warm-start", "w1.npz", "-o", "w1.npz"], "input"),
                        (["--gait", "walk", "--warm-start", "w1.npz", "--open-loop-first"], "not with"),
                        (["--gait", "walk", "--warm-start", "missing.npz"], "missing.npz")):
        assert main(["optimize", *argv, "-q"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0], err
    assert (tmp_path / "w1.npz").read_bytes() == before
