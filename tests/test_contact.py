"""quadhzd.model.contact: the one contact-dynamics model (model/data split) against Pinocchio's own
contact algorithms, and the properties its callers rely on."""

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from quadhzd.hybrid import Domain, constrained_dynamics, control_affine, trot
from quadhzd.model.contact import ContactModel, casadi_forward, casadi_impulse, casadi_io
from quadhzd.model.robot import LEGS, load_robot
from quadhzd.sim.control import BezierOutputs, IOController

STANCES = [(), ("FR",), ("FL", "RR"), ("FL", "FR", "RL"), LEGS]


@pytest.fixture(scope="module")
def robot():
    return load_robot("vision60")


def states(robot, n=6, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = robot.q_nominal + rng.normal(0.0, 0.2, robot.nq)
        yield q, rng.normal(0.0, 1.0, robot.nq), rng.normal(0.0, 8.0, 12)


def rel(a, b):
    return float(np.abs(np.asarray(a) - b).max() / max(np.abs(b).max(), 1.0))


def pin_constraint_dynamics(robot, stance, q, dq, tau):
    """Pinocchio's constraintDynamics with 3D point contacts at the feet (world-aligned)."""
    m = robot.model
    cms = []
    for leg in stance:
        fr = m.frames[robot.foot_frames[leg]]
        cms.append(pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, m, fr.parentJoint, fr.placement,
                                            pin.LOCAL_WORLD_ALIGNED))
    cds = pin.StdVec_RigidConstraintData([c.createData() for c in cms])
    cms = pin.StdVec_RigidConstraintModel(cms)
    data = m.createData()
    pin.initConstraintDynamics(m, data, cms, cds)
    a = pin.constraintDynamics(m, data, q, dq, tau, cms, cds, pin.ProximalSettings(1e-14, 0.0, 1))
    return a.copy(), data.lambda_c.copy()


@pytest.mark.parametrize("stance", STANCES[1:])
def test_forward_matches_pinocchio_constraint_dynamics(robot, stance):
    mask = np.ones(12, bool)
    mask[[1, 7]] = False  # two motors off: their torque must not act
    model = ContactModel(robot, stance, mask)
    data = model.create_data()
    for q, dq, u in states(robot):
        qdd, lam = model.forward(model.calc(data, q, dq), u)
        a, f = pin_constraint_dynamics(robot, stance, q, dq, robot.B @ (u * mask))
        assert rel(qdd, a) < 1e-10
        assert rel(lam, f) < 1e-10
        # and the equations themselves
        assert np.abs(data.D @ qdd + data.h - model.Bv @ u - data.J.T @ lam).max() < 1e-8
        assert np.abs(data.J @ qdd + data.drift).max() < 1e-8


def test_forward_without_contact_is_aba(robot):
    model = ContactModel(robot, ())
    data = model.create_data()
    for q, dq, u in states(robot):
        qdd, lam = model.forward(model.calc(data, q, dq), u)
        assert lam.shape == (0,)
        ref = pin.aba(robot.model, robot.model.createData(), q, dq, robot.B @ u)
        assert rel(qdd, ref) < 1e-10


@pytest.mark.parametrize("stance", STANCES[1:])
def test_impulse_matches_pinocchio_impulse_dynamics(robot, stance):
    model = ContactModel(robot, stance)
    data = model.create_data()
    for q, dq, _ in states(robot, seed=1):
        dq_plus, imp = model.impulse(model.calc(data, q), dq)
        pd = robot.model.createData()
        ref = pin.impulseDynamics(robot.model, pd, q, dq, robot.foot_jacobians(q, list(stance)), 0.0, 0.0)
        assert rel(dq_plus, ref) < 1e-10
        assert rel(imp, pd.impulse_c) < 1e-9
        assert np.abs(data.J @ dq_plus).max() < 1e-10
        # Robot.impact delegates here: the same numbers
        r_dq, r_imp = robot.impact(q, dq, stance)
        assert np.array_equal(r_dq, dq_plus) and np.array_equal(r_imp, imp)


