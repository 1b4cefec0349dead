"""The Poincare map of the PD laws that run in MuJoCo (``analyze --law vc|pd``).

* the law of the field is playback's (``vc``: :class:`quadhzd.playback.laws.VCController` on
  :class:`quadhzd.playback.reference.GaitOutputs`; ``pd``: the time-based eq. 9 on
  :class:`quadhzd.playback.reference.Reference`), compared torque for torque;
* the field's Jacobian (implicit function theorem, clip included) against central differences
  of the field;
* the map's Jacobian (variational equations, guards, time rules, resets) against central
  differences of the return map along random directions (relative error < 1e-4), on the
  5-node trot (strike and force lift-off edges) from its first state;
* the CLI: ``--law`` reaches the analysis and refuses the io options.

Under time switching (pd) moving the whole robot vertically is a symmetry of the map too: the
section also drops the base height (the stance feet put at height 0), checked here; its fixed
point is a relative one, climbing or sinking by the strike heights every half cycle (slow
test: found, its 32 x 32 Jacobian against finite differences, the drift reported).

Slow (``-m slow``), on the shipped walk (the 5-node trot's vc fixed point was not found): the
whole 33 x 33 Jacobian at the vc fixed point against finite differences, the pd refusal, the
CLI's ``--json``, and the vc fixed point re-simulated in :func:`quadhzd.sim.simulate.simulate`
(``switching="contact"``, the same rule), where it stops at once: the orbit pulls on the ground.
"""

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest

from quadhzd.cli.app import main
from quadhzd.io.gaitfile import Gait
from quadhzd.model.robot import load_robot
from quadhzd.model.section import IZ
from quadhzd.sim.control import default_gains
from quadhzd.sim.runs import law_controller
from quadhzd.sim.simulate import simulate
from quadhzd.stability.analysis import analyze
from quadhzd.stability.core import hybrid_flow as hf
from quadhzd.stability.poincare import LawPoincare, normalize_state

from fdcheck import central_jacobian

DATA = Path(__file__).parent / "data" / "vision60_trot_n5.npz"
STABLE = Path(__file__).parents[1] / "gaits" / "vision60_trot_stable.npz"
FAST_RTOL = 1e-9  # flows of the fast directional check (flow error ~1e-11, / h = 1e-6)


@pytest.fixture(scope="module")
def robot():
    return load_robot("vision60")


@pytest.fixture(scope="module")
def trot():
    return Gait.load(DATA)


def first_state(gait):
    return normalize_state(np.concatenate([gait.q[0], gait.dq[0]]))


def random_states(gait, robot, k, seed=0):
    rng = np.random.default_rng(seed)
    x0 = np.concatenate([gait.q[0], gait.dq[0]])
    return [x0 + np.concatenate([0.02 * rng.standard_normal(robot.nq),
                                 0.3 * rng.standard_normal(robot.nq)]) for _ in range(k)]


# --------------------------------------------------------------------------- the law
@pytest.mark.parametrize("path", [DATA, STABLE], ids=["nominal", "stabilized"])
def test_vc_law_is_playbacks(path, robot):
    """The torque of the field's vc law is the one MuJoCo's actuators apply under
    VCController (``clip(ctrl - kp q_j - kd dq_j)``), inside a domain and past its end."""
    from quadhzd.playback.laws import VCController
    from quadhzd.playback.reference import GaitOutputs

    gait = Gait.load(path)
    law = law_controller(robot, gait, "vc")
    out = GaitOutputs(gait, robot)
    kp, kd = default_gains(robot)
    lim = np.broadcast_to(np.asarray(gait.meta.get("effort_limit", robot.effort_limit)),
                          (robot.nu,))
    vc = VCController("vc", out, robot, None, lim, kp, kd)
    n, seen_clip = robot.nq, False
    for x in random_states(gait, robot, 4):
        q, dq = x[:n], x[n:]
        for v, T in enumerate(out.durations):
            for s in (0.1 * T, 0.7 * T, 1.3 * T):
                ctrl, _ = vc.torque(None, v, s, 0, q, dq)
                deployed = np.clip(ctrl - kp * q[6:] - kd * dq[6:], -lim, lim)
                u, free = law.law(v, s, q, dq)
                np.testing.assert_allclose(u, deployed, rtol=1e-9, atol=1e-9)
                seen_clip |= not free.all()
    assert seen_clip  # the states reach the clip somewhere: its branch is compared too


