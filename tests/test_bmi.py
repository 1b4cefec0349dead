"""Tests of the iterative BMI stabilizer (fixed-P LMI step, P step, trust region)."""

import numpy as np
import pytest

from quadhzd.stability.core.bmi import (
    ccp_step,
    certified_rate,
    common_rate,
    lmi_step,
    lyapunov_matrix,
    measure,
    spectral_radius,
    stabilize,
)

LOG_KEYS = {"iter", "rho", "rho_pred", "rho_cert", "rho_true", "step_norm", "radius", "ratio",
            "accepted", "solver_status", "solve_time", "eval_time", "wall_time"}


def synthetic(seed=0, n=8, p=6, dnorm=3.0, quad=0.1, cubic=0.0):
    """A(xi) = A0 + sum xi_j A_j + quad * sum xi_j^2 Q_j (+ cubic * sum xi_j^3 C_j), with
    A0 built so that the known xi* (||xi*|| = dnorm) gives rho(A0 + sum xi*_j A_j) = 0.4."""
    rng = np.random.default_rng(seed)
    S = rng.standard_normal((n, n))
    S *= 0.4 / spectral_radius(S)
    Aj = rng.standard_normal((p, n, n)) / np.sqrt(n)
    xs = rng.standard_normal(p)
    xs *= dnorm / np.linalg.norm(xs)
    A0 = S - np.tensordot(xs, Aj, axes=1)
    Q = rng.standard_normal((p, n, n)) / np.sqrt(n)
    C = rng.standard_normal((p, n, n)) / np.sqrt(n)

    def A_of(xi):
        return (A0 + np.tensordot(xi, Aj, axes=1) + quad * np.tensordot(xi**2, Q, axes=1)
                + cubic * np.tensordot(xi**3, C, axes=1))

    def evaluate(xi):
        dA = Aj + 2 * quad * xi[:, None, None] * Q + 3 * cubic * (xi**2)[:, None, None] * C
        return A_of(xi), dA

    return A0, Aj, xs, A_of, evaluate


def test_lyapunov_matrix_certifies_rbar():
    A0, *_ = synthetic()
    P, rbar = lyapunov_matrix(A0, margin=0.05)
    assert np.all(np.linalg.eigvalsh(P) > 0)
    assert abs(rbar - 1.05 * spectral_radius(A0)) < 1e-12
    c = certified_rate(A0, P)
    assert spectral_radius(A0) <= c < rbar


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lmi_step_certified_rate_bounds_model_rho(seed):
    A0, Aj, xs, *_ = synthetic(seed)
    P, _ = lyapunov_matrix(A0, 0.1)
    radius = 0.7
    st = lmi_step(A0, Aj, P, radius)
    assert st.status in ("optimal", "optimal_inaccurate")
    M = A0 + np.tensordot(st.delta, Aj, axes=1)
    assert np.linalg.norm(st.delta) <= radius * (1 + 1e-9)
    assert abs(st.rho_model - spectral_radius(M)) < 1e-12
    # the certified rate bounds the model's spectral radius, and it is what the solver found
    assert st.rho_model <= st.rate_cert + 1e-12
    assert st.rate_cert <= st.rate_solver + 1e-6
    # it is the sqrt(t) of the LMI [[t P, M^T P], [P M, P]] >= 0 of the notes
    t = st.rate_cert**2 * (1 + 1e-9)
    L = np.block([[t * P, M.T @ P], [P @ M, P]])
    assert np.linalg.eigvalsh(0.5 * (L + L.T)).min() > -1e-9
    # and it improved on Delta = 0
    assert st.rate_cert < certified_rate(A0, P) - 1e-3
    assert st.solve_time > 0


def test_lmi_step_mask_and_scs_fallback_solver():
    A0, Aj, *_ = synthetic(1)
    P, _ = lyapunov_matrix(A0, 0.1)
    mask = np.array([True, False, True, False, True, True])
    st = lmi_step(A0, Aj, P, 0.5, mask=mask)
    assert np.all(st.delta[~mask] == 0.0) and np.linalg.norm(st.delta) > 0
    st2 = lmi_step(A0, Aj, P, 0.5, mask=mask, solver="SCS")
    assert st2.solver == "SCS"
    assert abs(st2.rate_cert - st.rate_cert) < 1e-3
    assert st2.rho_model <= st2.rate_cert + 1e-12