def test_impulse_with_iota_holds_the_feet_and_adds_the_push(robot):
    stance = ("FL", "RR")
    model = ContactModel(robot, stance)
    q, dq, _ = next(states(robot, seed=2))
    data = model.calc(model.create_data(), q)
    iota = np.zeros(robot.nq)
    iota[:6] = [1.0, -2.0, 0.5, 0.1, 0.3, -0.2]
    dq_plus, lam = model.impulse(data, dq, iota)
    assert np.abs(data.J @ dq_plus).max() < 1e-10
    assert np.abs(data.D @ (dq_plus - dq) - iota - data.J.T @ lam).max() < 1e-9


def test_control_affine_is_forward_dynamics_affine_in_u(robot):
    dom = Domain("D", ("FL", "FR", "RR"))
    model = ContactModel.of(robot, dom)
    data = model.create_data()
    for q, dq, u in states(robot, seed=3):
        model.calc(data, q, dq)
        f, g = model.control_affine(data)
        qdd, _ = model.forward(data, u)
        assert rel((f + g @ u)[robot.nq:], qdd) < 1e-11
        assert np.array_equal(f[:robot.nq], dq)
        fh, gh = control_affine(robot, dom, q, dq)
        assert np.array_equal(f, fh) and np.array_equal(g, gh)
        assert np.array_equal(qdd, constrained_dynamics(robot, dom, q, dq, u)[0])


def test_factorization_is_reused_at_one_state_and_dropped_on_refill(robot):
    model = ContactModel(robot, ("FL", "RR"))
    (q, dq, u), (q2, dq2, _) = list(states(robot, n=2, seed=4))
    data = model.calc(model.create_data(), q, dq)
    assert data.kkt_lu is None
    qdd, _ = model.forward(data, u)
    lu = data.kkt_lu
    model.impulse(data, dq)
    assert data.kkt_lu is lu
    keep = qdd.copy()
    model.calc(data, q2, dq2)
    assert data.kkt_lu is None
    assert np.array_equal(qdd, keep)  # a result handed out is never overwritten


@pytest.mark.parametrize("stance", [("FL", "RR"), ("FL", "FR", "RL")])
def test_io_realizes_the_demanded_output_accelerations(robot, stance):
    dom = Domain("D", stance)
    model = ContactModel.of(robot, dom)
    data = model.create_data()
    rng = np.random.default_rng(5)
    H = np.eye(robot.nq)[robot.actuated[model.mask]]
    H[:, 4:6] += rng.normal(0.0, 0.3, (model.m, 2))  # outputs mixing in body pitch and roll
    for q, dq, _ in states(robot, seed=5):
        acc = rng.normal(0.0, 5.0, model.m)
        qdd, lam, ua = model.io(model.calc(data, q, dq), H, acc)
        assert np.abs(H @ qdd - acc).max() < 1e-9
        assert np.abs(data.J @ qdd + data.drift).max() < 1e-9
        assert np.abs(data.D @ qdd + data.h - model.Ba @ ua - data.J.T @ lam).max() < 1e-8
        # the torque, fed back through the forward dynamics, gives the same motion
        u = np.zeros(12)
        u[model.mask] = ua
        qdd_f, lam_f = model.forward(data, u)
        assert rel(qdd_f, qdd) < 1e-9 and rel(lam_f, lam) < 1e-9
        # io_solve reuses the io LU: K^-1 K = I
        eye = np.eye(len(acc) + robot.nq + model.k)
        assert np.abs(model.io_solve(data, model.io_matrix(data, H)) - eye).max() < 1e-9


def _io_equalities_hold(model, data, qdd, lam, ua, tol=1e-8):
    assert np.abs(data.J @ qdd + data.drift).max() < tol
    assert np.abs(data.D @ qdd + data.h - model.Ba @ ua - data.J.T @ lam).max() < tol * 1e3