def test_pd_law_is_playbacks(trot, robot):
    """pd: eq. 9 on every joint with playback's time-based reference (first half cycle)."""
    from quadhzd.playback.reference import Reference

    ref = Reference(trot, robot, "auto")
    assert ref.source == "bezier"
    law = law_controller(robot, trot, "pd")
    kp, kd = default_gains(robot)
    n = robot.nq
    for x in random_states(trot, robot, 3, seed=1):
        q, dq = x[:n], x[n:]
        for v, T in enumerate(ref.durations):
            t = ref.starts[v] + 0.4 * T
            qd, dqd, _, half, dom = ref.sample([t])
            assert half[0] == 0 and dom[0] == v
            want = np.clip(kp * (qd[0] - q[6:]) + kd * (dqd[0] - dq[6:]), -robot.effort_limit,
                           robot.effort_limit)
            np.testing.assert_allclose(law.torque(v, 0.4 * T, q, dq), want, rtol=1e-9, atol=1e-9)


# --------------------------------------------------------------------------- the field
@pytest.mark.parametrize("law", ["vc", "pd"])
def test_torque_law_field_jacobian_matches_fd(trot, robot, law):
    """df/dx of the field (IFT on the contact residual, -B du/dx with the clip) against central
    differences of the field, in every domain, saturated motors included."""
    lp = LawPoincare.from_gait(trot, law, robot=robot)
    fld = lp.field
    clipped = 0
    for x in random_states(trot, robot, 2, seed=2):
        for v, T in enumerate(lp.durations):
            s = 0.3 * T
            ev = fld.eval(v, s, x)
            clipped += int((~ev["free"]).sum())
            fd = central_jacobian(lambda y, v=v, s=s: fld.eval(v, s, y, jac=False)["f"], x, 1e-6)
            err = np.linalg.norm(ev["J"] - fd) / np.linalg.norm(fd)
            assert err < 1e-6, (law, v, err)
    assert clipped > 0


# --------------------------------------------------------------------------- the map
@pytest.mark.parametrize("law", ["vc", "pd"])
def test_law_poincare_jacobian_matches_fd_direction(trot, robot, law):
    """A d (variational) against (P(x + h d) - P(x - h d)) / 2h along a random direction d,
    relative error < 1e-4 on the 33 reduced coordinates, from the trot's first state (vc: its
    strikes by contact, its lift-offs by the time rule; pd: time switching with the impacts
    at the designed times).  The whole matrix at the fixed points: the slow test below."""
    lp = LawPoincare.from_gait(trot, law, robot=robot)
    phases = lp.phases()
    x0 = first_state(trot)
    lin = hf.linearize(phases, x0, rtol=FAST_RTOL, atol=FAST_RTOL)
    rules = [b["rule"] for b in lp.branches(lin.orbit)]
    assert rules == (["time"] * 4 if law == "pd" else ["strike", "time", "strike", "time"])
    rng = np.random.default_rng(4)
    h = 1e-5
    d = rng.standard_normal(x0.size) * np.maximum(1.0, np.abs(x0))
    d /= np.linalg.norm(d)
    fd = (hf.return_map(phases, x0 + h * d, rtol=FAST_RTOL, atol=FAST_RTOL)
          - hf.return_map(phases, x0 - h * d, rtol=FAST_RTOL, atol=FAST_RTOL)) / (2 * h)
    keep = lp.keep
    err = np.linalg.norm((lin.A @ d - fd)[keep]) / np.linalg.norm(fd[keep])
    assert err < 1e-4, (law, err)
    # time switching: moving the robot vertically is a symmetry of the pd map, which the section
    # removes (the base height dropped, the stance feet put at 0: no eigenvalue 1 left); not of
    # the contact-switched vc map (strikes at height 0)
    eig = np.linalg.eigvals(lp.reduce(lin.A))
    gap = float(np.min(np.abs(eig - 1)))
    assert gap > 1e-3, (law, gap)
    if law == "pd":
        assert keep.size == 32 and IZ not in keep
        assert np.abs(lin.A[:, IZ]).max() < 1e-9  # the map does not see the base height
        assert abs(lp.level(lin.orbit.x_final)[0]) < 1e-12
    else:
        assert keep.size == 33 and np.abs(lin.A[:, IZ]).max() > 1e-3


# --------------------------------------------------------------------------- CLI
def run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse
            code = exc.code
    return code, out.getvalue(), err.getvalue()


@pytest.mark.parametrize("extra", [["--epsilon", "10"], ["--liftoff", "time"]])
def test_cli_law_refuses_io_options(extra):
    code, out, err = run(["analyze", str(DATA), "--law", "vc", *extra] + ["--json"])
    assert code == 2 and out == ""
    assert "io law" in err


def test_cli_law_choices():
    code, out, err = run(["analyze", str(DATA), "--law", "lqr"])
    assert code == 2 and "invalid choice: 'lqr'" in err


WALK = Path(__file__).parents[1] / "gaits" / "vision60_walk.npz"  # its vc fixed point is found


@pytest.mark.slow
def test_cli_analyze_vc_json():
    code, out, err = run(["analyze", str(WALK), "--law", "vc", "--json"])
    assert code == 0, err
    doc = json.loads(out)
    assert doc["law"] == "vc" and doc["rho"] > 0 and doc["epsilon"] is None
    assert len(doc["eigenvalues"]) == 33
    assert [b["domain"] for b in doc["switching"]] == ["D1", "D2"]