def test_ccp_step_is_monotone_and_certified():
    A0, Aj, xs, *_ = synthetic(3)
    P, _ = lyapunov_matrix(A0, 0.05)
    c0 = certified_rate(A0, P)
    st = ccp_step(A0, Aj, P, 0.5, r_goal=0.5, bisect=5)
    assert st.status in ("optimal", "optimal_inaccurate") and st.n_solves >= 1
    assert np.all(np.linalg.eigvalsh(st.P) > 0)
    M = A0 + np.tensordot(st.delta, Aj, axes=1)
    assert abs(st.rate_cert - certified_rate(M, st.P)) < 1e-12
    assert st.rho_model <= st.rate_cert + 1e-12
    assert st.rate_cert < c0 - 1e-2  # strictly better certificate than (P, Delta = 0)
    assert np.linalg.norm(st.delta) <= 0.5 * (1 + 1e-9)
    # a second step from the new (P, Delta) does not get worse (monotone)
    st2 = ccp_step(A0, Aj, st.P, 0.5, r_goal=0.5, delta0=st.delta, bisect=5)
    assert st2.rate_cert <= st.rate_cert + 1e-12


@pytest.mark.parametrize("method", ["ccp", "lyapunov"])
def test_stabilize_reaches_target_on_nonlinear_synthetic(method):
    A0, Aj, xs, A_of, evaluate = synthetic(0)
    assert spectral_radius(A0) > 1.0
    assert spectral_radius(A0 + np.tensordot(xs, Aj, axes=1)) < 0.5
    lines = []
    res = stabilize(evaluate, np.zeros(Aj.shape[0]), target=0.9, max_iter=20, radius0=0.3,
                    log=lines.append, method=method)
    assert res.success, res.message
    assert res.rho < 0.9 and abs(res.rho - spectral_radius(A_of(res.xi))) < 1e-12
    assert res.iterations <= 20 and "target" in res.message
    assert np.all(np.diff(res.rho_history) < 0)  # only decreasing steps are accepted
    assert abs(res.rho_history[0] - spectral_radius(A0)) < 1e-12
    assert np.max(np.abs(res.eig_initial)) > 1 and np.max(np.abs(res.eig_final)) < 0.9
    np.testing.assert_allclose(res.A_final, A_of(res.xi))
    assert len(res.log) == res.iterations
    for e in res.log:
        assert LOG_KEYS <= set(e)
        assert e["accepted"] == (e["rho_true"] < e["rho"])
    assert len(lines) == len(res.log) + 2  # start line, one per iteration, summary


def test_stabilize_ccp_on_harder_synthetic():
    # 10 states, 10 parameters, strong quadratic terms: the fixed-P alternation alone stalls
    # near rho ~ 0.93 here (20 iterations); the convex-concave refinement gets below 0.9
    A0, Aj, xs, A_of, evaluate = synthetic(2, n=10, p=10, dnorm=4.0, quad=0.2)
    assert spectral_radius(A0) > 4
    res = stabilize(evaluate, np.zeros(10), target=0.9, max_iter=20, radius0=0.3, log=None)
    assert res.success and res.rho < 0.9, res.message
    assert np.all(np.diff(res.rho_history) < 0)


def test_stabilize_rejects_bad_steps_and_shrinks_radius():
    # a strong cubic term makes the linear model poor far from xi_k: big steps get rejected
    A0, Aj, xs, A_of, evaluate = synthetic(2, cubic=0.6)
    res = stabilize(evaluate, np.zeros(Aj.shape[0]), target=0.9, max_iter=6, radius0=3.0,
                    log=None, method="lyapunov")
    rejected = [e for e in res.log if not e["accepted"]]
    assert rejected, "expected at least one rejected step"
    for e in rejected:
        nxt = res.log[e["iter"]] if e["iter"] < len(res.log) else None
        if nxt is not None:
            assert nxt["radius"] < e["radius"]
    assert np.all(np.diff(res.rho_history) < 0)
    assert res.rho < spectral_radius(A0)


def test_stabilize_with_mask_and_scale():
    A0, Aj, xs, A_of, evaluate = synthetic(1)
    p = Aj.shape[0]
    mask = np.ones(p, bool)
    mask[0] = False
    xi0 = np.zeros(p)
    xi0[0] = 0.123
    calls = []

    def jac_only(xi):
        calls.append(1)
        return A_of(xi)

    res = stabilize(evaluate, xi0, target=0.95, radius0=0.2, scale=2.0, mask=mask,
                    evaluate_jacobian=jac_only, log=None, method="lyapunov")
    assert res.xi[0] == 0.123  # structural zero: never changed
    assert res.rho < spectral_radius(A0)
    assert len(calls) == len(res.log) - sum(np.isnan(e["rho_true"]) for e in res.log)


