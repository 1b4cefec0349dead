"""Disturbance inputs of the vc+ff return map (issue 27, item 1): x+ = A x + B w.

The push's state change is checked by physics (an impulse on the base moves the free robot's
momentum by exactly that impulse; with stance feet, their impulses keep the feet still), the
columns of B against central finite differences of the nonlinear return map: a push added to
the section state, and the strike guard of one touchdown moved to a ground height h."""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from quadhzd.io.gaitfile import Gait
from quadhzd.model.robot import load_robot
from quadhzd.stability.core import hybrid_flow as hf
from quadhzd.stability.law_bmi import GROUND_UNIT, PUSH_UNIT, LawSensitivity, record_orbit
from quadhzd.stability.poincare import LawPoincare

GAITS = Path(__file__).parents[1] / "gaits"
DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def robot():
    return load_robot("vision60")


def test_a_push_on_the_base_moves_the_momentum_by_the_impulse(robot):
    rng = np.random.default_rng(0)
    q = robot.q_nominal.copy()
    q[3:6] += 0.2 * rng.standard_normal(3)
    q[6:] += 0.1 * rng.standard_normal(12)
    Jc = robot.base_com_jacobian(q)
    M = robot.mass_matrix(q)
    data = robot.model.createData()
    pin.jacobianCenterOfMass(robot.model, data, q)
    Jcom = data.Jcom.copy()
    for axis in range(3):
        e = np.eye(3)[axis]
        dv = np.linalg.solve(M, Jc.T @ e)  # free robot: the impulse's velocity change
        assert robot.mass * Jcom @ dv == pytest.approx(e, abs=1e-9)


def test_push_direction_holds_the_stance_feet(robot):
    g = Gait.load(GAITS / "vision60_trot.npz")
    x = np.load(DATA / "vision60_trot_vcff_fixed_point.npy", allow_pickle=False)
    sens = LawSensitivity(g, robot, None, x)
    e = sens.push_direction(x, 0)
    n = robot.nq
    J = robot.foot_jacobians(x[:n], list(g.cycle.domains[0].stance))
    assert np.abs(e[:n]).max() == 0 and np.abs(J @ e[n:]).max() < 1e-12
    # forward: the base speeds up forward by less than a free body would (the feet push back)
    assert 0 < e[n] < 1.0 / robot.mass * 1.5


@pytest.mark.slow
def test_disturbance_columns_against_finite_differences(robot):
    """On the piece of the trot's map where D2 and D4 end on their lift-off force alone (no
    time rule: smooth in a whole neighbourhood, so central differences see one piece), at the
    vc+ff fixed point."""
    g = Gait.load(GAITS / "vision60_trot.npz")
    x = np.load(DATA / "vision60_trot_vcff_fixed_point.npy", allow_pickle=False)
    lp0 = LawPoincare.from_gait(g, "vc+ff", robot=robot, nominal=True)
    sens = LawSensitivity(g, robot, record_orbit(lp0, x), x, rules={1: "guard", 3: "guard"})
    xi = np.zeros(sens.st.size)
    A, _, B, _ = sens.evaluate(xi, False, True)
    lp = sens.model(xi)
    names = sens.disturbance_names(lp)
    assert names == ["push_forward", "push_lateral", "ground:D1", "ground:D3"]
    keep, d = lp.keep, 1e-6

    def P(m, x0):
        return hf.flow(m.phases(), x0, rtol=1e-12, atol=1e-12).x_final[keep]
    for i, name in enumerate(names):
        if name.startswith("push"):
            e = PUSH_UNIT * sens.push_direction(x, 0 if name == "push_forward" else 1)
            fd = (P(lp, x + d * e) - P(lp, x - d * e)) / (2 * d)
        else:
            k = [dd.name for dd in lp.cycle.domains].index(name.split(":")[1])
            fd = (P(lp.with_rules(ground={k: d * GROUND_UNIT}), x)
                  - P(lp.with_rules(ground={k: -d * GROUND_UNIT}), x)) / (2 * d)
        assert np.linalg.norm(B[:, i] - fd) < 1e-3 * np.linalg.norm(fd), name


def test_robust_options_name_their_field():
    import quadhzd
    from quadhzd.errors import QuadhzdError

    assert quadhzd.StabilizeOptions(law="vc+ff", robust="push").robust == ("push",)
    with pytest.raises(QuadhzdError, match=r"StabilizeOptions.robust: the robust BMI is built "
                                           r"for law 'vc\+ff', not 'io'"):
        quadhzd.StabilizeOptions(robust=("push",))
    with pytest.raises(QuadhzdError, match="StabilizeOptions.robust"):
        quadhzd.StabilizeOptions(law="vc+ff", robust=("wind",))


def test_robust_flags_of_the_command_line(tmp_path, capsys):
    from quadhzd.cli import main

    gait = str(GAITS / "vision60_walk.npz")
    for argv, msg in ((["--disturbances", "push"], "--disturbances: only with --robust"),
                      (["--robust"], "--robust: the robust BMI is built for --law vc+ff"),
                      (["--law", "vc+ff", "--robust", "--disturbances", "wind"],
                       "--disturbances: expected a comma-separated list of push, ground")):
        code = main(["stabilize", gait, "-o", str(tmp_path / "o.npz"), *argv])
        err = capsys.readouterr().err
        assert code == 2 and msg in err and "Traceback" not in err, (argv, err)
    assert not (tmp_path / "o.npz").exists()


