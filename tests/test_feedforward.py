"""The ``vc+ff`` law: ``vc`` (PD on the file's outputs, contact switching) plus the designed
torques, in our model (:func:`quadhzd.sim.runs.law_controller`) and in MuJoCo
(:class:`quadhzd.playback.laws.VCController`).

* the feed-forward is the gait's torque rows, linear between them, held past a domain's end;
* the law is playback's, torque for torque, and differs from ``vc`` by the feed-forward alone;
* on the designed rows the ``vc+ff`` closed loop has the designed accelerations (the designed
  orbit solves it, whatever the gains), the ``vc`` one does not;
* the field's Jacobian against central differences, the clip included.
"""

from pathlib import Path

import numpy as np
import pytest

from quadhzd.io.gaitfile import Gait
from quadhzd.model.robot import load_robot
from quadhzd.sim.control import default_gains
from quadhzd.sim.runs import FeedForward, law_controller
from quadhzd.stability.poincare import LawPoincare

from fdcheck import central_jacobian

GAITS = Path(__file__).parents[1] / "gaits"
WALK = GAITS / "vision60_walk.npz"
STABLE = GAITS / "vision60_trot_stable.npz"


@pytest.fixture(scope="module")
def robot():
    return load_robot("vision60")


@pytest.fixture(scope="module")
def walk():
    return Gait.load(WALK)


def test_feedforward_is_the_designed_torque(walk):
    ff = FeedForward(walk, 2)
    for v in range(2):
        rows = np.flatnonzero(walk.domain == v)
        s = walk.t[rows] - walk.t[rows[0]]
        for k, r in enumerate(rows):  # at the rows: the rows (a repeated time: the later row)
            if k + 1 < rows.size and s[k + 1] == s[k]:
                continue
            np.testing.assert_allclose(ff(v, s[k]), walk.u[r], atol=1e-12)
        mid = 0.5 * (s[3] + s[4])
        np.testing.assert_allclose(ff(v, mid), 0.5 * (walk.u[rows[3]] + walk.u[rows[4]]),
                                   atol=1e-12)
        np.testing.assert_allclose(ff(v, s[-1] + 0.05), walk.u[rows[-1]], atol=1e-12)
        np.testing.assert_allclose(ff(v, -0.01), walk.u[rows[0]], atol=1e-12)


@pytest.mark.parametrize("path", [WALK, STABLE], ids=["nominal", "stabilized"])
def test_vc_ff_law_is_playbacks(path, robot):
    """The model's vc+ff torque is what MuJoCo's actuators apply under VCController("vc+ff"),
    and (where no motor clips) vc's torque plus the designed one."""
    from quadhzd.playback.laws import VCController
    from quadhzd.playback.reference import GaitOutputs

    gait = Gait.load(path)
    law, plain = law_controller(robot, gait, "vc+ff"), law_controller(robot, gait, "vc")
    ff = FeedForward(gait, len(gait.cycle.domains))
    out = GaitOutputs(gait, robot)
    kp, kd = default_gains(robot)
    lim = np.broadcast_to(np.asarray(gait.meta.get("effort_limit", robot.effort_limit)),
                          (robot.nu,))
    vc = VCController("vc+ff", out, robot, None, lim, kp, kd)
    n, rng = robot.nq, np.random.default_rng(0)
    x0 = np.concatenate([gait.q[0], gait.dq[0]])
    compared = 0
    for _ in range(3):
        x = x0 + np.concatenate([0.002 * rng.standard_normal(n), 0.03 * rng.standard_normal(n)])
        q, dq = x[:n], x[n:]
        for v, T in enumerate(out.durations):
            for s in (0.1 * T, 0.7 * T, 1.2 * T):
                ctrl, _ = vc.torque(None, v, s, 0, q, dq)
                deployed = np.clip(ctrl - kp * q[6:] - kd * dq[6:], -lim, lim)
                u, free = law.law(v, s, q, dq)
                np.testing.assert_allclose(u, deployed, rtol=1e-9, atol=1e-9)
                u0, free0 = plain.law(v, s, q, dq)
                both = free & free0
                np.testing.assert_allclose((u - u0)[both], ff(v, s)[both], atol=1e-9)
                compared += int(both.sum())
    assert compared > 0


