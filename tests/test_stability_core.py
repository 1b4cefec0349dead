"""Tests of the generic hybrid-flow core: return-map Jacobian (with the event-time
correction for phase-local clocks) and its sensitivity to controller parameters."""

import numpy as np
import pytest

from quadhzd.stability.core.hybrid_flow import (
    GuardNotReachedError,
    HybridFlowError,
    Phase,
    fixed_point,
    flow,
    jacobian_fd,
    jacobian_variational,
    linearize,
    return_map,
    sensitivity,
)


def rel_err(a, b):
    return np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300)


# --------------------------------------------------------------------------- (a) bouncing ball
GRAV, E_REST = 9.81, 0.8


def ball(min_time=0.0):
    return [Phase(
        name="flight",
        f=lambda s, x: np.array([x[1], -GRAV]),
        dfdx=lambda s, x: np.array([[0.0, 1.0], [0.0, 0.0]]),
        reset=lambda x: np.array([x[0], -E_REST * x[1]]),
        dreset=lambda x: np.diag([1.0, -E_REST]),
        guard=lambda s, x: x[0],
        dguard_dx=lambda s, x: np.array([1.0, 0.0]),
        min_time=min_time,
    )]


def ball_closed_form(x0):
    h0, v0 = x0
    w = np.sqrt(v0**2 + 2 * GRAV * h0)
    P = np.array([0.0, E_REST * w])
    A = np.array([[0.0, 0.0], [E_REST * GRAV / w, E_REST * v0 / w]])
    T = (v0 + w) / GRAV
    return P, A, T


@pytest.mark.parametrize("x0,min_time", [((0.3, 1.0), 0.0), ((0.0, 2.0), 1e-3)])
def test_ball_jacobian_matches_closed_form_and_fd(x0, min_time):
    phases = ball(min_time)
    P_cf, A_cf, T_cf = ball_closed_form(x0)
    res = flow(phases, x0)
    assert abs(res.event_times[0] - T_cf) < 1e-10
    np.testing.assert_allclose(res.x_final, P_cf, atol=1e-9)
    A = jacobian_variational(phases, x0)
    A_fd = jacobian_fd(phases, x0)
    assert rel_err(A, A_cf) < 1e-8
    assert rel_err(A_fd, A_cf) < 1e-6
    # the event-time correction matters: without it A = DDelta Phi = [[1, T], [0, -e]]
    A_bad = jacobian_variational(phases, x0, saltation=False)
    np.testing.assert_allclose(A_bad, [[1.0, T_cf], [0.0, -E_REST]], atol=1e-8)
    assert rel_err(A_bad, A_fd) > 0.5
    # state-triggered last phase with dg/ds = 0: structural eigenvalue 0 (Pi f- = 0)
    assert np.min(np.abs(np.linalg.eigvals(A))) < 1e-10
    # guard gradient by finite differences when dguard_dx is not given
    from dataclasses import replace

    no_grad = [replace(phases[0], dguard_dx=None)]
    assert rel_err(jacobian_variational(no_grad, x0), A_cf) < 1e-8


# ------------------------------------- (b) time- + state-triggered, non-autonomous, dg/ds != 0
def forced_cycle():
    swing = Phase(
        name="swing",
        f=lambda s, x: np.array([1.0 + 0.2 * x[1], -0.5 * x[0] + 0.3 * np.sin(3 * s) * x[1]
                                 + np.sin(s)]),
        dfdx=lambda s, x: np.array([[0.0, 0.2], [-0.5, 0.3 * np.sin(3 * s)]]),
        reset=lambda x: np.array([x[0], x[1] + 0.1 * x[0] ** 2]),
        dreset=lambda x: np.array([[1.0, 0.0], [0.2 * x[0], 1.0]]),
        guard=lambda s, x: 1.5 - x[0] - 0.2 * s,
        dguard_dx=lambda s, x: np.array([-1.0, 0.0]),
        dguard_ds=lambda s, x: -0.2,
    )
    forced = Phase(
        name="forced",
        f=lambda s, x: np.array([x[1], -x[0] - 0.1 * x[1] + 0.5 * np.cos(2 * s)]),
        dfdx=lambda s, x: np.array([[0.0, 1.0], [-1.0, -0.1]]),
        reset=lambda x: np.array([0.3 * x[0] - 0.45 + 0.1 * x[1] ** 2,
                                  -0.7 * x[1] + 0.1 * np.sin(x[0])]),
        dreset=lambda x: np.array([[0.3, 0.2 * x[1]], [0.1 * np.cos(x[0]), -0.7]]),
        duration=0.5,
    )
    return [swing, forced]


