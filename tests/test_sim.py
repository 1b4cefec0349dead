"""Closed-loop hybrid simulator (issue 3): conservation laws, IO decay, standing, mirroring, stops,
the force-only lift-off guard, early touchdowns and broken contact sequences."""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from quadhzd.hybrid import Domain, Edge, GaitCycle, edge_guard, mirror_cycle, standing
from quadhzd.io.gaitfile import Gait
from quadhzd.model.robot import LEGS, load_robot
from quadhzd.sim.control import BezierOutputs, IOController, PDController, ZeroTorque
from quadhzd.sim.runs import gait_controller
from quadhzd.sim.simulate import HEIGHT_ARM, simulate

TROT = Path(__file__).parent / "data" / "vision60_trot_n6.npz"
SHIPPED = Path(__file__).parents[1] / "src" / "quadhzd" / "data" / "gaits"  # the package's gaits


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
    assert tr.status in ("fall", "contact_sequence_broken", "completed")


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
    # the constraint null space (small: RR carries only about 2 N in this pose, and a stance foot
    # pulling on the ground breaks the contact sequence), plus a random swing-leg velocity
    j = robot.foot_jacobians(robot.q_nominal, ["FR", "RL", "RR"])
    null = np.linalg.svd(j)[2][9:].T
    x0[:18] = robot.q_nominal
    x0[18:] = null @ rng.normal(0, 0.02, null.shape[1])
    x0[18 + 6: 18 + 9] += rng.normal(0, 0.5, 3)
    # samples every 0.1 ms: the comparison interpolates one run at the other's times
    kw = dict(steps=1, switching="time", rtol=1e-10, atol=1e-10, max_step=0.01, sample_dt=1e-4)
    tr = simulate(robot, cycle, ctl, x0, **kw)
    mcycle = mirror_cycle(cycle)
    mctl = IOController(robot, mcycle, BezierOutputs(robot.mirror.outputs(outputs.alpha), outputs.durations),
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
    assert not tr.ok and tr.status in ("fall", "contact_sequence_broken")
    assert "at t =" in tr.reason and tr.t[-1] < 3.0
    if tr.status == "contact_sequence_broken":
        assert "stance foot" in tr.reason and "unloaded in D1" in tr.reason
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
    with pytest.raises(TypeError, match="liftoff"):  # one lift-off rule: the force zero
        simulate(robot, cycle, ctl, np.zeros(36), liftoff="first")
    with pytest.raises(ValueError, match="alpha: expected shape"):
        BezierOutputs(np.zeros((11, 4)), [1.0])
    with pytest.raises(ValueError, match="Bezier coefficients of 11 outputs for a robot of 12 motors"):
        IOController(robot, standing(), BezierOutputs(np.zeros((1, 11, 4)), [1.0]), epsilon=10.0)
    with pytest.raises(ValueError, match="durations: expected 2 values"):
        BezierOutputs(np.zeros((2, 12, 4)), [1.0])


# --------------------------------------------------------------------------- guards and contacts
def test_liftoff_fires_at_the_force_zero_not_at_the_designed_duration(robot):
    """The trot's pure lift-off edges end where the lifting foot's force reaches 0 (the designed
    orbit has it a little after the designed duration: the old min(force, T - s) rule fired at
    T); strikes where the striking foot's height reaches 0."""
    g = Gait.load(TROT)
    cycle, ctl = gait_controller(robot, g)
    tr = simulate(robot, cycle, ctl, np.concatenate([g.q[0], g.dq[0]]), steps=1, rtol=1e-10,
                  atol=1e-10)
    assert tr.ok, tr.reason
    durations = [d["duration"] for d in g.meta["domains"]]
    assert [e["event"] for e in tr.events] == ["impact", "liftoff", "impact", "liftoff"]
    for v, (e, edge) in enumerate(zip(tr.events, cycle.edges)):
        last = np.flatnonzero(tr.domain == v)[-1]
        guard = edge_guard(edge)
        i = LEGS.index(guard.foot)
        if guard.kind == "liftoff":
            assert abs(tr.lam[last, 3 * i + 2]) < 1e-6 * robot.mass * 9.81
            assert e["duration"] != pytest.approx(durations[v], abs=1e-8)
        else:
            assert abs(robot.foot_positions(tr.x[last, :18])[i, 2]) < 1e-9
        assert e["duration"] == pytest.approx(durations[v], rel=1e-3)


def _lifted(robot, foot_speed=0.0):
    """Nominal pose, FL foot on the ground moving down at ``foot_speed`` (FL joints only)."""
    q = robot.q_nominal.copy()
    dq = np.zeros(18)
    j = robot.foot_jacobians(q, ["FL"])
    dq[6:9] = np.linalg.solve(j[:, 6:9], [0.0, 0.0, -foot_speed])
    return np.concatenate([q, dq])


def _swing_targets(robot):
    qa = robot.q_nominal[6:]
    up, down = qa.copy(), qa.copy()
    up[[1, 2]] += [-0.2, -0.4]  # FL foot about 8 cm up
    down[[1, 2]] += [0.1, 0.2]  # FL foot below the ground
    return qa, up, down


def test_early_touchdown_of_the_striking_foot_fires_the_impact(robot):
    """FL starts 8 cm up and is driven into the ground: it lands long before min_time (5 % of a
    3 s domain) and the impact fires there; from the ground (just lifted) it fires only at the
    real touchdown, even after a dip below 0 smaller than HEIGHT_ARM."""
    cycle = GaitCycle("swing", (Domain("A", ("FR", "RL", "RR")), Domain("B", LEGS)),
                      (Edge("A", "B", strike=("FL",)), Edge("B", "A", lift=("FL",))))
    qa, up, down = _swing_targets(robot)
    x_up = _lifted(robot)
    x_up[6 + 1: 6 + 3] += [-0.2, -0.4]
    out = BezierOutputs(np.repeat(down[None, :, None], 4, axis=2).repeat(2, axis=0), [3.0, 0.3])
    tr = simulate(robot, cycle, IOController(robot, cycle, out, 20.0), x_up, steps=1)
    first = tr.events[0]
    assert first["event"] == "impact" and first["duration"] < 0.05 * 3.0
    assert abs(robot.foot_positions(tr.x[np.flatnonzero(tr.domain == 0)[-1], :18])[0, 2]) < 1e-9
    alpha = np.stack([qa, up, up, down], axis=1)
    out = BezierOutputs(np.stack([alpha, alpha]), [3.0, 0.3])
    tr = simulate(robot, cycle, IOController(robot, cycle, out, 20.0), _lifted(robot, 0.05), steps=1)
    z = np.array([robot.foot_positions(x[:18])[0, 2] for x in tr.x[tr.domain == 0]])
    assert -HEIGHT_ARM < z[: len(z) // 4].min() < -1e-5  # the dip just after the lift
    first = tr.events[0]
    assert first["event"] == "impact" and first["duration"] > 2.0


def test_unplanned_contacts_break_the_sequence(robot):
    qa, up, down = _swing_targets(robot)
    alpha = np.stack([qa, up, up, down], axis=1)
    # a swing foot that is not the striking one touches down
    tripod = GaitCycle("tripod", (Domain("T", ("FR", "RL", "RR")),), (Edge("T", "T"),))
    ctl = IOController(robot, tripod, BezierOutputs(alpha[None], [1.0]), 20.0)
    for switching in ("time", "state"):
        tr = simulate(robot, tripod, ctl, _lifted(robot, 0.05), steps=1, switching=switching)
        assert tr.status == "contact_sequence_broken"
        assert tr.reason.startswith("contact sequence broken: swing foot FL touched down in T at t = ")
        assert 0.5 < tr.t[-1] < 1.0  # the real touchdown, not the small dip after the start
    # ... unless it goes through the ground by more than HEIGHT_ARM right after lifting
    tr = simulate(robot, tripod, ctl, _lifted(robot, 0.3), steps=1, switching="time")
    assert tr.status == "contact_sequence_broken" and "swing foot FL" in tr.reason
    assert tr.t[-1] < 0.1
    # the lifting foot of a strike+lift edge unloads before the strike: broken; the same foot on
    # a pure lift-off edge: that is its guard (the force zero, early: the foot was loaded)
    q0 = robot.q_nominal.copy()
    q0[6 + 1: 6 + 3] += [-0.2, -0.4]  # FL up
    x0 = np.concatenate([q0, np.zeros(18)])
    qa0 = q0[6:]
    lift = qa0.copy()
    lift[[10, 11]] += [-0.3, -0.6]  # RR leg folds up
    alpha = np.stack([qa0, qa0, lift, lift], axis=1)
    out = BezierOutputs(np.stack([alpha, alpha]), [1.0, 0.3])
    walk_like = GaitCycle("w", (Domain("A", ("FR", "RL", "RR")), Domain("B", ("FL", "FR", "RL"))),
                          (Edge("A", "B", strike=("FL",), lift=("RR",)),
                           Edge("B", "A", strike=("RR",), lift=("FL",))))
    tr = simulate(robot, walk_like, PDController(robot, walk_like, out, 200.0, 10.0), x0, steps=1)
    assert tr.status == "contact_sequence_broken"
    assert "stance foot RR unloaded in A at t = " in tr.reason
    assert tr.events[-1]["foot"] == "RR"
    # settle on four feet first (a loaded RR), then fold RR up: the guard fires at the force
    # zero, after min_time and well before the designed duration
    stand = standing()
    pd = PDController(robot, stand, BezierOutputs(np.repeat(qa[None, :, None], 4, axis=2), [0.5]),
                      200.0, 10.0)
    settled = simulate(robot, stand, pd, np.concatenate([robot.q_nominal, np.zeros(18)]), steps=1,
                       switching="time")
    assert settled.ok and settled.lam[-1, 2::3].min() > 50
    four = GaitCycle("l", (Domain("A", LEGS), Domain("B", ("FL", "FR", "RL"))),
                     (Edge("A", "B", lift=("RR",)), Edge("B", "A", strike=("RR",))))
    fold = qa.copy()
    fold[[10, 11]] += [-0.3, -0.6]
    alpha = np.stack([qa, qa, fold, fold], axis=1)
    out = BezierOutputs(np.stack([alpha, alpha]), [0.3, 0.3])
    tr = simulate(robot, four, PDController(robot, four, out, 200.0, 10.0), settled.x[-1], steps=1)
    first = tr.events[0]
    assert first["event"] == "liftoff" and 0.05 * 0.3 < first["duration"] < 0.2
    rr = np.flatnonzero(tr.domain == 0)[-1]
    assert abs(tr.lam[rr, 3 * LEGS.index("RR") + 2]) < 1e-6


def test_io_controller_state_feedback_term(robot):
    """gamma: H0 qdd = bdd - 2 eps yd - eps^2 y + gamma (x - x*(s)); zero on x = x*."""
    cycle, outputs = tripod_setup(robot, [-0.2, -0.4])
    rng = np.random.default_rng(2)
    m = int(cycle.domains[0].motor_mask().sum())
    gamma = [rng.normal(0, 5.0, (m, 36))]
    x_ref = np.concatenate([robot.q_nominal, np.zeros(18)]) + rng.normal(0, 0.01, 36)
    eps = 10.0
    plain = IOController(robot, cycle, outputs, eps)
    fb = IOController(robot, cycle, outputs, eps, gamma=gamma, x_star=lambda v, s: x_ref)
    x = x_ref + rng.normal(0, 0.01, 36)
    s = 0.1
    qdd, _, _ = fb.closed_loop(0, s, x[:18], x[18:])
    y, yd = fb.outputs_at(0, s, x[:18], x[18:])
    _, _, bdd = fb.desired(0, s)
    h0 = fb.H0[0]
    np.testing.assert_allclose(h0 @ qdd - bdd, -2 * eps * yd - eps**2 * y + gamma[0] @ (x - x_ref),
                               atol=1e-8)
    a = fb.closed_loop(0, s, x_ref[:18], x_ref[18:])
    b = plain.closed_loop(0, s, x_ref[:18], x_ref[18:])
    for u, w in zip(a, b):
        np.testing.assert_allclose(u, w, atol=1e-9)
    with pytest.raises(ValueError, match="gamma and x_star"):
        IOController(robot, cycle, outputs, eps, gamma=gamma)
    with pytest.raises(ValueError, match=r"gamma\[0\]: expected shape"):
        IOController(robot, cycle, outputs, eps, gamma=[np.zeros((m, 35))], x_star=lambda v, s: x_ref)


def test_an_event_inside_one_step_is_not_stepped_over():
    """A function that dips below 0 and comes back between two step ends (a constant field:
    the solver takes the whole interval in one step).  solve_ivp, which compares the step ends
    only, misses it; integrate finds its first root."""
    from scipy.integrate import solve_ivp

    from quadhzd.sim.simulate import integrate

    def dip(t, x):
        return (x[0] - 0.5) ** 2 - 0.1 ** 2
    dip.terminal, dip.direction = True, -1

    def rhs(t, x):
        return np.ones(1)

    missed = solve_ivp(rhs, (0.0, 1.0), np.zeros(1), events=[dip], method="DOP853")
    # the premise: no step ends inside the dip (steps of 0, 1e-4, ..., 0.111, 1)
    assert missed.t_events[0].size == 0 and not np.any(np.abs(missed.t - 0.5) < 0.1)
    t, x, failed, fired = integrate(rhs, 0.0, np.zeros(1), 1.0, [dip])
    assert failed is None and fired is not None and fired[1] == 0
    assert fired[0] == pytest.approx(0.4, abs=1e-12) and t[-1] == fired[0]
    assert x[-1, 0] == pytest.approx(0.4, abs=1e-12)
    # a function farther from its level than its margin at both ends of a step is not sampled
    dip.margin = 0.01
    t, x, failed, fired = integrate(rhs, 0.0, np.zeros(1), 1.0, [dip])
    assert fired is None and t[-1] == 1.0


def test_pushed_trot_lift_off_inside_a_step():
    """The shipped stabilized trot pushed by 1 % (seed 101): in D2 the lifting foot FL's force
    reaches 0 a little after the designed end, dips to about -2.7 N and comes back within 1 ms.
    Compared at step ends only, DOP853's 3 ms steps stepped over it and the run stopped later
    with "stance foot FR unloaded in D2".  The lift-off guard now fires."""
    from quadhzd.model.robot import load_robot
    from quadhzd.stability.analysis import find_fixed_point, load_gait
    from quadhzd.stability.verification import run_stored

    g, _ = load_gait(SHIPPED / "vision60_trot_stable.npz")
    robot = load_robot(g.robot)
    x_star = find_fixed_point(g, robot=robot)
    run = run_stored(g, x_star, 0.01, seed=101, steps=2, robot=robot)
    assert run.status == "completed", run.reason
    assert run.errors[-1] < run.errors[0]


def test_a_diverging_trot_ends_where_a_tight_integration_ends():
    """The formerly shipped trot under its own (unstable, epsilon 10) controller from a 1 % push: in the
    first D2 the lifting foot FL's force goes from 28 N to 817 N within one 7 ms DOP853 step and
    dips to -3 N on the way.  Both step ends are far from 0, but the change across the step is
    larger than the distance: the step is searched inside, the lift-off guard fires, and the run
    stops where RK45 at 1e-10 stops it (FR unloading in the next half cycle), not at an
    unloading of FR that only follows the missed lift-off."""
    from quadhzd.model.robot import load_robot
    from quadhzd.model.section import normalize_state
    from quadhzd.sim.runs import push_state
    from quadhzd.stability.analysis import load_gait

    # the trot shipped until the gaits were re-made (cost 157.6): the case that was found on it
    g, _ = load_gait(Path(__file__).parent / "data" / "vision60_trot_c157.npz")
    robot = load_robot(g.robot)
    cycle, ctl = gait_controller(robot, g)
    # no fixed point at this gain: from the gait's first state, as `quadhzd simulate` starts
    x0 = push_state(robot, cycle, normalize_state(np.concatenate([g.q[0], g.dq[0]])), 0.01, 0)
    runs = [simulate(robot, cycle, ctl, x0, steps=2, sample_dt=None, **kw)
            for kw in ({}, dict(method="RK45", rtol=1e-10, atol=1e-11))]
    assert [tr.status for tr in runs] == ["contact_sequence_broken"] * 2
    assert runs[0].reason == runs[1].reason, [tr.reason for tr in runs]
    assert [e["event"] for e in runs[0].events][:2] == ["impact", "liftoff"]


def test_the_simulate_runner_is_sims():
    """``quadhzd simulate``'s closed-loop runner is :func:`quadhzd.sim.runs.run_gait`; the
    stability layer's ``run_gait`` is that runner with its Newton search for the fixed point.  A
    stabilized file starts from its stored ``x_star`` either way; a nominal file without a
    search starts from its first state, and says so."""
    from quadhzd.sim import runs
    from quadhzd.stability import verification

    robot = load_robot("vision60")
    g = Gait.load(SHIPPED / "vision60_walk_stable.npz")
    mine = runs.run_gait(robot, g, steps=1, perturb=1e-3)
    theirs = verification.run_gait(robot, g, steps=1, perturb=1e-3)
    assert mine.start == theirs.start == "fixed_point" and not mine.notes
    np.testing.assert_array_equal(mine.x_star, g.controller.x_star)
    np.testing.assert_array_equal(mine.errors, theirs.errors)
    nominal = Gait.load(SHIPPED / "vision60_walk.npz")
    run = runs.run_gait(robot, nominal, steps=1)
    assert run.start == "first_state" and "none given" in run.notes[0]