def test_designed_orbit_solves_the_vc_ff_closed_loop(walk, robot):
    """At the designed rows (outputs at the Bezier fit) the vc+ff closed loop's accelerations
    are the designed ones to 2 % (relative), vc's (no torque without an error) are off by
    more than half: the designed orbit is (up to the collocation's interpolation) an orbit of
    vc+ff for any gains, which is what makes its fixed point the designed one."""
    ff_law, vc_law = law_controller(robot, walk, "vc+ff"), law_controller(robot, walk, "vc")
    errs = {"vc+ff": [], "vc": []}
    for v in range(2):
        rows = np.flatnonzero(walk.domain == v)
        s = walk.t[rows] - walk.t[rows[0]]
        for k in range(2, rows.size - 2):
            r = rows[k]
            for name, law in (("vc+ff", ff_law), ("vc", vc_law)):
                qdd, _, _ = law.closed_loop(v, s[k], walk.q[r], walk.dq[r])
                errs[name].append(np.linalg.norm(qdd - walk.ddq[r]) / np.linalg.norm(walk.ddq[r]))
    assert max(errs["vc+ff"]) < 0.02, errs["vc+ff"]  # measured: median 0.002, max 0.009
    assert np.median(errs["vc"]) > 0.5, errs["vc"]  # measured: median 1.7


def test_vc_ff_field_jacobian_matches_fd(walk, robot):
    """df/dx of the vc+ff field against central differences of the field, in both domains,
    with some motor at its clip."""
    fld = LawPoincare.from_gait(walk, "vc+ff", robot=robot).field
    rng = np.random.default_rng(2)
    x0 = np.concatenate([walk.q[0], walk.dq[0]])
    clipped = 0
    for _ in range(2):
        x = x0 + np.concatenate([0.02 * rng.standard_normal(robot.nq),
                                 0.3 * rng.standard_normal(robot.nq)])
        for v, T in enumerate(fld.law.durations):
            ev = fld.eval(v, 0.3 * T, x)
            clipped += int((~ev["free"]).sum())
            fd = central_jacobian(lambda y, v=v, T=T: fld.eval(v, 0.3 * T, y, jac=False)["f"],
                                  x, 1e-6)
            assert np.linalg.norm(ev["J"] - fd) / np.linalg.norm(fd) < 1e-6
    assert clipped > 0


# --------------------------------------------------------------------------- the fixed point
WALK_FIXED_POINT = Path(__file__).parent / "data" / "vision60_walk_vcff_fixed_point.npy"


def test_vc_ff_fixed_point_is_the_designed_orbit(walk, robot):
    """The stored vc+ff fixed point of the walk (Newton on the return map, slow test below)
    is a fixed point of today's map (|P(x) - x| small) and lies within 1 % of the designed
    state (the vc law's lies 20 times further: its orbit sags without the torques)."""
    from quadhzd.stability.core import hybrid_flow as hf
    from quadhzd.stability.poincare import normalize_state

    x = np.load(WALK_FIXED_POINT, allow_pickle=False)
    lp = LawPoincare.from_gait(walk, "vc+ff", robot=robot)
    res = hf.flow(lp.phases(), x, rtol=1e-8, atol=1e-8)
    keep = lp.keep
    assert np.linalg.norm((res.x_final - x)[keep]) < 1e-6
    design = normalize_state(np.concatenate([walk.q[0], walk.dq[0]]))
    assert np.linalg.norm((x - design)[keep]) < 0.01 * np.linalg.norm(design[keep])


def test_vc_ff_fixed_point_resimulated_converges(walk, robot):
    """The issue's proof: the fixed point of the vc+ff closed loop, re-simulated in
    :func:`quadhzd.sim.simulate.simulate` (unilateral contacts, contact switching) from a
    1 % push, converges (the section error shrinks below a quarter over 6 half cycles;
    measured: 0.09, and 3e-4 over 20)."""
    from quadhzd.sim.runs import push_state, section_errors
    from quadhzd.sim.simulate import simulate

    x = np.load(WALK_FIXED_POINT, allow_pickle=False)
    law = law_controller(robot, walk, "vc+ff")
    x0 = push_state(robot, walk.cycle, x, 0.01, 0)
    tr = simulate(robot, walk.cycle, law, x0, steps=6, switching="contact")
    assert tr.ok, (tr.status, tr.reason)
    e = section_errors(tr, x, 6)
    assert len(e) == 7 and e[-1] < 0.25 * e[0], e


@pytest.fixture(scope="module")
def ff_analysis(walk, robot):
    from quadhzd.stability.analysis import analyze

    return analyze(walk, law="vc+ff", robot=robot, fd=True)


@pytest.mark.slow
def test_vc_ff_analysis_of_the_walk(ff_analysis):
    """Newton from the designed state: the vc+ff fixed point (stored for the fast tests
    above), both domains ended by their strikes, stable at the default gains, the 33 x 33
    Jacobian against central differences of the return map."""
    an = ff_analysis
    assert an.converged and an.law == "vc+ff"
    x = np.load(WALK_FIXED_POINT, allow_pickle=False)
    assert np.linalg.norm(an.x_star - x) < 1e-6
    assert [b["rule"] for b in an.switching] == ["strike", "strike"]
    assert an.rho < 0.9  # measured 0.854
    assert an.fd_rel_error < 1e-4
