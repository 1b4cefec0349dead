"""The controller stored in a stabilized gait file, rebuilt from the file alone, and
``quadhzd simulate FILE`` with it.

The stabilized file is made quickly without the BMI: the small trot
(``tests/data/vision60_trot_n6.npz``), its fixed point and orbit, a small random xi, and
``synthesis._stable_gait`` (the writer of ``quadhzd stabilize``).
"""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from quadhzd.errors import GaitFileError, OptionsError
from quadhzd.io.gaitfile import Gait
from quadhzd.sim.control import BezierOutputs, IOController
from quadhzd.sim.runs import (
    controller_kind,
    gait_controller,
    perturbed_start,
    push_state,
    section_errors,
)
from quadhzd.sim.simulate import simulate
from quadhzd.stability import synthesis, verification
from quadhzd.stability.analysis import analyze
from quadhzd.stability.verification import run_gait

GAIT = Path(__file__).parent / "data" / "vision60_trot_n6.npz"


def _write_stable(g, rp, an, xi):
    res = SimpleNamespace(xi=xi, rho=float("nan"), eig_final=an.eig, iterations=0, log=[],
                          success=True, message="")
    rep = SimpleNamespace(epsilon_scan=[], status="stabilized", rho_before=an.rho, rho_xi0=an.rho)
    return synthesis._stable_gait(g, rp, an, xi, res.rho, res.eig_final, res, rep)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    g = Gait.load(GAIT)
    an = analyze(g, liftoff="force")
    rp = an.model
    rp.set_orbit(an.x_star)
    xi = 1e-2 * np.random.default_rng(0).normal(size=rp.xi_structure.size)
    path = tmp_path_factory.mktemp("stored") / "trot_stable.npz"
    _write_stable(g, rp, an, xi).save(path)
    H0s = rp.xi_structure.H0(rp.field, xi)
    memory = IOController(rp.robot, rp.cycle, BezierOutputs(rp.alpha, rp.durations), rp.eps,
                          H0=H0s, desired=lambda v, s: rp.orbit.desired(v, s, H0s[v]))
    return SimpleNamespace(gait=g, an=an, rp=rp, xi=xi, H0s=H0s, path=path,
                           stable=Gait.load(path), memory=memory)


def test_stored_controller_is_the_xi_controller(setup):
    rp, stable = setup.rp, setup.stable
    cycle, ctl = gait_controller(rp.robot, stable)
    assert ctl.label == "stabilized" and ctl.epsilon == stable.epsilon
    rng = np.random.default_rng(1)
    for v in range(len(cycle.domains)):
        ev = rp._evaluator(v, setup.xi)
        for s in rng.uniform(0.0, rp.orbit.s_end[v], 20):
            for mine, ref in zip(ctl.desired(v, s), rp.orbit.desired(v, s, setup.H0s[v])):
                np.testing.assert_allclose(mine, ref, rtol=0, atol=1e-8 * max(1.0, np.abs(ref).max()))
        s = rng.uniform(0.0, rp.orbit.s_end[v])
        x = rp.orbit.state(v, s) + 1e-3 * rng.normal(size=36)
        qdd, lam, _ = ctl.closed_loop(v, s, x[:18], x[18:])
        ref = ev(s, x, jac=False)
        np.testing.assert_allclose(qdd, ref["qdd"], atol=1e-6 * max(1.0, np.abs(ref["qdd"]).max()))
        np.testing.assert_allclose(lam, ref["lam"], atol=1e-6 * max(1.0, np.abs(ref["lam"]).max()))


def test_stored_controller_keeps_the_orbit(setup):
    rp, x_star = setup.rp, setup.an.x_star
    cycle, ctl = gait_controller(rp.robot, setup.stable)
    tr = simulate(rp.robot, cycle, ctl, x_star, steps=3, rtol=1e-10, atol=1e-10)
    assert tr.ok, tr.reason
    errors = section_errors(tr, x_star, 3)
    assert errors.size == 4 and errors[0] == 0 and errors.max() < 1e-6


def test_stored_and_in_memory_controllers_agree_off_the_orbit(setup):
    rp, x_star = setup.rp, setup.an.x_star
    cycle, ctl = gait_controller(rp.robot, setup.stable)
    x0 = push_state(rp.robot, cycle, x_star, 1e-3, seed=3)
    # integrated tightly (RK45 at 1e-10: 8e-8 apart after 3 half cycles; DOP853 at the default
    # 1e-8, which steps across the kinks of the piecewise-polynomial orbits in larger steps,
    # leaves 2e-6): the comparison is of the controllers, not of the integrator
    runs = [simulate(rp.robot, cycle, c, x0, steps=3, method="RK45", rtol=1e-10, atol=1e-11)
            for c in (ctl, setup.memory)]
    assert all(tr.ok for tr in runs), [tr.reason for tr in runs]
    e_file, e_mem = (section_errors(tr, x_star, 3) for tr in runs)
    assert e_file[0] > 1e-3
    np.testing.assert_allclose(e_file, e_mem, rtol=0, atol=1e-6)


