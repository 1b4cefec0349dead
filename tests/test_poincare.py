"""Poincare analysis of the robot: closed-loop field, resets, fixed point, structural
eigenvalues, variational vs finite-difference Jacobian, xi-invariance of the orbit,
sensitivities, the stabilize/analyze API and CLI.

Fast tests use a small committed Vision 60 trot (``tests/data/vision60_trot_n5.npz``: 5
collocation intervals per domain, unstable, spectral radius about 3.6).  The slow test
(``-m slow``) stabilizes it end to end and simulates 50 half cycles from a 1 % perturbation.
"""

from pathlib import Path

import numpy as np
import pytest

from quadhzd.io.gaitfile import Gait
from quadhzd.sim.control import BezierOutputs, IOController
from quadhzd.stability.analysis import analyze
from quadhzd.stability.core import hybrid_flow as hf
from quadhzd.stability.gait_stability import stabilize
from quadhzd.stability.poincare import (
    RobotPoincare,
    casadi_field,
    normalize_state,
    structural_generators,
)

GAIT = Path(__file__).parent / "data" / "vision60_trot_n5.npz"


def rel(a, b):
    return float(np.linalg.norm(np.asarray(a) - b) / max(np.linalg.norm(b), 1e-300))


@pytest.fixture(scope="module")
def gait():
    return Gait.load(GAIT)


@pytest.fixture(scope="module")
def an(gait):
    # the force-triggered lift-off (the default guard) exercises the event-time correction and
    # d Pi / d xi at every lift-off
    return analyze(gait, liftoff="force")


@pytest.fixture(scope="module")
def orbit_model(an):
    an.model.set_orbit(an.x_star)
    return an.model


# --------------------------------------------------------------------------- field
def test_closed_loop_field_matches_iocontroller_and_casadi(an):
    rp = an.model
    ctrl = IOController(rp.robot, rp.cycle, BezierOutputs(rp.alpha, rp.durations), rp.eps)
    rng = np.random.default_rng(3)
    for v in range(len(rp.cycle.domains)):
        ev = rp._evaluator(v, None)
        mx = casadi_field(rp.robot, rp.cycle, v, rp.eps)
        H0 = rp.field.default_H0(v)
        des = rp._bezier_desired(v)
        for _ in range(2):
            x = an.x_star + 0.02 * rng.standard_normal(36)
            s = rng.uniform(0, rp.durations[v])
            qdd, lam, _ = ctrl.closed_loop(v, s, x[:18], x[18:])
            o = ev(s, x)
            assert np.abs(o["qdd"] - qdd).max() < 1e-9 * max(1, np.abs(qdd).max())
            assert np.abs(o["lam"] - lam).max() < 1e-9 * max(1, np.abs(lam).max())
            f, J, _ = (np.asarray(a) for a in mx(x, H0, *des(s)))
            assert np.abs(f.ravel() - o["f"]).max() < 1e-9 * max(1, np.abs(f).max())
            assert rel(J, o["J"]) < 1e-9
            h = 1e-6
            Jfd = np.column_stack([(ev(s, x + h * e, False)["f"] - ev(s, x - h * e, False)["f"])
                                   / (2 * h) for e in np.eye(36)])
            assert rel(o["J"], Jfd) < 1e-6


def test_reset_jacobians_match_fd(an):
    rp = an.model
    phases = rp.phases(None)
    orbit = hf.flow(phases, an.x_star)
    for ph, pf in zip(phases, orbit.phases):
        x = pf.x_minus
        D = ph.dreset(x)
        h = 1e-6
        Dfd = np.column_stack([(ph.reset(x + h * e) - ph.reset(x - h * e)) / (2 * h)
                               for e in np.eye(36)])
        assert rel(D, Dfd) < 1e-6, ph.name


# --------------------------------------------------------------------------- fixed point
def test_fixed_point_refined(an):
    assert an.converged
    assert an.residual_after < 1e-9 < an.residual_before
    assert an.A.shape == (33, 33)
    np.testing.assert_allclose(an.event_times.sum(), an.model.durations.sum(), rtol=1e-2)


