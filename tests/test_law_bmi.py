"""The BMI of the ``vc+ff`` law (:mod:`quadhzd.stability.law_bmi`).

* the controller written on a recorded orbit: its outputs vanish and its torque is the
  recorded one there, for any ``xi`` (so the orbit does not move with ``xi``);
* the field's sensitivity ``d(df/dx)/dxi`` against central differences in ``xi``;
* the lift-off saltation's ``dPi/dxi`` (the shipped trot's D2 ends on its force guard) against
  central differences of the saltation along the same orbit;
* slow: ``dA/dxi`` (quadrature, product rule) against central differences of ``A(xi)`` along a
  random direction, on the walk (strikes) and the trot (force lift-offs).
"""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from quadhzd.io.gaitfile import Gait
from quadhzd.io.parts import StabilizedController
from quadhzd.model.robot import load_robot
from quadhzd.stability import law_bmi as lb
from quadhzd.stability.core import hybrid_flow as hf
from quadhzd.stability.poincare import LawPoincare

GAITS = Path(__file__).parents[1] / "gaits"
DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def robot():
    return load_robot("vision60")


def setup(robot, name, samples=200):
    g = Gait.load(GAITS / f"vision60_{name}.npz")
    x = np.load(DATA / f"vision60_{name}_vcff_fixed_point.npy", allow_pickle=False)
    orbit = lb.record_orbit(LawPoincare.from_gait(g, "vc+ff", robot=robot), x, samples)
    return g, x, lb.LawSensitivity(g, robot, orbit, x)


@pytest.fixture(scope="module")
def walk(robot):
    return setup(robot, "walk", samples=40)


def test_written_controller_on_its_recorded_orbit(walk, robot):
    """At the recorded samples the outputs of any xi vanish and the torque is the recorded
    one; the written file says vc+ff and carries the structure."""
    g, _, sens = walk
    orbit = sens.orbit
    xi = 0.1 * np.random.default_rng(0).standard_normal(sens.st.size)
    gx = lb.law_gait(g, robot, orbit, sens.st, xi)
    assert gx.controller.law == "vc+ff" and gx.controller.law_xi.shape == (sens.st.size,)
    law = sens.model(xi).law
    t, dom = orbit["orbit_t"], orbit["orbit_domain"]
    for k in (3, 17, 45, 70):
        v = int(dom[k])
        s = t[k] - t[dom == v][0]
        q, dq = orbit["orbit_q"][k], orbit["orbit_dq"][k]
        b, bd = law._desired(v, s)
        np.testing.assert_allclose(law.H[v] @ q - b, 0.0, atol=1e-12)
        np.testing.assert_allclose(law.H[v] @ dq - bd, 0.0, atol=1e-9)
        np.testing.assert_allclose(law.law(v, s, q, dq)[0], orbit["orbit_u"][k], atol=1e-8)


def test_analyze_starts_from_the_files_own_fixed_point(walk, robot):
    """A vc+ff file stores its law's fixed point as law_x_star (no x_star, the io law's):
    analyze starts Newton there (it raised KeyError 'x_star')."""
    from quadhzd.stability.analysis import _law_guess

    g, x, sens = walk
    gx = lb.law_gait(g, robot, sens.orbit, sens.st, np.zeros(sens.st.size), x_star=x)
    assert gx.controller.x_star is None
    np.testing.assert_array_equal(_law_guess(gx, "vc+ff", "stabilized"), x)
    first = _law_guess(g, "vc+ff", "nominal")  # a nominal file: its first state
    np.testing.assert_allclose(first[6:18], g.q[0][6:], atol=0)


def test_field_sensitivity_matches_fd(walk, robot):
    """``dJ_dxi`` (rank one per parameter) against central differences of the field's
    Jacobian in xi, at recorded orbit points of both domains."""
    g, _, sens = walk
    st, orbit = sens.st, sens.orbit
    xi = 0.05 * np.random.default_rng(1).standard_normal(st.size)
    lp = sens.model(xi)
    t, dom = orbit["orbit_t"], orbit["orbit_domain"]
    for k in (7, 52):
        v = int(dom[k])
        s = t[k] - t[dom == v][0]
        x = np.concatenate([orbit["orbit_q"][k], orbit["orbit_dq"][k]])
        dJ = sens.dJ_dxi(lp, v, s, x)
        assert not np.any(dJ[st.domain != v])
        for j in np.flatnonzero(st.domain == v)[::5]:
            e = np.zeros(st.size)
            e[j] = 1e-6
            fd = (sens.model(xi + e).field.eval(v, s, x)["J"]
                  - sens.model(xi - e).field.eval(v, s, x)["J"]) / 2e-6
            assert np.linalg.norm(dJ[j] - fd) < 1e-6 * np.linalg.norm(fd), (k, j)