def test_gamma_feedback_vanishes_on_the_orbit(setup, tmp_path):
    rp, x_star = setup.rp, setup.an.x_star
    rng = np.random.default_rng(5)
    gamma = rng.normal(0.0, 2.0, (4, 12, 36))
    gamma[:, :, [0, 1, 3, 18, 19]] = 0.0
    for v, mask in enumerate(rp.field.masks):
        gamma[v, ~mask] = 0.0
    stable = setup.stable
    g = dataclasses.replace(stable, controller=dataclasses.replace(stable.controller, Gamma=gamma))
    cycle, ctl = gait_controller(rp.robot, g)
    assert ctl.gamma is not None
    tr = simulate(rp.robot, cycle, ctl, x_star, steps=2, rtol=1e-10, atol=1e-10)
    assert tr.ok and section_errors(tr, x_star, 2).max() < 1e-6
    x0 = push_state(rp.robot, cycle, x_star, 1e-3, seed=3)
    _, plain = gait_controller(rp.robot, stable)
    e = [section_errors(simulate(rp.robot, cycle, c, x0, steps=4), x_star, 1) for c in (ctl, plain)]
    assert abs(e[0][1] - e[1][1]) > 1e-6  # the feedback acts off the orbit
    bad = gamma.copy()
    bad[0, 0, 0] = 1.0  # feeds back the x position
    g = dataclasses.replace(g, controller=dataclasses.replace(g.controller, Gamma=bad))
    with pytest.raises(ValueError, match="Gamma"):
        gait_controller(rp.robot, g)


def test_which_controller(setup):
    stable, nominal = setup.stable, setup.gait
    assert controller_kind(stable) == "stabilized"
    assert controller_kind(stable, nominal=True) == "nominal"
    assert controller_kind(nominal) == "nominal"
    assert controller_kind(stable, "pd") == "pd"
    _, ctl = gait_controller(setup.rp.robot, stable, nominal=True)
    assert ctl.label == "nominal" and ctl._desired is None
    # a stabilized controller without its whole orbit is no gait (controller_kind relies on it)
    partial = {k: v for k, v in stable.extras.items() if k != "orbit_ddq"}
    with pytest.raises(GaitFileError, match="field 'orbit_ddq' is missing: the stabilized controller's outputs"):
        Gait(robot=stable.robot, gait=stable.gait, t=stable.t, q=stable.q, dq=stable.dq, ddq=stable.ddq,
             u=stable.u, domain=stable.domain, lam=stable.lam, alpha=stable.alpha, epsilon=stable.epsilon,
             meta=stable.meta, extras=partial)
    with pytest.raises(ValueError, match="^controller: expected 'io', 'vc', 'vc\\+ff', 'pd', got 'lqr'"):
        controller_kind(stable, "lqr")


def test_push_state(setup):
    rp, x_star = setup.rp, setup.an.x_star
    robot, cycle = rp.robot, rp.cycle
    x = push_state(robot, cycle, x_star, 0.01, seed=4)
    dv = x[18:] - x_star[18:]
    assert np.array_equal(x[:18], x_star[:18])
    assert np.linalg.norm(dv) == pytest.approx(0.01 * max(np.linalg.norm(x_star[18:]), 1.0))
    j = robot.foot_jacobians(x_star[:18], list(cycle.domains[0].stance))
    assert np.abs(j @ dv).max() < 1e-10
    # a shove of the base: the velocity change is the plastic impact (robot.impact, checked
    # against pin.impulseDynamics) of the pre-push velocity plus D^-1 iota, iota acting on the
    # six base coordinates only; so D dv - J^T Lambda vanishes on the joints
    legs = list(cycle.domains[0].stance)
    d = robot.mass_matrix(x_star[:18])
    lam = np.linalg.lstsq(j.T[6:], (d @ dv)[6:], rcond=None)[0]
    assert np.abs((d @ dv)[6:] - j.T[6:] @ lam).max() < 1e-9 * np.abs(d @ dv).max()
    iota = d @ dv - j.T @ lam
    after, _ = robot.impact(x_star[:18], x_star[18:] + np.linalg.solve(d, iota), legs)
    np.testing.assert_allclose(after - x_star[18:], dv, atol=1e-9)
    assert np.array_equal(push_state(robot, cycle, x_star, 0.01, seed=4), x)
    assert not np.array_equal(push_state(robot, cycle, x_star, 0.01, seed=5), x)
    assert np.array_equal(push_state(robot, cycle, x_star, 0.0), x_star)
    g = setup.gait
    x0 = np.concatenate([g.q[0], g.dq[0]])
    assert np.array_equal(perturbed_start(robot, g, 0.02, 1, cycle), push_state(robot, cycle, x0, 0.02, 1))