def test_structural_eigenvalues(an):
    """Unnormalized map: +1 along x, -1 along y (relabeling y -> -y) and the yaw generator
    (A v(x*) = -v(P(x*))).  Normalized map: those become exact zeros and the remaining
    spectrum is the reduced one."""
    rp = an.model
    raw = RobotPoincare(rp.robot, rp.cycle, rp.alpha, rp.durations, rp.eps, normalize=False,
                        liftoff=rp.liftoff)
    phases = raw.phases(None)
    lin = hf.linearize(phases, an.x_star)
    A = lin.A
    Px = lin.orbit.x_final
    ex, ey, v0 = structural_generators(an.x_star)
    _, _, v1 = structural_generators(Px)
    assert np.abs(A @ ex - ex).max() < 1e-6
    assert np.abs(A @ ey + ey).max() < 1e-6
    assert np.abs(A @ v0 + v1).max() < 1e-5 * max(1, np.abs(A).max())
    # x does not return: P moves forward by one step length (no fixed point in x)
    assert Px[0] - an.x_star[0] > 0.05
    # normalized map: three exact zeros, the rest is the reduced spectrum
    Af = an.A_full
    assert np.abs(Af[[0, 1, 3]]).max() < 1e-12
    ev_full = np.linalg.eigvals(Af)
    assert np.sum(np.abs(ev_full) < 1e-9) >= 3
    rho_full = np.max(np.abs(ev_full))
    assert abs(rho_full - an.rho) < 1e-9 * rho_full
    # the normalized map is N o P_raw (A_raw maps to the tangent space at g x*, g the
    # group element of one half cycle, so its own eigenvalues are not the intrinsic ones)
    from quadhzd.stability.poincare import _normalize_jac

    assert rel(_normalize_jac(Px) @ A, Af) < 1e-6


def _fd_columns(phases, x, keep, cols, h):
    out = []
    for c in cols:
        i = keep[c]
        e = np.zeros(x.size)
        e[i] = h * max(1.0, abs(x[i]))
        xp = hf.return_map(phases, x + e, rtol=1e-12, atol=1e-12)
        xm = hf.return_map(phases, x - e, rtol=1e-12, atol=1e-12)
        out.append(((xp - xm) / (2 * e[i]))[keep])
    return np.array(out).T


COLS = [0, 1, 3, 6, 14, 17, 20, 30]  # z, pitch, a hip roll, a knee, rates


def test_variational_matches_finite_differences(an):
    """The smooth guards (strike height, lift-off force zero) give a differentiable return
    map: the variational Jacobian equals central differences to 1e-5 relative at two steps
    (a subset of the 33 reduced columns; all of them in benchmarks/bench_stabilize.py)."""
    rp = an.model
    phases = rp.phases(None)
    A_var = rp.reduce(hf.linearize(phases, an.x_star, rtol=1e-12, atol=1e-12).A)[:, COLS]
    # (the difference falls as h^2 down to h = 1e-6: truncation error of the differences,
    # 5e-5 at h = 1e-5, 5e-6 at 3e-6, 6e-7 at 1e-6)
    for h in (3e-6, 1e-6):
        fd = _fd_columns(phases, an.x_star, rp.keep, COLS, h)
        assert rel(A_var, fd) < 1e-5, (h, rel(A_var, fd))
    # dropping the event-time (saltation) correction gives a different Jacobian
    A_bad = rp.reduce(hf.jacobian_variational(phases, an.x_star, saltation=False))
    assert rel(A_bad[:, COLS], A_var) > 1e-2


def test_corner_rule_is_not_differentiable(an):
    """Why the old lift-off rule min(force zero, designed duration) had to go: the optimizer
    makes the lift-off force vanish exactly at the designed time, so the orbit sits on the
    corner of the two branches.  Central differences then mix the branches: they disagree with
    the variational Jacobian (one branch) and change with the step."""
    rp = an.model
    corner = RobotPoincare(rp.robot, rp.cycle, rp.alpha, rp.durations, rp.eps, liftoff="min")
    phases = corner.phases(None)
    lin = hf.linearize(phases, an.x_star, rtol=1e-12, atol=1e-12)
    T = rp.durations
    # on the corner: the lift-off events happen at the designed durations
    lifts = [k for k, d in enumerate(rp.cycle.domains)
             if not rp.cycle.edge_from(d.name).strike]
    assert np.allclose(lin.orbit.event_times[lifts], T[lifts], rtol=1e-3)
    A_var = corner.reduce(lin.A)[:, COLS]
    fd1 = _fd_columns(phases, an.x_star, rp.keep, COLS, 3e-6)
    fd2 = _fd_columns(phases, an.x_star, rp.keep, COLS, 1e-6)
    assert rel(A_var, fd1) > 1e-2 and rel(A_var, fd2) > 1e-2, (rel(A_var, fd1), rel(A_var, fd2))