def test_mixed_cycle_jacobian_matches_fd():
    phases = forced_cycle()
    x0 = np.array([0.1, 0.2])
    lin = linearize(phases, x0)
    A_fd = jacobian_fd(phases, x0)
    assert rel_err(lin.A, A_fd) < 1e-6
    assert rel_err(jacobian_variational(phases, x0, saltation=False), A_fd) > 1e-2
    # Radau and joint (x, Phi) integration agree
    assert rel_err(jacobian_variational(phases, x0, method="Radau"), A_fd) < 1e-5
    assert rel_err(jacobian_variational(phases, x0, reintegrate_state=True), A_fd) < 1e-6
    # The classical global-clock saltation matrix (with f+ of the next phase, no dg/ds) is
    # NOT the right jump for phase-local clocks: check that it disagrees with FD.
    sw, fo = phases
    pf = lin.orbit.phases[0]
    tau, xm, xp = pf.s_end, pf.x_minus, pf.x_plus
    fm, fp = sw.f(tau, xm), fo.f(0.0, xp)
    dg, D = sw.dguard_dx(tau, xm), sw.dreset(xm)
    Xi = D + np.outer(fp - D @ fm, dg) / (dg @ fm)
    A_global = lin.DDelta[1] @ lin.Phi[1] @ Xi @ lin.Phi[0]
    assert rel_err(A_global, A_fd) > 1e-2
    # the dg/ds term in Pi matters too: dropping it (dguard_ds=None means 0) is wrong
    from dataclasses import replace

    no_gs = [replace(sw, dguard_ds=None), fo]
    assert rel_err(jacobian_variational(no_gs, x0), A_fd) > 1e-2


# ---------------------------------- (c) sensitivity on a system whose orbit is invariant to xi
N_XI = 5