def test_liftoff_saltation_sensitivity_matches_fd(robot):
    """The trot's D2 ends on its lift-off force guard at its vc+ff fixed point: ``dPi/dxi``
    against central differences of the saltation matrix along the same orbit (the orbit
    recorded at 200 samples per domain: with 40 the recording's error moves D2's end onto its
    time rule, 70 us away)."""
    g, x, sens = setup(robot, "trot")
    st = sens.st
    lp, phases = sens.phases(np.zeros(st.size))
    res = sens._orbit(lp, phases)
    k = 1
    pf = res.phases[k]
    assert lp.end_rule(k, pf) == "guard"
    sel = np.flatnonzero(st.domain == k)
    dPi = sens._dPi(lp, k, pf, sel)
    n2 = 2 * robot.nq
    for i in range(0, sel.size, 9):
        e = np.zeros(st.size)
        e[sel[i]] = 1e-6
        pp = hf._projection(sens.phases(e)[1][k], pf, n2)
        pm = hf._projection(sens.phases(-e)[1][k], pf, n2)
        fd = (pp - pm) / 2e-6
        # measured 1e-4 to 4e-3 relative: the denominator (the force's rate along the orbit) is
        # xi-independent only on the exact orbit, and its time part is a difference in s
        assert np.linalg.norm(dPi[i] - fd) < 1e-2 * np.linalg.norm(fd), i
        assert np.linalg.norm(fd) > 1.0


@pytest.mark.slow
@pytest.mark.parametrize("name", ["walk", "trot"])
def test_map_sensitivity_matches_fd(robot, name):
    """``dA/dxi`` against ``(A(xi + h d) - A(xi - h d)) / 2h`` along a random direction
    (relative error < 1e-2; measured 2e-4 on the walk, 7e-4 on the trot at h = 1e-3)."""
    _, _, sens = setup(robot, name)
    st = sens.st
    A, dA = sens.evaluate(np.zeros(st.size), True)
    d = np.random.default_rng(0).standard_normal(st.size)
    d /= np.linalg.norm(d)
    h = 1e-3
    fd = (sens.evaluate(h * d, False)[0] - sens.evaluate(-h * d, False)[0]) / (2 * h)
    assert np.linalg.norm(np.tensordot(d, dA, 1) - fd) < 1e-2 * np.linalg.norm(fd)


@pytest.mark.parametrize("law, extra", [("vc", ["--max-iter", "3"]),
                                       ("vc+ff", ["--epsilon", "10"]),
                                       ("vc+ff", ["--structure", "body"])])
