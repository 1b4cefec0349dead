"""Closed-loop hybrid simulator (issue 3): conservation laws, IO decay, standing, mirroring, stops."""

import numpy as np
import pinocchio as pin
import pytest

from quadhzd.control import BezierOutputs, IOController, PDController, ZeroTorque
from quadhzd.hybrid import Domain, Edge, GaitCycle, mirror_alpha, mirror_cycle, standing
from quadhzd.robot import LEGS, load_robot
from quadhzd.sim import simulate


@pytest.fixture(scope="module")
def robot():
    return load_robot("vision60")


def energy(robot, x):
    q, dq = x[:18], x[18:]
    ke, pe = robot.functions["energy"](q, dq)
    return float(ke) + float(pe)


def flight_cycle():
    return GaitCycle("flight", (Domain("F", ()),), (Edge("F", "F", relabel=True),), allow_flight=True)


def test_free_flight_conserves_energy_and_momentum(robot):
    rng = np.random.default_rng(0)
    q = robot.q_nominal.copy()
    q[2] = 50.0  # high enough not to land within 1 s
    dq = rng.normal(0, 1.0, 18)
    cycle = flight_cycle()
    tr = simulate(robot, cycle, ZeroTorque(robot, cycle, durations=[1.0]), np.concatenate([q, dq]),
                  steps=1, switching="time", rtol=1e-11, atol=1e-11, method="DOP853")
    assert tr.ok, tr.reason
    assert tr.t[-1] == pytest.approx(1.0)
    e = np.array([energy(robot, x) for x in tr.x])
    assert np.abs(e - e[0]).max() < 1e-7 * max(1.0, abs(e[0]))
    # linear momentum changes by gravity only; angular momentum about the CoM is conserved
    data = robot.model.createData()
    h = []
    for t, x in zip(tr.t, tr.x):
        pin.computeCentroidalMomentum(robot.model, data, x[:18], x[18:])
        h.append(np.concatenate([data.hg.linear - robot.mass * np.array([0, 0, -9.81]) * t, data.hg.angular]))
    h = np.array(h)
    assert np.abs(h - h[0]).max() < 1e-7


def test_passive_stance_does_not_gain_energy(robot):
    cycle = GaitCycle("stand4", (Domain("S", LEGS),), (Edge("S", "S", relabel=True),))
    x0 = np.concatenate([robot.q_nominal, np.zeros(18)])
    tr = simulate(robot, cycle, ZeroTorque(robot, cycle, durations=[1.0]), x0, steps=1, switching="time",
                  rtol=1e-10, atol=1e-10)
    e = np.array([energy(robot, x) for x in tr.x])
    assert len(e) > 10
    assert e.max() <= e[0] + 1e-7 * abs(e[0])
    # with no torque the robot sags: it stops with a reason (fall or lost contact), not silently
    assert tr.status in ("fall", "negative_force", "completed")


def test_standing_pd_stays_up_for_5_s(robot):
    cycle = standing()
    qa = robot.q_nominal[6:]
    outputs = BezierOutputs(np.repeat(qa[None, :, None], 4, axis=2), [1.0])
    ctl = PDController(robot, cycle, outputs, kp=200.0, kd=10.0)
    tr = simulate(robot, cycle, ctl, np.concatenate([robot.q_nominal, np.zeros(18)]), steps=5,
                  switching="time")
    assert tr.ok, tr.reason
    assert tr.t[-1] == pytest.approx(5.0)
    assert (tr.lam[:, 2::3] > 0).all()  # four feet down the whole time
    assert abs(tr.x[-1, 2] - robot.standing_height) < 0.03
    feet = robot.foot_positions(tr.x[-1, :18])
    assert np.abs(feet[:, 2]).max() < 1e-6


def tripod_setup(robot, offset):
    cycle = GaitCycle("tripod", (Domain("T", ("FR", "RL", "RR")),), (Edge("T", "T"),))
    qa = robot.q_nominal[6:].copy()
    target = qa.copy()
    target[[1, 2]] += offset  # FL hip pitch and knee: lift the swing foot
    alpha = np.repeat(target[None, :, None], 6, axis=2)
    return cycle, BezierOutputs(alpha, [0.5])