def invariant_cycle(xi):
    """3-state, 2-phase cycle built around a known orbit; xi only enters K(xi)(x - x*(s))."""
    xi = np.asarray(xi, dtype=float)
    rng = np.random.default_rng(7)
    G0, G1, H0, H1 = (0.5 * rng.standard_normal((3, 3)) for _ in range(4))
    B = 0.5 * rng.standard_normal((5, 3, 3))
    RA, RB = (0.8 * rng.standard_normal((3, 3)) for _ in range(2))
    Ta, Tb = 1.0, 0.6
    xA = lambda s: np.array([0.5 + np.sin(s), np.cos(s), 0.2 * s])  # noqa: E731
    dxA = lambda s: np.array([np.cos(s), -np.sin(s), 0.2])  # noqa: E731
    xb0, vb = np.array([0.2, 0.0, 0.3]), np.array([1.0, -0.5, 0.4])
    xB = lambda s: xb0 + vb * s  # noqa: E731
    c_guard = xb0[0] + vb[0] * Tb + 0.2 * Tb  # g = c - x1 - 0.2 s vanishes at s = Tb on O

    def basisA(s):
        return np.array([B[0], np.cos(s) * B[1], B[2], 0 * B[3], 0 * B[4]])

    def basisB(s):
        return np.array([0 * B[0], 0 * B[1], 0 * B[2], B[3], s * B[4]])

    def nl(x, xs):  # nonlinear drift terms that vanish on the orbit
        return 0.3 * np.array([0.0, np.sin(x[0]) - np.sin(xs[0]), (x[1] - xs[1]) ** 2])

    def dnl(x, xs):
        return 0.3 * np.array([[0, 0, 0], [np.cos(x[0]), 0, 0], [0, 2 * (x[1] - xs[1]), 0]])

    def KA(s):
        return np.tensordot(xi, basisA(s), axes=1)

    def KB(s):
        return np.tensordot(xi, basisB(s), axes=1)

    def q(e):
        return 0.1 * np.array([e[0] ** 2, e[0] * e[1], np.sin(e[2])])

    def dq(e):
        return 0.1 * np.array([[2 * e[0], 0, 0], [e[1], e[0], 0], [0, 0, np.cos(e[2])]])

    GA = lambda s: G0 + np.sin(2 * s) * G1  # noqa: E731
    GB = lambda s: H0 + s * H1  # noqa: E731
    a_end, b_end = xA(Ta), xB(Tb)
    phA = Phase(
        name="A", duration=Ta,
        f=lambda s, x: dxA(s) + (GA(s) + KA(s)) @ (x - xA(s)) + nl(x, xA(s)),
        dfdx=lambda s, x: GA(s) + KA(s) + dnl(x, xA(s)),
        reset=lambda x: xB(0) + RA @ (x - a_end) + q(x - a_end),
        dreset=lambda x: RA + dq(x - a_end),
        dJdxi=lambda s, x: basisA(s),
    )
    phB = Phase(
        name="B",
        f=lambda s, x: vb + (GB(s) + KB(s)) @ (x - xB(s)) + nl(x, xB(s)),
        dfdx=lambda s, x: GB(s) + KB(s) + dnl(x, xB(s)),
        reset=lambda x: xA(0) + RB @ (x - b_end) + q(x - b_end),
        dreset=lambda x: RB + dq(x - b_end),
        guard=lambda s, x: c_guard - x[0] - 0.2 * s,
        dguard_dx=lambda s, x: np.array([-1.0, 0.0, 0.0]),
        dguard_ds=lambda s, x: -0.2,
        min_time=0.05,
        dJdxi=lambda s, x: basisB(s),
    )
    return [phA, phB], xA(0.0)


XI0 = np.array([0.3, -0.2, 0.1, 0.4, -0.3])


def test_orbit_invariant_to_xi():
    for xi in (XI0, np.zeros(N_XI), XI0 + np.array([1.0, -0.5, 0.7, -1.2, 0.9])):
        phases, xs = invariant_cycle(xi)
        res = flow(phases, xs)
        np.testing.assert_allclose(res.x_final, xs, atol=1e-9)
        np.testing.assert_allclose(res.event_times, [1.0, 0.6], atol=1e-10)
    phases, xs = invariant_cycle(XI0)
    fp = fixed_point(phases, xs + np.array([1e-3, -2e-3, 1.5e-3]))
    assert fp.converged
    np.testing.assert_allclose(fp.x, xs, atol=1e-9)


def test_sensitivity_matches_fd_in_xi():
    phases, xs = invariant_cycle(XI0)
    lin = linearize(phases, xs, sensitivities=True)
    assert lin.dA.shape == (N_XI, 3, 3)
    assert rel_err(lin.A, jacobian_fd(phases, xs)) < 1e-6
    np.testing.assert_allclose(sensitivity(phases, xs), lin.dA, rtol=1e-12, atol=1e-14)
    h = 1e-5
    for ell in range(N_XI):
        e = np.zeros(N_XI)
        e[ell] = h
        Ap = jacobian_variational(invariant_cycle(XI0 + e)[0], xs, rtol=1e-12, atol=1e-12)
        Am = jacobian_variational(invariant_cycle(XI0 - e)[0], xs, rtol=1e-12, atol=1e-12)
        dA_fd = (Ap - Am) / (2 * h)
        assert np.linalg.norm(dA_fd) > 1e-3  # every parameter acts
        assert rel_err(lin.dA[ell], dA_fd) < 1e-6, ell