def test_io_variants_equal_the_exact_law_where_it_is_feasible(robot):
    """Standing on FL and RR near the nominal pose with modest output demands: the exact law's
    forces lie in their cones and its torques within the limits, so the least-squares variant
    gives the same solution and the QP variant the same up to its regularization."""
    model = ContactModel(robot, ("FL", "RR"), np.arange(12) != 10)
    rng = np.random.default_rng(8)
    q, dq = robot.q_nominal.copy(), 0.05 * rng.normal(size=robot.nq)
    data = model.calc(model.create_data(), q, dq)
    H = np.eye(robot.nq)[robot.actuated[model.mask]]
    acc = rng.normal(0.0, 1.0, model.m)
    ref = np.concatenate(model.io(data, H, acc))
    lam_ref = ref[robot.nq:robot.nq + model.k].reshape(-1, 3)
    assert np.all(np.hypot(lam_ref[:, 0], lam_ref[:, 1]) < 0.6 * lam_ref[:, 2])  # inside the cone
    ls = np.concatenate(model.io_least_squares(data, H, acc))
    assert rel(ls, ref) < 1e-9
    qp = model.io_qp(data, H, acc, mu=0.6, limit=robot.effort_limit[model.mask])
    assert rel(np.concatenate(qp), ref) < 1e-4
    _io_equalities_hold(model, data, *qp, tol=1e-6)


def test_io_qp_gives_up_tracking_before_the_ground_pulls_or_a_motor_saturates(robot):
    """A demand whose exact law pulls on a stance foot and exceeds the torque limit: the QP's
    forces stay in their Coulomb cones, its torques within the limits, and the dynamics and
    contact rows still hold; the least-squares variant keeps them too (but pulls)."""
    model = ContactModel(robot, ("FL", "FR", "RR"))
    rng = np.random.default_rng(9)
    q, dq = robot.q_nominal.copy(), 0.05 * rng.normal(size=robot.nq)
    data = model.calc(model.create_data(), q, dq)
    H = np.eye(robot.nq)[robot.actuated]
    acc = rng.normal(0.0, 400.0, model.m)
    limit, mu = 0.5 * robot.effort_limit, 0.5
    qdd, lam, ua = model.io_least_squares(data, H, acc)
    _io_equalities_hold(model, data, qdd, lam, ua)
    f = lam.reshape(-1, 3)
    assert f[:, 2].min() < 0 or np.abs(ua).max() > limit.max()  # the exact law is infeasible here
    qdd, lam, ua = model.io_qp(data, H, acc, mu=mu, limit=limit)
    f = lam.reshape(-1, 3)
    assert np.all(np.hypot(f[:, 0], f[:, 1]) <= mu * f[:, 2] + 1e-6)
    assert np.all(np.abs(ua) <= limit + 1e-6)
    _io_equalities_hold(model, data, qdd, lam, ua, tol=1e-6)


def test_io_falls_back_to_least_squares_when_singular(robot):
    model = ContactModel(robot, ("FL", "RR"))
    q, dq, _ = next(states(robot, seed=6))
    data = model.calc(model.create_data(), q, dq)
    H = np.eye(robot.nq)[robot.actuated]
    H[3] = 0.0  # an output row of zeros: the bordered matrix is exactly singular
    acc = np.ones(12)
    qdd, lam, ua = model.io(data, H, acc)
    assert data.io_lu is None
    ref = np.linalg.lstsq(model.io_matrix(data, H), np.concatenate([-data.h, -data.drift, acc]), rcond=None)[0]
    assert np.array_equal(np.concatenate([qdd, lam, ua]), ref)
    with pytest.raises(np.linalg.LinAlgError):
        model.io_solve(data, np.zeros(ref.size))


def test_io_controller_is_the_io_solve(robot):
    cycle = trot()
    alpha = np.repeat(robot.q_nominal[6:][None, :, None], 6, axis=2).repeat(len(cycle.domains), 0)
    ctrl = IOController(robot, cycle, BezierOutputs(alpha, np.full(len(cycle.domains), 0.2)), 10.0)
    for v, dom in enumerate(cycle.domains):
        model = ContactModel.of(robot, dom)
        for q, dq, _ in states(robot, n=2, seed=7 + v):
            qdd, lam, u = ctrl.closed_loop(v, 0.05, q, dq)
            b, bd, bdd = ctrl.desired(v, 0.05)
            h0 = ctrl.H0[v]
            acc = bdd - 20.0 * (h0 @ dq - bd) - 100.0 * (h0 @ q - b)
            ref = model.io(model.calc(model.create_data(), q, dq), h0, acc)
            assert np.array_equal(qdd, ref[0]) and np.array_equal(lam, ref[1])
            assert np.array_equal(u[model.mask], ref[2]) and not u[~model.mask].any()