# --------------------------------------------------------------------------- xi
def test_xi_leaves_fixed_point_and_period_unchanged(an, orbit_model):
    rp = orbit_model
    p = rp.xi_structure.size
    assert p == 4 * sum(int(m.sum()) for m in rp.field.masks)
    base = hf.flow(rp.phases(None), an.x_star, rtol=1e-12, atol=1e-12)
    rng = np.random.default_rng(5)
    for xi in (np.zeros(p), 0.05 * rng.standard_normal(p)):
        res = hf.flow(rp.phases(xi), an.x_star, rtol=1e-12, atol=1e-12)
        assert np.abs(res.x_final - an.x_star).max() < 1e-8
        np.testing.assert_allclose(res.event_times, base.event_times, atol=1e-9)
    # ... while the Jacobian does change
    A0, _ = rp.eval_xi(an.x_star, np.zeros(p), sensitivities=False)
    A1, _ = rp.eval_xi(an.x_star, 0.05 * rng.standard_normal(p), sensitivities=False)
    assert rel(A1, A0) > 1e-3
    assert rel(A0, an.A) < 1e-6  # xi = 0 is the nominal controller


def test_sensitivity_matches_fd_in_xi(an, orbit_model):
    rp = orbit_model
    st = rp.xi_structure
    p = st.size
    xi = 0.02 * np.random.default_rng(1).standard_normal(p)
    _, dA = rp.eval_xi(an.x_star, xi)
    h = 1e-3
    # one parameter per domain, including the force-triggered lift-off domains (D2, D4)
    picks = [int(np.flatnonzero(st.domain == v)[k]) for v, k in ((0, 1), (1, 6), (3, 2))]
    for j in picks:
        e = np.zeros(p)
        e[j] = h
        Ap, _ = rp.eval_xi(an.x_star, xi + e, sensitivities=False, rtol=1e-12, atol=1e-12)
        Am, _ = rp.eval_xi(an.x_star, xi - e, sensitivities=False, rtol=1e-12, atol=1e-12)
        fd = (Ap - Am) / (2 * h)
        assert rel(dA[j], fd) < 5e-3, (j, st.domain[j], rel(dA[j], fd))


def test_adjoint_sensitivity_matches_the_forward_variational_one(an, orbit_model):
    """dA/dxi by quadrature of the adjoint transition matrices (the default) equals the one from
    the forward variational equations of (1 + p_k) n^2 states, parameter by parameter, at a
    random xi (both at rtol 1e-10)."""
    rp = orbit_model
    p = rp.xi_structure.size
    xi = 0.02 * np.random.default_rng(3).standard_normal(p)
    A1, d1 = rp.eval_xi(an.x_star, xi, method="adjoint")
    A2, d2 = rp.eval_xi(an.x_star, xi, method="forward")
    np.testing.assert_array_equal(A1, A2)  # the same Jacobian (one orbit, one integration)
    worst = max(rel(d1[j], d2[j]) for j in range(p) if np.linalg.norm(d2[j]) > 0)
    assert worst < 1e-8, worst
    with pytest.raises(ValueError, match="method"):
        rp.eval_xi(an.x_star, xi, method="reverse")


def test_normalization_is_a_symmetry(an):
    x = an.x_star.copy()
    x[[0, 1, 3]] = [0.3, -0.2, 0.4]
    z = normalize_state(x)
    assert np.all(z[[0, 1, 3]] == 0)
    np.testing.assert_allclose(np.hypot(z[18], z[19]), np.hypot(x[18], x[19]))