def test_the_liftoff_guard_rate_is_the_one_from_the_left(robot):
    """The saltation of a lift-off needs the force's rate in s where the force crosses its
    level.  On a recorded orbit the feed-forward torque is linear between samples, and the
    trot's D2 ends 0.4 us before the recording's last sample, where the torque's slope jumps
    (a central difference there averaged the two slopes: the map's Jacobian was then 80 % off
    its finite differences along a push); the rate used is the one from the left.  Past the
    last sample the feed-forward continues the last interval's line up to the designed
    duration (FeedForward), so the force's rate is the same on both sides of the recording's
    end: a lift-off pushed a little later sees the same torque (holding it there made the
    force fall more slowly from then on, and the map non-differentiable at its fixed point)."""
    g = Gait.load(GAITS / "vision60_trot.npz")
    x = np.load(DATA / "vision60_trot_vcff_fixed_point.npy", allow_pickle=False)
    lp0 = LawPoincare.from_gait(g, "vc+ff", robot=robot, nominal=True)
    orbit = record_orbit(lp0, x)
    sens = LawSensitivity(g, robot, orbit, x)
    lp = sens.model(np.zeros(sens.st.size))
    pf = hf.flow(lp.phases(), x, rtol=1e-10, atol=1e-10).phases[1]
    s, xm = pf.s_end, pf.x_minus
    t1 = orbit["orbit_t"][orbit["orbit_domain"] == 1]
    last = t1[-1] - t1[0]
    assert 0 < last - s < 1e-4 * lp.durations[1]  # the end sits just left of the last sample
    g_, _gx, gs = lp._guard(1, lp._evaluator(1))
    h = 1e-8
    left = (g_(s, xm) - g_(s - h, xm)) / h
    inside = (g_(last, xm) - g_(last - 1e-6, xm)) / 1e-6  # the last interval
    right = (g_(last + 2e-6, xm) - g_(last + 1e-6, xm)) / 1e-6  # past the last sample
    assert right == pytest.approx(inside, rel=1e-3)  # no kink at the recording's end
    assert gs(s, xm) == pytest.approx(left, rel=1e-3)
    # before the last interval the slope differs (the kink a central difference straddles)
    ff = sens.model(np.zeros(sens.st.size)).law.u_ff
    t_prev = t1[-2] - t1[0]
    slope_last = (ff(1, last) - ff(1, t_prev)) / (last - t_prev)
    slope_past = (ff(1, last + 1e-5) - ff(1, last)) / 1e-5
    np.testing.assert_allclose(slope_past, slope_last, rtol=1e-6, atol=1e-9)
    T = float(lp.durations[1])
    np.testing.assert_allclose(ff(1, T + 1e-3), ff(1, T), rtol=0, atol=1e-12)  # held after T


@pytest.mark.slow
def test_disturbance_sensitivities_against_finite_differences(robot):
    """dB/dxi along a random direction of the parameters against central differences of B."""
    g = Gait.load(GAITS / "vision60_trot.npz")
    x = np.load(DATA / "vision60_trot_vcff_fixed_point.npy", allow_pickle=False)
    lp0 = LawPoincare.from_gait(g, "vc+ff", robot=robot, nominal=True)
    sens = LawSensitivity(g, robot, record_orbit(lp0, x), x, rules={1: "guard", 3: "guard"})
    p = sens.st.size
    _A, _dA, _B, dB = sens.evaluate(np.zeros(p), True, True)
    dxi = 1e-3 * np.random.default_rng(0).standard_normal(p)
    fd = (sens.evaluate(dxi, False, True)[2] - sens.evaluate(-dxi, False, True)[2]) / 2
    an = np.tensordot(dxi, dB, axes=1)
    assert np.linalg.norm(an - fd) < 1e-2 * np.linalg.norm(fd)


@pytest.mark.slow  # 116 s loaded: a recording and three trot flows
def test_a_later_liftoff_sees_the_same_torque_law(robot):
    """The recorded vc+ff trot from its fixed point pushed by 0.01 % and 0.1 %: the error after a
    half cycle grows with the push in proportion (the map is differentiable at its fixed point;
    with the feed-forward held past the recording's last sample, the 0.1 % push came back 22
    times larger, 0.128 from 0.0058, the 0.01 % one 0.13 times)."""
    from quadhzd.model.section import keep
    from quadhzd.sim.runs import push_state
    from quadhzd.stability.law_bmi import law_gait

    g = Gait.load(GAITS / "vision60_trot.npz")
    x = np.load(DATA / "vision60_trot_vcff_fixed_point.npy", allow_pickle=False)
    lp0 = LawPoincare.from_gait(g, "vc+ff", robot=robot, nominal=True)
    sens = LawSensitivity(g, robot, record_orbit(lp0, x), x)
    gx = law_gait(g, robot, sens.orbit, sens.st, np.zeros(sens.st.size))
    lp = LawPoincare.from_gait(gx, "vc+ff", robot=robot)
    K = keep(robot.nq)
    base = hf.flow(lp.phases(), x, rtol=1e-10, atol=1e-10).x_final
    ratios = []
    for push in (1e-4, 1e-3):
        xp = push_state(robot, g.cycle, x, push, 0)
        out = hf.flow(lp.phases(), xp, rtol=1e-10, atol=1e-10).x_final
        ratios.append(np.linalg.norm((out - base)[K]) / np.linalg.norm((xp - x)[K]))
    assert ratios[1] == pytest.approx(ratios[0], rel=0.2), ratios