def test_run_gait_starts_at_the_fixed_point(setup):
    rp = setup.rp
    run = run_gait(rp.robot, setup.stable, steps=2, perturb=1e-3, seed=2)
    assert run.controller == "stabilized" and run.start == "fixed_point"
    assert np.array_equal(run.x_star, setup.stable.controller.x_star)
    doc = run.as_dict()
    assert doc["status"] == "completed" and doc["half_cycles"] == 2 and len(doc["errors"]) == 3
    assert doc["errors"][0] == pytest.approx(np.linalg.norm(
        (push_state(rp.robot, rp.cycle, run.x_star, 1e-3, 2) - run.x_star)[rp.keep]))


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "quadhzd.cli", *args], capture_output=True,
                          text=True)


def test_cli_simulate_json_runs_the_stored_controller(setup):
    res = _cli("simulate", str(setup.path), "--steps", "2", "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)  # the whole of stdout is one JSON object
    assert doc["controller"] == "stabilized" and doc["status"] == "completed"
    assert doc["reason"] == "" and doc["half_cycles"] == 2
    assert len(doc["errors"]) == 3 and doc["errors"][0] == 0 and max(doc["errors"]) < 1e-6
    assert doc["epsilon"] == setup.stable.epsilon and doc["perturb"] == 0 and doc["seed"] == 0
    res = _cli("simulate", str(setup.path), "--steps", "1", "--json", "--nominal",
               "--perturb", "0.001", "--seed", "3")
    doc = json.loads(res.stdout)
    assert doc["controller"] == "nominal" and doc["perturb"] == 0.001 and doc["seed"] == 3
    assert doc["errors"][0] > 1e-4


def test_cli_simulate_bad_options(setup, tmp_path):
    res = _cli("simulate", str(setup.path), "--controller", "pd", "--nominal")
    assert res.returncode == 2 and "--nominal" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    with np.load(setup.path, allow_pickle=False) as f:  # a stabilized file without its orbit_q
        np.savez(tmp_path / "broken.npz", **{k: f[k] for k in f.files if k != "orbit_q"})
    res = _cli("simulate", str(tmp_path / "broken.npz"), "--json")
    assert res.returncode == 2 and "orbit_q" in res.stderr and res.stdout == ""
    assert len(res.stderr.strip().splitlines()) == 1


SHIPPED_WALK = Path(__file__).resolve().parents[1] / "gaits" / "vision60_walk_stable.npz"


def test_region_estimate_in_worker_processes_matches_one_process():
    """The region estimate's directions run in worker processes (the robot loaded there by
    name) with the same runs as in this process: same errors, same per-direction result.
    Runs of 4 half cycles of the shipped stabilized walk: a 1 % push converges (its error falls
    tenfold), a 50 % push does not."""
    g = Gait.load(SHIPPED_WALK)
    xs = np.asarray(g.controller.x_star, float)
    kw = dict(directions=2, sizes=(0.01, 0.5), steps=4)
    lines = {1: [], 2: []}
    one = verification.region_estimate(g, xs, workers=1, log=lines[1].append, **kw)
    two = verification.region_estimate(g, xs, workers=2, log=lines[2].append, **kw)
    assert one["per_direction"] == two["per_direction"] == [0.01, 0.01]
    assert one["estimate"] == two["estimate"] == 0.01
    assert sorted(lines[1]) == sorted(lines[2]) and len(lines[1]) == 4
    with verification.ClosedLoopRuns(g, xs, workers=2) as runs:
        far = runs.submit(0.01, seed=100, steps=4).result()
    near = verification.run_stored(g, xs, 0.01, seed=100, steps=4)
    assert far.errors == near.errors and far.converged


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2"])
def test_closed_loop_runs_reject_bad_workers(bad):
    g = Gait.load(SHIPPED_WALK)
    with pytest.raises(OptionsError, match="workers"):
        verification.ClosedLoopRuns(g, np.zeros(36), workers=bad)


def test_a_bad_push_in_a_worker_is_the_same_one_line_error():
    """An OptionsError raised in a worker process reaches the caller as itself (it pickles with
    its field), not as a broken pool."""
    import pickle

    e = OptionsError("perturb", "perturb: must be >= 0")
    back = pickle.loads(pickle.dumps(e))
    assert type(back) is OptionsError and back.field == "perturb" and str(back) == str(e)
    g = Gait.load(SHIPPED_WALK)
    xs = np.asarray(g.controller.x_star, float)
    for workers in (1, 2):
        with verification.ClosedLoopRuns(g, xs, workers=workers) as runs:
            with pytest.raises(OptionsError) as info:
                runs.submit(-1.0, steps=1).result()
        assert info.value.field == "perturb"


def test_robot_ref_names_a_builtin_only_for_its_own_urdf(tmp_path):
    """A user's URDF that happens to be called vision60.urdf is referred to by its path, so a
    worker process loads that file and not the built-in robot."""
    import shutil

    from quadhzd.model.robot import load_robot, robot_ref

    builtin = load_robot("vision60")
    assert robot_ref(builtin) == "vision60"
    copy = tmp_path / "vision60.urdf"
    shutil.copy(builtin.urdf_path, copy)
    assert robot_ref(load_robot(str(copy))) == str(copy)