def test_sensitivity_joint_integration_agrees():
    phases, xs = invariant_cycle(XI0)
    a = linearize(phases, xs, sensitivities=True)
    b = linearize(phases, xs, sensitivities=True, reintegrate_state=True)
    assert rel_err(a.dA, b.dA) < 1e-7


# ------------------------------------------------------------------------ (d) guard errors
def test_guard_never_fires_names_phase():
    ok = forced_cycle()[1]
    never = Phase(
        name="never_lands",
        f=lambda s, x: np.array([x[1], -x[0]]),
        dfdx=lambda s, x: np.array([[0.0, 1.0], [-1.0, 0.0]]),
        reset=lambda x: x, dreset=lambda x: np.eye(2),
        guard=lambda s, x: 1.0 + x[0] ** 2, max_time=0.5,
    )
    with pytest.raises(GuardNotReachedError, match="never_lands"):
        flow([ok, never], [0.1, 0.2])
    with pytest.raises(GuardNotReachedError, match="never_lands"):
        jacobian_variational([ok, never], [0.1, 0.2])


def test_guard_negative_at_start_and_bad_phase_spec():
    with pytest.raises(HybridFlowError, match="flight"):
        return_map(ball(), [-0.1, 1.0])
    with pytest.raises(ValueError, match="exactly one"):
        Phase(name="x", f=None, dfdx=None, reset=None, dreset=None)


# ------------------------------------------------- end to end: flow sensitivities -> BMI step
def test_stabilize_hybrid_cycle_end_to_end():
    from quadhzd.stability import bmi_stabilize, make_evaluate, stabilize

    assert stabilize is bmi_stabilize  # the old name still works

    xi0 = np.array([2.0, -2.0, 2.0, -2.0, 2.0])
    _, xs = invariant_cycle(xi0)
    evaluate, evaluate_jacobian = make_evaluate(lambda xi: invariant_cycle(xi)[0], xs)
    A, dA = evaluate(xi0)
    assert dA.shape == (N_XI, 3, 3)
    rho0 = np.max(np.abs(np.linalg.eigvals(A)))
    assert rho0 > 0.8
    res = bmi_stabilize(evaluate, xi0, target=0.3, radius0=0.5, log=None,
                        evaluate_jacobian=evaluate_jacobian)
    assert res.success, res.message
    # the new controller keeps the same periodic orbit and is certified faster
    np.testing.assert_allclose(return_map(invariant_cycle(res.xi)[0], xs), xs, atol=1e-9)
    assert rel_err(res.A_final, jacobian_fd(invariant_cycle(res.xi)[0], xs)) < 1e-6


def test_a_diverging_closed_loop_is_a_flow_error_not_a_linear_algebra_traceback():
    """A Newton step of a strongly unstable gain can land where the contact system cannot be
    solved: that is a HybridFlowError (which stabilize's gain scan reports and skips), not
    numpy's LinAlgError from deep inside the vector field (the shipped trot's scan crashed on it
    at epsilon 40)."""
    import numpy as np

    from quadhzd.stability.core import hybrid_flow as hf

    def singular(s, x):
        if s > 0.05:
            raise np.linalg.LinAlgError("SVD did not converge in Linear Least Squares")
        return -x

    ident = lambda x: x  # noqa: E731
    ph = hf.Phase("p", f=singular, dfdx=lambda s, x: -np.eye(x.size), reset=ident,
                  dreset=lambda x: np.eye(x.size), duration=0.1)
    with pytest.raises(hf.HybridFlowError, match="dynamics failed"):
        hf.flow([ph], np.ones(2))
    runaway = hf.Phase("q", f=lambda s, x: x * np.inf, dfdx=lambda s, x: np.eye(x.size), reset=ident,
                       dreset=lambda x: np.eye(x.size), duration=0.1)
    with pytest.raises(hf.HybridFlowError, match="non-finite"):
        hf.flow([runaway], np.ones(2))