# --------------------------------------------------------------------------- fixed points
@pytest.fixture(scope="module")
def walk():
    return Gait.load(WALK)


@pytest.fixture(scope="module")
def vc_analysis(walk, robot):
    """The shipped walk's (the 5-node trot's vc fixed point was not found by damped Newton)."""
    return analyze(walk, law="vc", robot=robot, fd=True)


@pytest.mark.slow
def test_vc_fixed_point_jacobian_matches_fd(vc_analysis):
    """At the vc law's own fixed point (Newton on the return map; not the designed orbit):
    the 33 x 33 reduced Jacobian against central differences, relative error < 1e-4."""
    an = vc_analysis
    assert an.converged and an.residual_after < 1e-8 and an.law == "vc"
    assert an.residual_before > 1e-4  # the PD law does not run the designed orbit
    assert an.fd_rel_error < 1e-4
    assert abs(an.rho - an.rho_fd) < 1e-3 * an.rho


@pytest.mark.slow
def test_pd_relative_fixed_point(walk, robot):
    """The time-switched pd map modulo the vertical symmetry: Newton finds its fixed point (a
    relative one: the walk's feet strike 10.5 mm above and 4.5 mm below the stance feet at
    the designed times, so the robot climbs 3 mm per half cycle), and the 32 x 32 Jacobian
    there agrees with central differences (relative error < 1e-4)."""
    an = analyze(walk, law="pd", robot=robot, fd=True)
    assert an.converged and an.residual_after < 1e-8 and an.A.shape == (32, 32)
    assert an.fd_rel_error < 1e-4 and abs(an.rho - an.rho_fd) < 1e-3 * an.rho
    drift = an.as_dict()["drift"]
    assert [st["foot"] for st in drift["strikes"]] == ["FL", "RR"]
    assert abs(drift["climb"]) > 1e-4 and max(abs(st["height"]) for st in drift["strikes"]) > 1e-3
    assert any("climbs" in line for line in an.lines())


@pytest.mark.slow
def test_vc_fixed_point_resimulated(vc_analysis, walk, robot):
    """The vc fixed point in the simulator with the same law and switching.  The map has
    bilateral stance constraints; the simulator's are unilateral, and at the walk's vc fixed
    point stance foot FR pulls (about -98 N at the start of D1): the run stops at once, which
    is why ``stabilize --law vc`` refuses this orbit as not physical."""
    an = vc_analysis
    law = law_controller(robot, walk, "vc")
    x = an.x_star
    n = robot.nq
    _, lam, _ = law.closed_loop(0, 0.0, x[:n], x[n:])
    assert lam[2] < -50  # FR, the first stance foot of D1
    tr = simulate(robot, walk.cycle, law, x, steps=1, switching="contact", rtol=1e-10,
                  atol=1e-10, sample_dt=None)
    assert tr.status == "contact_sequence_broken" and "FR unloaded in D1" in tr.reason


@pytest.mark.parametrize("law", ["vc+ff", None])
def test_analyze_hands_newton_and_the_jacobian_their_own_tolerances(walk, robot, monkeypatch, law):
    """Both paths of ``analyze`` (a PD law's and the io law's) through their shared
    Newton-then-Jacobian step: Newton gets its tolerances by keyword (the PD laws' flows at
    1e-10 or finer, a residual of 1e-8 at best), the Jacobian the caller's ``rtol``.  Stubs stop the
    run before any flow, so this is fast; the real runs are the slow tests above.  (A refactor
    once passed ``rtol`` twice here and every ``--law`` analysis raised a TypeError.)"""
    from types import SimpleNamespace

    from quadhzd.stability import analysis

    class Stop(Exception):
        pass

    seen = {}

    def fake_newton(gait, phases, x0, **kw):
        seen["newton"] = kw
        return SimpleNamespace(x=np.asarray(x0, float), history=[1.0], residual=0.0,
                               iterations=0, converged=True)

    def fake_jacobian(gait, phases, x, rtol):
        seen["jacobian"] = rtol
        raise Stop

    monkeypatch.setattr(analysis, "_fixed_point", fake_newton)
    monkeypatch.setattr(analysis, "_linearize", fake_jacobian)
    with pytest.raises(Stop):
        analyze(walk, law=law, robot=robot, rtol=1e-9, tol=1e-11)
    assert seen["jacobian"] == 1e-9
    if law is None:
        assert seen["newton"]["tol"] == 1e-11 and "rtol" not in seen["newton"]
    else:
        assert seen["newton"] == {"tol": analysis.LAW_TOL, "max_newton": 20,
                                  "rtol": analysis.LAW_RTOL, "law": law}