# --------------------------------------------------------------------------- gain scan
@pytest.mark.parametrize("radii, tried, kept", [
    # the amble's shape: 40 meets the target, 20 does not: 10 is not tried
    ({100: 0.30, 70: 0.29, 40: 0.50, 20: 7.8, 10: 106.0}, [100, 70, 40, 20], 40),
    # the walk's: only the lowest gain meets it: every gain is tried
    ({100: 1.37, 70: 1.37, 40: 1.36, 20: 1.27, 10: 0.73}, [100, 70, 40, 20, 10], 10),
    # none meets it: every gain is tried, the smallest radius kept
    ({100: 1.5, 70: 1.2, 40: 1.3, 20: 1.9, 10: 2.5}, [100, 70, 40, 20, 10], 70),
    # only the largest meets it (the trot's shape): kept without a second analysis
    ({100: 0.86, 70: 935.0, 40: 2.0, 20: 3.0, 10: 4.0}, [100, 70], 100),
])
def test_gain_scan_stops_below_the_gentlest_gain_that_meets_the_target(gait, monkeypatch,
                                                                        radii, tried, kept):
    """The scan of stabilize from the largest gain down, with the Poincare pieces replaced by
    a table of spectral radii: it stops at the first gain that misses the target after a
    higher one met it, and keeps the smallest gain that meets it."""
    from types import SimpleNamespace

    from quadhzd.stability import synthesis

    class Kept(Exception):
        pass

    n = 4

    class FakePoincare:
        def __init__(self, robot, cycle, alpha, durations, eps, **_kw):
            self.eps = eps

        def phases(self, _xi):
            return self.eps

        def reduce(self, A):
            return A

    def fake_analyze(_g, epsilon=None, x_guess=None, **_kw):
        if x_guess is not None:  # the analysis at the gain kept: the scan is over
            raise Kept(epsilon)
        model = SimpleNamespace(eps=epsilon, robot=None, cycle=None, alpha=None, durations=None)

        def lines():  # the first gain is kept: the scan is over too
            raise Kept(epsilon)
        return SimpleNamespace(model=model, x_star=np.zeros(n), rho=radii[epsilon],
                               newton_iterations=0, lines=lines)

    monkeypatch.setattr(synthesis, "analyze", fake_analyze)
    monkeypatch.setattr(synthesis, "RobotPoincare", FakePoincare)
    monkeypatch.setattr(synthesis, "_fixed_point", lambda g, ph, x, **kw: SimpleNamespace(
        x=np.zeros(n), residual=0.0, iterations=1, orbit=None))
    monkeypatch.setattr(synthesis, "_linearize", lambda g, ph, x, rtol, orbit=None:
                        SimpleNamespace(A=np.diag([radii[ph]] + [0.0] * (n - 1))))
    lines = []
    with pytest.raises(Kept) as exc:
        stabilize(gait, target=0.9, epsilons=tuple(float(e) for e in radii), log=lines.append,
                  region=False)
    assert exc.value.args[0] == kept
    seen = [float(ln.split()[1].rstrip(":")) for ln in lines
            if ln.startswith("[epsilon]") and "spectral radius" in ln and "->" not in ln]
    assert seen == tried


