"""CasADi dynamics against Pinocchio's numeric algorithms, for every built-in robot."""

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from quadhzd.model.robot import LEGS, load_robot, robot_names

from fdcheck import assert_close_rel, central_jacobian


def vec(x):
    return np.array(x, dtype=float).ravel()


N_STATES = 20
TOL = 1e-9


@pytest.fixture(scope="module", params=robot_names())
def robot(request):
    return load_robot(request.param)


def random_states(robot, n, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = robot.q_nominal + rng.normal(0.0, 0.4, robot.nq)
        q[:3] += rng.normal(0.0, 1.0, 3)
        yield q, rng.normal(0.0, 1.5, robot.nq), rng.normal(0.0, 3.0, robot.nq)


def test_dynamics_match_pinocchio(robot):
    f = robot.functions
    model, data = robot.model, robot.model.createData()
    for q, dq, ddq in random_states(robot, N_STATES):
        d_ref = pin.crba(model, data, q)
        d_ref = np.triu(d_ref) + np.triu(d_ref, 1).T
        assert_close_rel(f["mass_matrix"](q), d_ref, TOL, "D")
        assert_close_rel(vec(f["bias"](q, dq)), pin.nonLinearEffects(model, data, q, dq), TOL, "H")
        assert_close_rel(vec(f["inverse_dynamics"](q, dq, ddq)), pin.rnea(model, data, q, dq, ddq),
                         TOL, "rnea")
        assert_close_rel(vec(f["com"](q)), pin.centerOfMass(model, data, q), TOL, "com")
        kin = pin.computeKineticEnergy(model, data, q, dq)
        pot = pin.computePotentialEnergy(model, data, q)
        ke, pe = f["energy"](q, dq)
        assert_close_rel(float(ke), kin, TOL, "kinetic")
        assert_close_rel(float(pe) - float(f["energy"](robot.q_nominal, dq)[1]),
                         pot - pin.computePotentialEnergy(model, data, robot.q_nominal), TOL, "potential")


def test_kinematics_match_pinocchio(robot):
    f = robot.functions
    model, data = robot.model, robot.model.createData()
    for q, dq, _ in random_states(robot, N_STATES, seed=1):
        pin.computeJointJacobians(model, data, q)
        pin.framesForwardKinematics(model, data, q)
        p_ref = np.concatenate([data.oMf[robot.foot_frames[leg]].translation for leg in LEGS])
        j_ref = np.vstack([pin.getFrameJacobian(model, data, robot.foot_frames[leg],
                                                pin.LOCAL_WORLD_ALIGNED)[:3] for leg in LEGS])
        pin.forwardKinematics(model, data, q, dq, np.zeros(robot.nq))
        a_ref = np.concatenate([pin.getFrameClassicalAcceleration(
            model, data, robot.foot_frames[leg], pin.LOCAL_WORLD_ALIGNED).linear for leg in LEGS])
        assert_close_rel(vec(f["foot_positions"](q)), p_ref, TOL, "feet")
        assert_close_rel(np.array(f["foot_jacobian"](q)), j_ref, TOL, "J")
        assert_close_rel(vec(f["foot_drift"](q, dq)), a_ref, TOL, "Jdot dq")
        pin.framesForwardKinematics(model, data, q)
        p_body, r_body = f["body_pose"](q)
        assert_close_rel(vec(p_body), data.oMi[1].translation, TOL, "body p")
        assert_close_rel(np.array(r_body), data.oMi[1].rotation, TOL, "body R")


def test_base_coordinates_are_zyx_euler(robot):
    """q[3:6] = (yaw, pitch, roll) with R = Rz(yaw) Ry(pitch) Rx(roll), as documented."""
    q = robot.q_nominal.copy()
    q[3:6] = [0.3, -0.2, 0.1]
    _, r = robot.functions["body_pose"](q)
    rz = pin.utils.rotate("z", 0.3)
    ry = pin.utils.rotate("y", -0.2)
    rx = pin.utils.rotate("x", 0.1)
    np.testing.assert_allclose(np.array(r), rz @ ry @ rx, atol=1e-14)


@pytest.mark.parametrize("name", ["bias", "foot_positions", "foot_drift", "com", "inverse_dynamics"])
def test_function_derivatives_match_finite_differences(name):
    robot = load_robot("vision60")
    fun = robot.functions[name]
    rng = np.random.default_rng(3)
    args = [robot.q_nominal + rng.normal(0, 0.2, robot.nq)] + [
        rng.normal(0, 1.0, robot.nq) for _ in range(fun.n_in() - 1)]
    for k in range(fun.n_in()):
        sym = [ca.SX.sym(fun.name_in(i), fun.size1_in(i)) for i in range(fun.n_in())]
        jac_fun = ca.Function("j", sym, [ca.jacobian(fun(*sym), sym[k])])
        ad = np.array(jac_fun(*args))

        def partial(x, k=k):
            a = list(args)
            a[k] = x
            return vec(fun(*a))

        assert_close_rel(ad, central_jacobian(partial, args[k]), 1e-6, f"{name} d/d{fun.name_in(k)}")


def test_foot_jacobian_is_derivative_of_foot_positions():
    robot = load_robot("vision60")
    q = robot.q_nominal + np.random.default_rng(4).normal(0, 0.2, robot.nq)
    fd = central_jacobian(lambda x: vec(robot.functions["foot_positions"](x)), q)
    assert_close_rel(np.array(robot.functions["foot_jacobian"](q)), fd, 1e-7, "J vs FD")


@pytest.mark.parametrize("legs", [("FR",), ("FR", "FL", "RR"), ("FL", "FR", "RL", "RR")])
def test_impact_map_matches_pinocchio_impulse_dynamics(legs):
    robot = load_robot("vision60")
    rng = np.random.default_rng(5)
    for _ in range(N_STATES):
        q = robot.q_nominal + rng.normal(0, 0.2, robot.nq)
        dq = rng.normal(0, 1.0, robot.nq)
        dq_plus, impulse = robot.impact(q, dq, legs)
        data = robot.model.createData()
        jac = robot.foot_jacobians(q, legs)
        ref = pin.impulseDynamics(robot.model, data, q, dq, jac, 0.0, 0.0)
        assert_close_rel(dq_plus, ref, TOL, "dq+")
        assert_close_rel(impulse, data.impulse_c, 1e-8, "impulse")
        assert np.abs(jac @ dq_plus).max() < 1e-10
        # plastic impact never adds kinetic energy
        d = robot.mass_matrix(q)
        assert dq_plus @ d @ dq_plus <= dq @ d @ dq + 1e-9


def test_impact_rejects_unknown_foot():
    robot = load_robot("vision60")
    with pytest.raises(ValueError, match="legs: unknown foot 'XX'"):
        robot.impact(robot.q_nominal, np.zeros(robot.nq), ["XX"])