def test_stabilize_unstabilizable_reports_failure():
    A0, Aj, *_ = synthetic(0)
    evaluate = lambda xi: (A0, np.zeros_like(Aj))  # noqa: E731
    res = stabilize(evaluate, np.zeros(Aj.shape[0]), target=0.9, log=None)
    assert not res.success
    assert res.rho == pytest.approx(spectral_radius(A0))
    assert "no decrease" in res.message and "not met" in res.message
    assert f"{spectral_radius(A0):.6f}" in res.message  # reports the best rho
    assert res.log and LOG_KEYS <= set(res.log[0])
    np.testing.assert_array_equal(res.xi, 0.0)


def test_failed_trial_evaluation_is_a_rejected_step():
    A0, Aj, xs, A_of, evaluate = synthetic(0)

    def fragile(xi):
        if np.linalg.norm(xi) > 0.5:
            raise RuntimeError("simulation diverged")
        return evaluate(xi)

    res = stabilize(fragile, np.zeros(Aj.shape[0]), target=0.9, max_iter=4, radius0=2.0,
                    log=None, method="lyapunov")
    first = res.log[0]
    assert not first["accepted"] and "simulation diverged" in first["error"]
    assert res.log[1]["radius"] < first["radius"]
    assert any(e["accepted"] for e in res.log) and res.rho < spectral_radius(A0)
    assert not res.success and "not met" in res.message


# several maps (the pieces of a return map at a corner of its switching rules): one Lyapunov
# function for all of them

def test_common_rate_bounds_every_map_and_the_switched_products():
    rng = np.random.default_rng(3)
    n = 6
    A1 = rng.standard_normal((n, n))
    A1 *= 0.8 / spectral_radius(A1)
    A2 = A1 + 0.6 * rng.standard_normal((n, n)) / np.sqrt(n)
    rate, P = common_rate(np.stack([A1, A2]))
    # certified: the same P contracts both maps at the rate
    assert max(certified_rate(A1, P), certified_rate(A2, P)) <= rate * (1 + 1e-9)
    # a bound of the joint spectral radius: above every map's and every short product's rate
    lower = max(spectral_radius(A1), spectral_radius(A2), spectral_radius(A1 @ A2) ** 0.5,
                spectral_radius(A1 @ A1 @ A2) ** (1 / 3))
    assert rate >= lower - 1e-9
    # and much tighter than the identity's norm bound it starts from
    assert rate < max(np.linalg.norm(A1, 2), np.linalg.norm(A2, 2))


def test_common_rate_of_rotations_is_their_scale():
    """Scaled rotations share P = I: the rate is the scale, not the norm of any product."""
    def rot(a):
        return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    T = np.array([[1.0, 5.0], [0.0, 1.0]])  # hide it behind a similarity
    As = np.stack([T @ (0.7 * rot(a)) @ np.linalg.inv(T) for a in (0.3, 1.1, 2.0)])
    rate, _ = common_rate(As)
    assert rate == pytest.approx(0.7, rel=2e-3)


def test_one_map_measure_is_the_spectral_radius():
    A0, *_ = synthetic()
    assert measure(A0)[0] == spectral_radius(A0)
    assert measure(A0[None])[0] == spectral_radius(A0)


def test_stabilize_several_maps_certifies_one_lyapunov_function():
    """Two maps sharing the parameters, each stabilizable alone by its own xi: the BMI finds
    one xi and one P that contract both, and switching between them at random converges."""
    A0, Aj, xs, A_of, evaluate = synthetic(seed=4, n=6, p=6, dnorm=1.5, quad=0.0)
    rng = np.random.default_rng(5)
    E = 0.25 * rng.standard_normal(A0.shape) / np.sqrt(6)  # the second piece

    def evaluate2(xi):
        A, dA = evaluate(xi)
        return np.stack([A, A + E]), np.stack([dA, dA])

    res = stabilize(evaluate2, np.zeros(6), target=0.7, max_iter=30, log=None)
    assert res.success, res.message
    As = np.stack([A_of(res.xi), A_of(res.xi) + E])
    rate, P = common_rate(As)
    assert max(certified_rate(A, P) for A in As) < 0.7
    assert res.rho >= max(spectral_radius(A) for A in As) - 1e-9
    x = rng.standard_normal(6)
    for k in rng.integers(0, 2, 60):
        x = As[k] @ x
    assert np.linalg.norm(x) < 1e-6
    # it started where the maps were not stable
    assert res.rho_history[0] > 1.0