def pin_terms(robot, stance, q, dq):
    """D, h, J, Jdot dq straight from Pinocchio (not through the robot's methods)."""
    m = robot.model
    d = m.createData()
    D = pin.crba(m, d, q)
    D = np.triu(D) + np.triu(D, 1).T
    h = pin.rnea(m, d, q, dq, np.zeros(robot.nq))
    pin.forwardKinematics(m, d, q, dq, np.zeros(robot.nq))
    pin.computeJointJacobians(m, d, q)
    pin.updateFramePlacements(m, d)
    J, drift = [], []
    for leg in stance:
        fid = robot.foot_frames[leg]
        J.append(pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)[:3])
        drift.append(pin.getFrameClassicalAcceleration(m, d, fid, pin.LOCAL_WORLD_ALIGNED).linear)
    return D, h, np.vstack(J), np.concatenate(drift)


def test_set_with_external_quantities_gives_the_results_of_calc(robot):
    stance = ("FL", "FR", "RL")
    model = ContactModel.of(robot, Domain("D", stance))  # 9 motors: a regular io system
    ext, own = model.create_data(), model.create_data()
    H = np.eye(robot.nq)[robot.actuated[model.mask]]
    for q, dq, u in states(robot, seed=8):
        model.calc(own, q, dq)
        model.set(ext, *pin_terms(robot, stance, q, dq))
        for a, b in zip(model.forward(ext, u), model.forward(own, u)):
            assert rel(a, b) < 1e-10
        for a, b in zip(model.impulse(ext, dq), model.impulse(own, dq)):
            assert rel(a, b) < 1e-10
        acc = np.linspace(-1.0, 1.0, model.m)
        for a, b in zip(model.io(ext, H, acc), model.io(own, H, acc)):
            assert rel(a, b) < 1e-10
        # the very same arrays give the very same bits
        same = model.set(model.create_data(), own.D, own.h, own.J, own.drift)
        assert all(np.array_equal(a, b) for a, b in zip(model.forward(same, u), model.forward(own, u)))


def test_set_checks_shapes_and_model_checks_feet(robot):
    model = ContactModel(robot, ("FL", "RR"))
    n = robot.nq
    with pytest.raises(ValueError, match=r"J: expected shape \(6, 18\)"):
        model.set(model.create_data(), np.eye(n), np.zeros(n), np.zeros((3, n)), np.zeros(3))
    with pytest.raises(ValueError, match="D: expected shape"):
        model.set(model.create_data(), np.eye(3), np.zeros(n), np.zeros((6, n)), np.zeros(6))
    with pytest.raises(ValueError, match="legs: unknown foot 'XX'"):
        ContactModel(robot, ("XX",))
    with pytest.raises(ValueError, match="motors: expected 12"):
        ContactModel(robot, ("FL",), np.ones(3, bool))


def test_casadi_twins_match_the_numeric_solves(robot):
    dom = Domain("D", ("FL", "RR"))
    model = ContactModel.of(robot, dom)
    data = model.create_data()
    fun = casadi_forward(robot, dom)
    n = robot.nq
    qs, dqs = ca.MX.sym("q", n), ca.MX.sym("dq", n)
    H = np.eye(n)[robot.actuated[model.mask]]
    acc = np.linspace(-2.0, 2.0, model.m)
    io_fun = ca.Function("io", [qs, dqs], list(casadi_io(model, qs, dqs, ca.DM(H), ca.DM(acc))))
    imp_fun = ca.Function("imp", [qs, dqs], list(casadi_impulse(robot, dom.stance, qs, dqs)))
    for q, dq, u in states(robot, n=3, seed=9):
        model.calc(data, q, dq)
        for a, b in zip(fun(q, dq, u), model.forward(data, u)):
            assert rel(np.asarray(a).ravel(), b) < 1e-9
        for a, b in zip(io_fun(q, dq), model.io(data, H, acc)):
            assert rel(np.asarray(a).ravel(), b) < 1e-9
        for a, b in zip(imp_fun(q, dq), model.impulse(data, dq)):
            assert rel(np.asarray(a).ravel(), b) < 1e-9