# --------------------------------------------------------------------------- API paths
def test_stabilize_api_paths(tmp_path, gait, an, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the default output is <stem>_stable.npz in the current folder
    src = tmp_path / "g.npz"
    gait.save(src)
    quick = dict(analysis=an, log=None, epsilons=(), region=False, check_steps=2)
    # budget of zero iterations: failed, exit 1, nothing written
    rep = stabilize(src, target=0.9, max_iter=0, **quick)
    assert rep.status == "failed" and rep.exit_code == 1
    assert not (tmp_path / "g_stable.npz").exists()
    # one accepted iteration reaches a modest target; the 2-half-cycle check from a 0.1 %
    # push cannot show convergence of this still unstable loop: exit 1, nothing written, but
    # --save-failed writes a file that says so
    rep = stabilize(src, target=0.97 * an.rho, max_iter=3, check_pushes=(0.001,),
                    save_failed=tmp_path / "failed.npz", bmi_options=dict(inner_iter=1, bisect=2),
                    **quick)
    assert rep.status == "not_converged" and rep.exit_code == 1, rep.status
    assert rep.rho_after < 0.97 * an.rho
    assert not (tmp_path / "g_stable.npz").exists()
    out = Gait.load(tmp_path / "failed.npz")
    c = out.controller
    assert c.certificate["stable"] is False and c.certificate["status"] == "not_converged"
    for name in ("xi", "H0", "eig_before", "eig_after", "bmi_log_json", "xi_structure", "x_star", "orbit"):
        assert getattr(c, name) is not None, name
    assert c.law == "io" and np.max(np.abs(c.eig_after)) < 0.97 * an.rho
    assert c.H0.shape == (4, 12, 18)
    assert rep.fixed_point_check["xi_residual"] < 1e-8
    # the file's own controller is what analyze reads back
    back = analyze(out)
    assert back.controller == "stabilized"
    assert abs(back.rho - rep.rho_after) < 1e-6 * rep.rho_after


def test_analyze_refuses_the_corner_rule(gait):
    from quadhzd.errors import QuadhzdError

    with pytest.raises(QuadhzdError, match="not differentiable"):
        analyze(gait, liftoff="min")


# --------------------------------------------------------------------------- CLI
def _main(monkeypatch, argv):
    from quadhzd.cli import app as cli
    from quadhzd.cli.stability import register

    monkeypatch.setitem(cli.COMMANDS, "stability", register)
    return cli.main(argv)


@pytest.mark.parametrize("case", ["missing", "wrong", "same"])
def test_cli_bad_input(tmp_path, monkeypatch, capsys, gait, case):
    good = tmp_path / "g.npz"
    gait.save(good)
    bad = tmp_path / "bad.npz"
    bad.write_text("not a gait")
    argv = {"missing": ["stabilize", str(tmp_path / "nope.npz")],
            "wrong": ["stabilize", str(bad)],
            "same": ["stabilize", str(good), "-o", str(good)]}[case]
    assert _main(monkeypatch, argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "error" in err
    if case != "same":
        assert _main(monkeypatch, ["analyze", argv[1]]) == 2
        assert len(capsys.readouterr().err.strip().splitlines()) == 1


# --------------------------------------------------------------------------- end to end
def test_stabilize_then_simulate_converges(tmp_path, monkeypatch, capsys, gait):
    """A reduced trot (5 intervals per domain, unstable at every IO gain of the scan: 1.53 at
    best) is stabilized by the BMI, checked by stabilize itself, and `quadhzd simulate FILE
    --json` of the written file converges over 25 half cycles from a 1 % push (the error falls
    tenfold; with rho < 0.9 the linear map alone gives 0.9^25 = 0.07)."""
    import json

    src = tmp_path / "trot.npz"
    gait.save(src)
    monkeypatch.chdir(tmp_path)  # the default output is <stem>_stable.npz in the current folder
    rep = stabilize(src, target=0.9, epsilons=(20.0,), structure="body", region=False, log=None)
    assert rep.status == "stabilized", (rep.status, rep.rho_after)
    assert rep.rho_xi0 > 1 and rep.rho_after < 0.9
    assert all(r.converged for r in rep.checks)
    out = tmp_path / "trot_stable.npz"
    assert rep.output == out and out.exists()
    meta = Gait.load(out).meta["stability"]
    assert meta["stable"] is True and meta["epsilon"] == 20.0
    code = _main(monkeypatch, ["simulate", str(out), "--steps", "25", "--perturb", "0.01", "--json"])
    d = json.loads(capsys.readouterr().out)
    assert code == 0 and d["controller"] == "stabilized" and d["status"] == "completed"
    assert d["half_cycles"] == 25 and len(d["errors"]) == 26
    assert d["errors"][-1] <= d["errors"][0] / 10
    # the nominal controller of the same file (its own gain, epsilon 10) does not hold
    _main(monkeypatch, ["simulate", str(src), "--steps", "25", "--perturb", "0.01", "--json"])
    d = json.loads(capsys.readouterr().out)
    assert d["status"] != "completed" or d["errors"][-1] > d["errors"][0]


# --------------------------------------------------------------------------- slow
SHIPPED = Path(__file__).resolve().parents[1] / "gaits"


@pytest.mark.slow
@pytest.mark.parametrize("name", ["walk", "amble", "trot"])
def test_shipped_stable_gaits_converge(name):
    """The shipped stabilized gaits: the stored controller converges over 50 half cycles from
    1 % pushes in three directions, and its spectrum (read back by analyze) is below 0.9."""
    from quadhzd.stability.verification import run_stored

    g = Gait.load(SHIPPED / f"vision60_{name}_stable.npz")
    st = g.meta["stability"]
    assert st["stable"] is True and st["rho_after"] < 0.9
    an = analyze(g)
    assert an.controller == "stabilized" and an.rho < 0.9
    assert abs(an.rho - st["rho_after"]) < 1e-6
    for seed in range(3):
        r = run_stored(g, g.extras["x_star"], 0.01, seed=seed, steps=50)
        assert r.status == "completed", r.reason
        assert r.errors[-1] <= r.errors[0] / 10, (seed, r.errors[0], r.errors[-1])


@pytest.mark.slow
def test_shipped_gaits_guards_are_transversal():
    """Touchdown speed and lift-off force rate of the re-shipped gaits, with Pinocchio
    numerics, meet the NLP's bounds (0.1 m/s, 2 m g / s)."""
    from quadhzd.model.robot import load_robot
    from quadhzd.opt.verify import check_gait, guard_transversality

    robot = load_robot("vision60")
    mg = robot.mass * 9.81
    for name in ("walk", "amble", "trot"):
        g = Gait.load(SHIPPED / f"vision60_{name}.npz")
        res = check_gait(robot, g)
        assert res["dynamics"] < 1e-4 and res["periodic"] < 1e-6, (name, res)
        for e in guard_transversality(robot, g):
            if e["kind"] == "strike":
                assert abs(e["value"]) < 1e-6 and e["rate"] <= -0.1 + 1e-6, (name, e)
            else:
                assert abs(e["value"]) < 1e-3 * mg and e["rate"] <= -2 * mg * 0.99, (name, e)