def test_cli_stabilize_law_options(law, extra, capsys, tmp_path):
    """--max-iter belongs to vc+ff's BMI too, not to vc (which has none); the io law's gain and
    structure options are refused before any computation (exit 2, one line)."""
    from quadhzd.cli.app import main

    code = main(["stabilize", str(GAITS / "vision60_walk.npz"), "--law", law, *extra,
                 "-o", str(tmp_path / "out.npz"), "--validate", "none"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert f"--law {law}: {extra[0]}" in err
    assert list(tmp_path.iterdir()) == []


def test_stored_runs_use_the_recorded_law(robot):
    """The check runs and the region estimate of a file certified for a PD law run that law
    with playback's contact switching (ClosedLoopRuns -> run_stored); an io file its IO
    controller with the state guards."""
    from quadhzd.stability.verification import stored_law_controller

    g = Gait.load(GAITS / "vision60_walk.npz")
    vcff = dataclasses.replace(g, controller=StabilizedController(law="vc+ff", certificate={"law": "vc+ff"}))
    _, ctl, switching = stored_law_controller(robot, vcff)
    assert ctl.label == "vc+ff" and ctl.u_ff is not None and switching == "contact"
    _, ctl, switching = stored_law_controller(robot, Gait.load(GAITS / "vision60_walk_stable.npz"))
    assert ctl.label == "stabilized" and switching == "state"


@pytest.mark.slow
def test_stabilize_vc_ff_amble_by_the_bmi(robot):
    """The shipped amble misses the target under vc+ff (rho 1.13 at its own fixed point); the
    BMI brings the written controller below it (measured 0.866 in 2 iterations), its orbit
    pushes on the ground inside the friction cone, and the check runs converge over 40 half
    cycles; the file records the law, the parameters and the orbit with its torques."""
    from quadhzd.stability.gait_stability import stabilize

    rep = stabilize(GAITS / "vision60_amble.npz", law="vc+ff", check_steps=40, region=False,
                    physics=None, save=False, log=None)
    assert rep.status == "stabilized", rep.status
    assert rep.rho_before > 1.0 and rep.rho_after < 0.9 and rep.iterations >= 1
    out = rep.gait
    c = out.controller
    assert out.law == "vc+ff" and c.certificate["orbit_contact"]["physical"]
    assert np.any(c.law_xi) and c.orbit.u is not None and c.law_x_star is not None
    assert all(r.converged for r in rep.checks)


@pytest.mark.slow  # 32 min on a loaded machine
def test_stabilize_vc_ff_trot_over_its_corner_pieces(robot):
    """The shipped trot under vc+ff: its fixed point is near the corners of D2's and D4's
    lift-off rules (four pieces, common rate 1.537); the BMI over all four brings the rate below
    the target (measured 0.830 on the recording, |xi| 1.42); the written controller's common
    rate is below the target (measured 0.834, own piece 0.826) and the check runs converge
    (measured 0.1 %: 5.8e-3 -> 3.4e-6 in 20 half cycles).  Without a physics check no
    least-feedback stage runs (its MuJoCo choice: the CLI runs of docs/results.md)."""
    from quadhzd.stability.gait_stability import stabilize

    x = np.load(DATA / "vision60_trot_vcff_fixed_point.npy", allow_pickle=False)
    rep = stabilize(GAITS / "vision60_trot.npz", law="vc+ff", x_guess=x, region=False,
                    physics=None, save=False, log=None, workers=1)
    assert rep.status == "stabilized", rep.status
    assert rep.rho_before > 1.0 and rep.rho_after < 0.9
    assert len(rep.analysis.pieces) == 3 and rep.analysis.rate > 1.0  # the nominal law's
    assert len(rep.gait.controller.certificate["pieces"]) == 3  # the written controller's
    # no physics check: the BMI's result is written, no least-feedback stage
    assert "least" not in rep.gait.controller.certificate
    assert all(r.converged for r in rep.checks)


@pytest.mark.slow  # 43 s: two trot flows at 1e-10
def test_pieces_at_the_trot_corners(robot):
    """At the trot's vc+ff fixed point D2 and D4 end on their lift-off force 0.2 % and 1.4 % of
    their duration before their time rule: the map there has four pieces (each of the two
    ends by force or by time).  The time piece of D2 ends D2 on its cap, and its return map
    differs from the orbit's own piece by the 70 us of stance it adds, a little but not
    nothing."""
    g = Gait.load(GAITS / "vision60_trot.npz")
    x = np.load(DATA / "vision60_trot_vcff_fixed_point.npy", allow_pickle=False)
    lp = LawPoincare.from_gait(g, "vc+ff", robot=robot, nominal=True)
    own = hf.flow(lp.phases(), x, rtol=1e-10, atol=1e-10)
    br = lp.branches(own)
    assert [b["rule"] for b in br] == ["strike", "liftoff", "strike", "liftoff"]
    assert br[1]["margin"] < 0.01 and br[3]["margin"] < 0.05
    pieces = lp.pieces(br)
    assert pieces == [{}, {3: "time"}, {1: "time"}, {1: "time", 3: "time"}]
    assert lp.pieces(br, near=0.005) == [{}, {1: "time"}]
    other = lp.with_rules({1: "time"})
    assert other.rules()[1][0] == "time" and other.rules()[3][0] == "liftoff"
    res = hf.flow(other.phases(), x, rtol=1e-10, atol=1e-10)
    cap = lp.rules()[1][2]
    assert res.phases[1].s_end == pytest.approx(cap, abs=1e-12)
    assert own.phases[1].s_end < cap - 1e-5
    gap = np.linalg.norm(res.x_final - own.x_final)
    assert 1e-6 < gap < 1e-1
    # the guard piece of a domain that the time rule ends fires after the cap
    guard = lp.with_rules({1: "guard"})
    assert guard.rules() == lp.rules()
    with pytest.raises(ValueError, match="rule_override"):
        lp.with_rules({1: "force"})


@pytest.mark.slow  # 50 s: a linearization and four trot flows at 1e-12
def test_corner_pieces_are_the_other_rules_maps_to_first_order(robot):
    """A piece of the map at a corner is linearized from the own flow with the other rule's
    saltation (LawPoincare.piece_jacobian).  Against central differences of the time piece's
    own map (with_rules, D2 or D4 ended by its time rule alone, smooth around the fixed point)
    along a random direction: within 10 % (measured 0.2-1 % for D2, 0.2 % of T_v from its
    corner, 4-5 % for D4, 1.4 % away), where the own piece's Jacobian is off by 3 % (D2) and
    by a factor (D4)."""
    g = Gait.load(GAITS / "vision60_trot.npz")
    x = np.load(DATA / "vision60_trot_vcff_fixed_point.npy", allow_pickle=False)
    lp = LawPoincare.from_gait(g, "vc+ff", robot=robot, nominal=True)
    lin = hf.linearize(lp.phases(), x, rtol=1e-10, atol=1e-10)
    assert [lp.end_rule(k, pf) for k, pf in enumerate(lin.orbit.phases)] == ["guard"] * 4
    d = np.random.default_rng(0).standard_normal(x.size)
    d /= np.linalg.norm(d)
    h = 1e-6
    for k, own_off in ((1, 0.02), (3, 1.0)):
        piece = lp.with_rules({k: "time"})

        def P(z, piece=piece):
            return hf.flow(piece.phases(), z, rtol=1e-12, atol=1e-12).x_final
        fd = (P(x + h * d) - P(x - h * d)) / (2 * h)
        corner = lp.piece_jacobian(lin, {k: "time"}) @ d
        assert np.linalg.norm(corner - fd) < 0.1 * np.linalg.norm(fd), k
        assert np.linalg.norm(lin.A @ d - fd) > own_off * np.linalg.norm(fd), k
    # the own piece recomposed is the linearization's own A; a rule not "time"/"guard" refused
    assert np.allclose(lp.piece_jacobian(lin, {}), lin.A, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="rule"):
        lp.corner_projection(1, lin.orbit.phases[1], "force")