def test_io_controller_drives_outputs_to_zero_at_the_designed_rate(robot):
    eps = 12.0
    cycle, outputs = tripod_setup(robot, [-0.2, -0.4])
    ctl = IOController(robot, cycle, outputs, epsilon=eps)
    x0 = np.concatenate([robot.q_nominal, np.zeros(18)])
    tr = simulate(robot, cycle, ctl, x0, steps=1, switching="time", rtol=1e-10, atol=1e-10, max_step=0.01)
    assert tr.ok, tr.reason
    y = np.array([ctl.outputs_at(0, t, x[:18], x[18:])[0] for t, x in zip(tr.t, tr.x)])
    y0 = y[0]
    expected = np.outer((1 + eps * tr.t) * np.exp(-eps * tr.t), y0)
    assert np.abs(y - expected).max() < 1e-6 * np.abs(y0).max()
    # fit the decay rate of |y| on the tail: log(|y| / (1 + eps t)) is linear with slope -eps
    norm = np.linalg.norm(y, axis=1)
    sel = (tr.t > 0.1) & (norm > 1e-12)
    slope = np.polyfit(tr.t[sel], np.log(norm[sel] / (1 + eps * tr.t[sel])), 1)[0]
    assert slope == pytest.approx(-eps, rel=1e-3)


def test_mirrored_trajectory_is_a_trajectory_of_the_mirrored_cycle(robot):
    cycle, outputs = tripod_setup(robot, [-0.2, -0.4])
    ctl = IOController(robot, cycle, outputs, epsilon=10.0)
    rng = np.random.default_rng(4)
    x0 = np.concatenate([robot.q_nominal, np.zeros(18)])
    x0[18:] = 0.0
    x0[[3, 4, 5]] += rng.normal(0, 0.01, 3)
    x0[[0, 1]] += rng.normal(0, 0.1, 2)
    # keep the stance feet of the tripod on the ground: start from the nominal pose, random velocity in
    # the constraint null space
    j = robot.foot_jacobians(robot.q_nominal, ["FR", "RL", "RR"])
    null = np.linalg.svd(j)[2][9:].T
    x0[:18] = robot.q_nominal
    x0[18:] = null @ rng.normal(0, 0.2, null.shape[1])
    kw = dict(steps=1, switching="time", rtol=1e-10, atol=1e-10, max_step=0.01)
    tr = simulate(robot, cycle, ctl, x0, **kw)
    mcycle = mirror_cycle(cycle)
    mctl = IOController(robot, mcycle, BezierOutputs(mirror_alpha(robot, outputs.alpha), outputs.durations),
                        epsilon=10.0)
    trm = simulate(robot, mcycle, mctl, robot.mirror.x(x0), **kw)
    assert tr.ok and trm.ok
    # compare at common times by interpolation of the mirrored run
    for k in range(0, 18 * 2):
        xm = np.interp(tr.t, trm.t, trm.x[:, k])
        ref = robot.mirror.x(tr.x)[:, k]
        assert np.abs(xm - ref).max() < 1e-5


def test_simulator_stops_with_a_reason(robot):
    cycle = standing()
    outputs = BezierOutputs(np.repeat(robot.q_nominal[6:][None, :, None], 4, axis=2), [1.0])
    weak = PDController(robot, cycle, outputs, kp=0.0, kd=0.0)
    tr = simulate(robot, cycle, weak, np.concatenate([robot.q_nominal, np.zeros(18)]), steps=3, switching="time")
    assert not tr.ok and tr.status in ("fall", "negative_force")
    assert "at t =" in tr.reason and tr.t[-1] < 3.0
    # a guard that never fires: a strike edge for a foot that never comes down
    cyc = GaitCycle("never", (Domain("A", ("FR", "RL", "RR")), Domain("B", LEGS)),
                    (Edge("A", "B", strike=("FL",)), Edge("B", "A", lift=("FL",), relabel=False)))
    qa = robot.q_nominal[6:].copy()
    qa[[1, 2]] += [-0.2, -0.4]
    out = BezierOutputs(np.repeat(qa[None, :, None], 4, axis=2).repeat(2, axis=0), [0.2, 0.2])
    tr = simulate(robot, cyc, IOController(robot, cyc, out, 10.0), np.concatenate([robot.q_nominal, np.zeros(18)]),
                  steps=1, max_time_factor=2.0)
    assert tr.status == "guard_never_fired" and "A->B" in tr.reason


def test_bad_simulate_arguments(robot):
    cycle = standing()
    ctl = ZeroTorque(robot, cycle, durations=[1.0])
    with pytest.raises(ValueError, match="x0: expected shape"):
        simulate(robot, cycle, ctl, np.zeros(5))
    with pytest.raises(ValueError, match="switching"):
        simulate(robot, cycle, ctl, np.zeros(36), switching="sometimes")
    with pytest.raises(ValueError, match="alpha: expected shape"):
        BezierOutputs(np.zeros((1, 11, 4)), [1.0])
    with pytest.raises(ValueError, match="durations: expected 2 values"):
        BezierOutputs(np.zeros((2, 12, 4)), [1.0])
